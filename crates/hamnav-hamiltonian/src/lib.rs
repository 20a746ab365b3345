#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod dataset;
mod dynamics;
mod error;
mod model;
mod rigid_body;

pub use dataset::{Dataset, Window};
pub use dynamics::{Dynamics, Integrator, MomentumState, VelocityState, rk4, rkmk4};
pub use error::ModelError;
pub use model::{HamiltonianModel, ModelTerms};
pub use rigid_body::{RigidBody, STANDARD_GRAVITY_M_S2};
