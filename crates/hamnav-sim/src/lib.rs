#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod flight;
mod pid;
mod robot;
mod simulator;

pub use flight::{HoldSchedule, RecordedFlight, fly_holds};
pub use pid::{PidController, PidError, PidGains};
pub use robot::{Hexarotor, RobotError, Rotor};
pub use simulator::{STATE_ROTATION_TOLERANCE, SimError, Simulator, SimulatorConfig};
