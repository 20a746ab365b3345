#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod actuation;
mod config;
mod disturbance;
mod flow;
#[cfg(feature = "foxglove")]
mod foxglove;
mod input;
mod inputs;
mod law;
#[cfg(feature = "foxglove")]
mod log;
mod method;
mod navigator;
mod plant;
mod premises;
mod record;
mod recorder;
mod reduce;
mod runner;
mod sensing;

pub use actuation::{ActuationConfig, ActuationSummary};
pub use config::{
    GoalConfig, LoggingConfig, MapSection, MarginChoice, RatesConfig, RunConfig, SafetyConfig,
    ScenarioConfig, StartConfig,
};
pub use disturbance::{DisturbanceConfig, DisturbanceSummary, PayloadConfig, StateNoiseConfig, WindConfig};
#[cfg(feature = "foxglove")]
pub use foxglove::{Color, Entity, FOXGLOVE_SCHEMAS, FoxgloveLog, Primitive};
pub use inputs::{InputSide, check_inputs};
#[cfg(feature = "foxglove")]
pub use log::FoxgloveRecorder;
pub use method::{CarrotConfig, CbfConfig, MethodChoice, UnknownMethod};
pub use navigator::{DIVERGED_OUTSIDE_BOUNDS_M, DIVERGED_RATE_RAD_S, DIVERGED_SPEED_M_S};
pub use plant::{Plant, SimulatedPlant};
pub use premises::{ACTUATION_TOLERANCE_N, PremiseMonitor, PremiseSummary, StartBall, Tightness};
pub use record::{
    BoundsSource, ControlSample, MAX_NEGATIVE_EVENTS, NavigationResult, NavigationStatus, NegativeDeltaE,
    Stage, StageTimes, StepStatus, Summary, process_cpu_s,
};
pub use recorder::{NoRecorder, Progress, Recorder};
pub use reduce::max_or_nan;
pub use runner::{
    LawConfig, RunOptions, load_scenario_assets, map_bounds, run_plant, run_scenario, run_scenario_with,
};
pub use sensing::DistanceSource;
