//! The safety methods of the navigation loop, behind one trait ([`SafetyMethod`]): each turns
//! the path, the sensed distance and the robot's state into the reference the IDA-PBC
//! controller (eq. stab_ctrl_law) tracks, and may filter the controller's wrench. Every method
//! shares the loop's sensing, planning, physics, safety check and outputs.
//!
//! - `governor` ([`GovernorMethod`]): the paper's reference governor (eq. governor,
//!   Definition 1, eq. lift_funcs) with its sampled-time guard.
//! - `direct` ([`DirectMethod`]): a carrot moving along the path at a fixed speed, no safety
//!   margin.
//! - `cbf-qp` ([`CbfMethod`]): the same carrot, the controller's wrench filtered by a
//!   high-order control-barrier-function QP (clarabel).

mod cbf;
mod choice;
mod contract;
mod direct;
mod governor;

pub use cbf::CbfConfig;
pub(crate) use cbf::CbfMethod;
pub use choice::{MethodChoice, UnknownMethod};
pub(crate) use contract::{ReferenceStep, SafetyMethod, StepContext};
pub use direct::CarrotConfig;
pub(crate) use direct::{Carrot, DirectMethod};
pub(crate) use governor::GovernorMethod;
