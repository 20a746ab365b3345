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
mod direct;
mod governor;

use std::ops::ControlFlow;

use anyhow::Result;
use hamnav_control::Reference;
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use nalgebra::{Matrix3, Point3};

use super::law::{LawOutput, TrackingLaw};
use super::record::{NavigationStatus, StageTimes, StepStatus};
use super::sensing::Sensing;

pub use cbf::CbfConfig;
pub(crate) use cbf::CbfMethod;
pub use direct::CarrotConfig;
pub(crate) use direct::{Carrot, DirectMethod};
pub(crate) use governor::GovernorMethod;

/// The safety method of a run (`--method`), named the same in every output and parsed from
/// that name ([`str::parse`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MethodChoice {
    /// The paper's reference governor on the dynamic safety margin (Theorem 1).
    #[default]
    Governor,
    /// The controller tracking a carrot along the path at a fixed speed: no safety layer.
    Direct,
    /// The carrot with the wrench filtered by a high-order CBF QP.
    CbfQp,
}

impl MethodChoice {
    /// Every method, in the order of the outputs.
    pub const ALL: [Self; 3] = [Self::Governor, Self::Direct, Self::CbfQp];

    /// The name in every output.
    pub fn name(self) -> &'static str {
        match self {
            Self::Governor => "governor",
            Self::Direct => "direct",
            Self::CbfQp => "cbf-qp",
        }
    }

    /// What the method does, in a sentence (for help texts).
    pub fn help(self) -> &'static str {
        match self {
            Self::Governor => "the paper's reference governor on the dynamic safety margin (Theorem 1)",
            Self::Direct => {
                "the controller tracking a carrot along the path at a fixed speed: no safety layer"
            }
            Self::CbfQp => "the carrot with the wrench filtered by a high-order CBF QP",
        }
    }
}

/// A method name that is none of [`MethodChoice::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method {name:?}: expected one of governor, direct, cbf-qp")]
pub struct UnknownMethod {
    /// The name given.
    pub name: String,
}

impl std::str::FromStr for MethodChoice {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| UnknownMethod { name: s.to_string() })
    }
}

impl std::fmt::Display for MethodChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A control input `u` (one entry per model input, at most six), as applied to the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Input {
    pub(crate) values: [f64; 6],
    pub(crate) len: usize,
}

impl Input {
    /// The input with entries `u` (at most six).
    pub(crate) fn from_slice(u: &[f64]) -> Self {
        let mut values = [0.0; 6];
        let len = u.len().min(6);
        values[..len].copy_from_slice(&u[..len]);
        Self { values, len }
    }

    /// The entries.
    pub(crate) fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }

    /// `|self - other|`.
    pub(crate) fn distance(&self, other: &Self) -> f64 {
        self.as_slice().iter().zip(other.as_slice()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
    }
}

/// How a run ends when a stage stops it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct End {
    /// The run's status.
    pub(crate) status: NavigationStatus,
    /// A sentence about it.
    pub(crate) message: String,
}

/// A stage's result: go on with `T`, or end the run.
pub(crate) type Flow<T> = ControlFlow<End, T>;

/// What a method sees at a control step.
pub(crate) struct StepContext<'a, M> {
    /// Time, s.
    pub(crate) t_s: f64,
    /// The control period, s.
    pub(crate) dt_s: f64,
    /// The robot's state (as the navigator knows it).
    pub(crate) x: &'a VelocityState,
    /// The current path (empty when none was found yet).
    pub(crate) path: &'a [Point3<f64>],
    /// Which plan the path is (changes whenever a new path is found).
    pub(crate) path_id: u64,
    /// The law's output for the reference in force (its `Delta E`).
    pub(crate) in_force: &'a LawOutput,
    /// The tracking law, to evaluate candidate references.
    pub(crate) controller: &'a mut TrackingLaw<M>,
    /// The sensed distances.
    pub(crate) sensing: &'a Sensing,
    /// The robot radius `r`, m.
    pub(crate) robot_radius_m: f64,
    /// Where distance queries are accounted.
    pub(crate) times: &'a mut StageTimes,
    /// The plant's actuators, to check that a move's input can be delivered.
    pub(crate) actuation: &'a super::actuation::Actuation,
}

impl<M: HamiltonianModel> StepContext<'_, M> {
    /// `dbar` at `g` (before the robot radius), timed as a distance query.
    pub(crate) fn sensed_m(&mut self, g: &Point3<f64>) -> Result<f64> {
        let sensing = self.sensing;
        self.times.measure(super::record::Stage::Distance, || sensing.sensed(g))
    }

    /// The controller at `reference` with `dbar` (before the robot radius) `sensed_m`; a
    /// failure ends the run with `controller_error`.
    pub(crate) fn control(&mut self, reference: &Reference, sensed_m: f64, what: &str) -> Flow<LawOutput> {
        let d = Sensing::margin_distance(sensed_m, self.robot_radius_m);
        match self.controller.compute(self.x, reference, d) {
            Ok(o) => ControlFlow::Continue(o),
            Err(e) => ControlFlow::Break(End {
                status: NavigationStatus::ControllerError,
                message: format!(
                    "the controller failed at t = {:.3} s ({what}): {e}; stopped there",
                    self.t_s
                ),
            }),
        }
    }
}

/// What a method did with the reference this step.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ReferenceStep {
    /// The law's output whose input is applied (at the reference now in force).
    pub(crate) applied: LawOutput,
    /// The point the reference moved towards (the governor's `gbar`), m.
    pub(crate) projected_goal_m: Point3<f64>,
    /// The local safe set's radius, m (0 for methods without one).
    pub(crate) local_safe_radius_m: f64,
    /// What the reference did.
    pub(crate) status: StepStatus,
    /// Whether the move was applied (false: a guard held the reference).
    pub(crate) accepted: bool,
    /// Whether the move was applied only after shortening it.
    pub(crate) shortened: bool,
}

/// A safety method: produces the controller's reference and may filter its wrench.
pub(crate) trait SafetyMethod<M: HamiltonianModel> {
    /// The reference in force.
    fn reference(&self) -> &Reference;

    /// The reference position in force (where `dbar` and the plan start are taken), m.
    fn position(&self) -> Point3<f64>;

    /// The reference rotation in force `R*`.
    fn rotation(&self) -> Matrix3<f64>;

    /// Whether the method's safety rests on the sensed distance at its reference position (the
    /// reference governor's `g`, Proposition 1) rather than at the robot (the baselines): where
    /// the distance premise `dbar <= d` is monitored.
    fn bound_at_reference(&self) -> bool {
        false
    }

    /// Moves the reference for this control step and returns the output to apply.
    fn update_reference(&mut self, ctx: &mut StepContext<'_, M>) -> Result<Flow<ReferenceStep>>;

    /// Filters the input the controller computed for the reference in force (default: none).
    fn filter_input(&mut self, ctx: &mut StepContext<'_, M>, nominal: &Input) -> Result<Flow<Input>> {
        let _ = ctx;
        Ok(ControlFlow::Continue(*nominal))
    }
}
