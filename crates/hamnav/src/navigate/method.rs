//! The safety methods of the navigation loop, behind one trait ([`SafetyMethod`]): each turns
//! the path, the sensed distance and the robot's state into the reference the IDA-PBC
//! controller (eq. stab_ctrl_law) tracks, and may filter the controller's wrench. Every method
//! shares the loop's sensing, planning, physics, safety check and outputs.
//!
//! - `governor` ([`GovernorMethod`]): the paper's reference governor (eq. governor,
//!   Definition 1, eq. lift_funcs) with the sampled-time guard described in `navigator.rs`.

mod governor;

use std::ops::ControlFlow;

use anyhow::Result;
use hamnav_control::{Controller, ControllerOutput, Reference};
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use nalgebra::{Matrix3, Point3};

use super::record::{NavigationStatus, StageTimes, StepStatus};
use super::sensing::Sensing;

pub(crate) use governor::GovernorMethod;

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
    /// The controller's output for the reference in force (its `Delta E`).
    pub(crate) in_force: &'a ControllerOutput,
    /// The controller, to evaluate candidate references.
    pub(crate) controller: &'a mut Controller<M>,
    /// The sensed distances.
    pub(crate) sensing: &'a Sensing,
    /// The robot radius `r`, m.
    pub(crate) robot_radius_m: f64,
    /// Where distance queries are accounted.
    pub(crate) times: &'a mut StageTimes,
}

impl<M: HamiltonianModel> StepContext<'_, M> {
    /// `dbar` at `g` (before the robot radius), timed as a distance query.
    pub(crate) fn sensed_m(&mut self, g: &Point3<f64>) -> Result<f64> {
        let sensing = self.sensing;
        self.times.measure(super::record::Stage::Distance, || sensing.sensed(g))
    }

    /// The controller at `reference` with `dbar` (before the robot radius) `sensed_m`; a
    /// failure ends the run with `controller_error`.
    pub(crate) fn control(
        &mut self,
        reference: &Reference,
        sensed_m: f64,
        what: &str,
    ) -> Flow<ControllerOutput> {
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
    /// The controller output whose input is applied (at the reference now in force).
    pub(crate) applied: ControllerOutput,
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

    /// Moves the reference for this control step and returns the output to apply.
    fn update_reference(&mut self, ctx: &mut StepContext<'_, M>) -> Result<Flow<ReferenceStep>>;
}
