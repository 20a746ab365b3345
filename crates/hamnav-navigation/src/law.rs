//! The tracking law of the navigation loop, behind one type so that the loop, the safety
//! methods and the outputs are the same for every robot:
//!
//! - a fully actuated robot (the paper's hexarotor, `B` of full rank) is driven by the paper's
//!   IDA-PBC law (eq. stab_ctrl_law), its margin `Delta E = dbar^2 - 2 H_d / k_p` (eq. pbf) or
//!   the robust margin of `[safety] margin`;
//! - an under-actuated one (the quadrotor: four thrusts along body z) by the energy-based law
//!   of `hamnav_control::UnderactuatedController`, its margin `Delta E = dbar^2 - rho^2` with
//!   `rho` the smaller radius its certificates give (`docs/quadrotor.md`: `V / lambda_e`, and the
//!   cascade bound). The quadrotor holds the heading it starts with: a hovering quadrotor can
//!   only hold a level attitude at the reference, so it takes only the heading of the
//!   reference's `R*` (eq. rotRg), and a heading that turns with the path would add yaw error
//!   to the attitude error the certificate pays for, with nothing gained for a LiDAR that sees
//!   all around.

use hamnav_control::{ControlError, Controller, HeldInput, Reference, UnderactuatedController};
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use nalgebra::{Matrix3, Vector3};

use crate::input::Input;

/// One evaluation of the tracking law: what the loop reads from it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LawOutput {
    /// The input `u` to apply.
    pub(crate) input: Input,
    /// The dynamic safety margin over the held period (m^2): the law's `Delta E` (eq. pbf's
    /// for IDA-PBC, or the robust one; `dbar^2 - rho^2` for the under-actuated law, `-inf`
    /// when no certificate holds) less [`hold_bound_m2`](Self::hold_bound_m2), so that
    /// `>= 0` keeps the robot within `dbar` over the whole control period the input is held
    /// (`docs/held-input.md`, section 7).
    pub(crate) safety_margin_m2: f64,
    /// The bound `B` on how much the certified quantity can rise over the control period this
    /// output's input is held (m^2; `+inf` where none can be given).
    pub(crate) hold_bound_m2: f64,
    /// The squared radius the law's energy certifies (m^2): `2 H_d / k_p` for IDA-PBC; for the
    /// under-actuated law the certified radius squared, or `V / lambda_e` when no certificate
    /// holds.
    pub(crate) energy_m2: f64,
}

/// The law of a run, with what its hold bound needs: the plant's rigid body and the control
/// period.
pub(crate) struct TrackingLaw<M> {
    law: Law<M>,
    plant: HeldInput,
    period_s: f64,
}

/// The law proper.
pub(crate) enum Law<M> {
    /// The paper's IDA-PBC controller.
    FullyActuated(Controller<M>),
    /// The energy-based law of an under-actuated robot, with the heading it holds.
    Underactuated {
        /// The law.
        law: UnderactuatedController<M>,
        /// The hover attitude at the held heading (`world_from_body`).
        heading: Matrix3<f64>,
    },
}

impl<M: HamiltonianModel> TrackingLaw<M> {
    /// `law`, its input held over `period_s` on `plant` (the true robot's rigid body).
    pub(crate) fn new(law: Law<M>, plant: HeldInput, period_s: f64) -> Self {
        Self { law, plant, period_s }
    }

    /// The name in every output.
    pub(crate) fn name(&self) -> &'static str {
        law_name(matches!(self.law, Law::FullyActuated(_)))
    }

    /// The model the law runs on.
    pub(crate) fn model(&self) -> &M {
        match &self.law {
            Law::FullyActuated(c) => c.model(),
            Law::Underactuated { law, .. } => law.model(),
        }
    }

    /// The attitude the law holds at a reference whose rotation is `r_star` (what the log
    /// shows as the reference attitude).
    pub(crate) fn tracked_rotation(&self, r_star: &Matrix3<f64>) -> Matrix3<f64> {
        match &self.law {
            Law::FullyActuated(_) => *r_star,
            Law::Underactuated { heading, .. } => *heading,
        }
    }

    /// The law at the state `x` the navigator sees, for `reference`, with the truncated
    /// obstacle distance `obstacle_distance_m` of the reference position, and its margin over
    /// the period the input will be held.
    pub(crate) fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<LawOutput, ControlError> {
        self.compute_above(x, reference, obstacle_distance_m, f64::NEG_INFINITY)
    }

    /// [`Self::compute`] for a candidate that is only wanted with a held margin of at least
    /// `accept_m2`: when the margin before the hold's bound is already below it, the bound
    /// (which is never negative) is not computed, `hold_bound_m2` is NaN and
    /// `safety_margin_m2` is that unheld margin, below `accept_m2` as the held one would be.
    /// The same verdict as `compute(..).safety_margin_m2 >= accept_m2`, at less cost (the
    /// quadrotor's cascade bound is most of its control step).
    pub(crate) fn compute_above(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
        accept_m2: f64,
    ) -> Result<LawOutput, ControlError> {
        let (plant, period_s) = (&self.plant, self.period_s);
        let rejected = |input: &[f64], margin_m2: f64, energy_m2: f64| LawOutput {
            input: Input::from_slice(input),
            safety_margin_m2: margin_m2,
            hold_bound_m2: f64::NAN,
            energy_m2,
        };
        match &mut self.law {
            Law::FullyActuated(c) => {
                let out = c.compute(x, reference, obstacle_distance_m)?;
                let energy_m2 = 2.0 * out.desired_hamiltonian_j / c.gains().k_p();
                if out.margin.safety_margin_m2 < accept_m2 {
                    return Ok(rejected(out.u(), out.margin.safety_margin_m2, energy_m2));
                }
                let bound = c.held_rise_m2(plant, x, &out, period_s)?;
                Ok(LawOutput {
                    input: Input::from_slice(out.u()),
                    safety_margin_m2: out.margin.safety_margin_m2 - bound,
                    hold_bound_m2: bound,
                    energy_m2,
                })
            }
            Law::Underactuated { law, heading } => {
                let held = Reference::new(*reference.position_m(), *heading)?;
                let out = law.compute(x, &held, obstacle_distance_m)?;
                let energy_m2 = if out.margin.certified_radius_m.is_finite() {
                    out.margin.certified_radius_m * out.margin.certified_radius_m
                } else {
                    out.margin.energy_radius_m * out.margin.energy_radius_m
                };
                // `<` is false for NaN: a NaN margin goes through the bound as before.
                if out.margin.safety_margin_m2 < accept_m2 {
                    return Ok(rejected(out.u(), out.margin.safety_margin_m2, energy_m2));
                }
                let bound = law.held_rise_m2(plant, x, &held, &out, period_s)?;
                Ok(LawOutput {
                    input: Input::from_slice(out.u()),
                    safety_margin_m2: out.margin.safety_margin_m2 - bound,
                    hold_bound_m2: bound,
                    energy_m2,
                })
            }
        }
    }
}

/// The name of a robot's law in every output.
pub(crate) fn law_name(fully_actuated: bool) -> &'static str {
    if fully_actuated { "ida-pbc" } else { "underactuated-energy" }
}

/// The level attitude at the heading of `rotation` (its `e1` projected on the horizontal;
/// the world's `x` axis when `e1` is vertical).
pub(crate) fn level_heading(rotation: &Matrix3<f64>) -> Matrix3<f64> {
    let e1 = rotation.column(0);
    let h = Vector3::new(e1.x, e1.y, 0.0);
    let b1 = if h.norm() > 1e-6 { h.normalize() } else { Vector3::x() };
    Matrix3::from_columns(&[b1, Vector3::z().cross(&b1), Vector3::z()])
}
