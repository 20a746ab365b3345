#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod controller;
mod energy;
mod error;
mod gains;
mod held;
mod interval;
mod output;
mod regulation;
mod robust;
mod svd;
mod underactuated;

pub use controller::{Controller, ControllerOutput};
pub use energy::{
    DesiredEnergy, REFERENCE_ROTATION_TOLERANCE, Reference, attitude_error_rad, coordinate_error,
    desired_energy, energy_radius_m, safety_margin_m2,
};
pub use error::ControlError;
pub use gains::{ControlConfig, DEFAULT_MAX_CONDITION_NUMBER, Gains, paper_hexarotor_inertia_kg_m2};
pub use held::HeldInput;
pub use output::{CertifiedMargin, LawCommand};
pub use regulation::{
    ControlHold, RegulationLaw, RegulationOutcome, RegulationSample, RegulationSettings, RegulationStatus,
    Trial, TrialDistribution, regulate, run_law_trials, run_trials,
};
pub use robust::{MarginRule, RobustCertificate, RobustMargin};
pub use underactuated::{
    CertificateBounds, InputMatrixLimit, LyapunovConstants, LyapunovTerms, UnderactuatedConfig,
    UnderactuatedController, UnderactuatedGains, UnderactuatedOutput,
};
