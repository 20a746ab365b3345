//! The contract between the loop and a safety method: what a method sees at a control step
//! ([`StepContext`]), what it returns ([`ReferenceStep`]) and the [`SafetyMethod`] trait. The
//! governor's move is eq. governor's `g' = -k_g (g - gbar)` sampled at the control rate; its
//! `Delta E` is eq. pbf's, evaluated by the tracking law.

use std::ops::ControlFlow;

use anyhow::Result;
use hamnav_control::Reference;
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use nalgebra::{Matrix3, Point3};

use crate::actuation::Actuation;
use crate::flow::{End, Flow};
use crate::input::Input;
use crate::law::{LawOutput, TrackingLaw};
use crate::record::{NavigationStatus, Stage, StageTimes, StepStatus};
use crate::sensing::Sensing;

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
    pub(crate) actuation: &'a Actuation,
}

impl<M: HamiltonianModel> StepContext<'_, M> {
    /// `dbar` at `g` (before the robot radius), timed as a distance query.
    pub(crate) fn sensed_m(&mut self, g: &Point3<f64>) -> Result<f64> {
        let sensing = self.sensing;
        self.times.measure(Stage::Distance, || sensing.sensed(g))
    }

    /// The controller at `reference` with `dbar` (before the robot radius) `sensed_m`; a
    /// failure ends the run with `controller_error`.
    pub(crate) fn control(&mut self, reference: &Reference, sensed_m: f64, what: &str) -> Flow<LawOutput> {
        self.control_above(reference, sensed_m, f64::NEG_INFINITY, what)
    }

    /// [`Self::control`] for a candidate wanted only with a margin of at least `accept_m2`
    /// (see `TrackingLaw::compute_above`).
    pub(crate) fn control_above(
        &mut self,
        reference: &Reference,
        sensed_m: f64,
        accept_m2: f64,
        what: &str,
    ) -> Flow<LawOutput> {
        let d = Sensing::margin_distance(sensed_m, self.robot_radius_m);
        match self.controller.compute_above(self.x, reference, d, accept_m2) {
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
