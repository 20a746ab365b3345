//! The paper's method: the reference governor `g' = -k_g (g - gbar)` (eq. governor) chasing the
//! local projected goal `gbar` (Definition 1, eq. lpg) inside the local safe set
//! `|q - g|^2 <= Delta E / (1 + eps)`, lifted to `x* = l(g, gbar)` (eqs. lift_funcs, rotRg).
//!
//! Theorem 1's argument is continuous in time; the loop moves `g` and `R*` by finite steps, so
//! each move is checked: the margin at the moved reference, for the current state, must be at
//! least `safety.accept_margin_m2`; otherwise shorter steps are tried (each half the last, up
//! to `safety.step_halvings`), and then the governor holds, as the theorem's governor does at
//! `Delta E = 0`. The reference in force therefore always had a non-negative margin when it was
//! applied. With rotor limits a move is also refused when its input asks for more than the
//! rotors give (the allocation's deficit breaks Lemma 1's matching, so the margin it passed is
//! void): the governor holds then (`holding_saturated`).

use std::ops::ControlFlow;

use anyhow::Result;
use hamnav_control::Reference;
use hamnav_governor::Governor;
use hamnav_hamiltonian::HamiltonianModel;
use nalgebra::{Matrix3, Point3};

use super::contract::{ReferenceStep, SafetyMethod, StepContext};
use crate::config::SafetyConfig;
use crate::flow::Flow;
use crate::record::StepStatus;

/// The reference governor with the sampled-time guard.
pub(crate) struct GovernorMethod {
    governor: Governor,
    reference: Reference,
    accept_margin_m2: f64,
    step_halvings: u32,
}

fn reference_of(g: &Governor) -> Result<Reference> {
    let pose = g.reference();
    Ok(Reference::new(pose.translation, pose.rotation)?)
}

impl GovernorMethod {
    /// A governor at `g0 = p(t0)` with the robot's attitude as its first `R*`.
    pub(crate) fn new(governor: Governor, safety: &SafetyConfig) -> Result<Self> {
        let reference = reference_of(&governor)?;
        Ok(Self {
            governor,
            reference,
            accept_margin_m2: safety.accept_margin_m2,
            step_halvings: safety.step_halvings,
        })
    }
}

impl<M: HamiltonianModel> SafetyMethod<M> for GovernorMethod {
    fn reference(&self) -> &Reference {
        &self.reference
    }

    fn position(&self) -> Point3<f64> {
        self.governor.position()
    }

    fn rotation(&self) -> Matrix3<f64> {
        self.governor.rotation()
    }

    fn bound_at_reference(&self) -> bool {
        true
    }

    fn update_reference(&mut self, ctx: &mut StepContext<'_, M>) -> Result<Flow<ReferenceStep>> {
        let in_force = *ctx.in_force;
        let backup = self.governor.clone();
        let mut gstep = self.governor.step(ctx.path, in_force.safety_margin_m2, ctx.dt_s)?;
        let mut step = ReferenceStep {
            applied: in_force,
            projected_goal_m: gstep.projected_goal,
            local_safe_radius_m: gstep.local_safe_radius_m,
            status: gstep.status.into(),
            accepted: true,
            shortened: false,
        };
        if gstep.status.is_holding() {
            return Ok(ControlFlow::Continue(step));
        }
        let mut dt_try = ctx.dt_s;
        let mut tries = 0;
        // Whether the last move tried failed for its input's deficit (not its margin).
        let mut saturated;
        loop {
            let candidate = reference_of(&self.governor)?;
            let dbar_c = ctx.sensed_m(&self.governor.position())?;
            let out_c =
                match ctx.control_above(&candidate, dbar_c, self.accept_margin_m2, "governor candidate") {
                    ControlFlow::Continue(o) => o,
                    ControlFlow::Break(end) => return Ok(ControlFlow::Break(end)),
                };
            let margin_ok = out_c.safety_margin_m2 >= self.accept_margin_m2;
            saturated = margin_ok && ctx.actuation.falls_short(&out_c.input);
            if margin_ok && !saturated {
                step.applied = out_c;
                self.reference = candidate;
                step.shortened = tries > 0;
                break;
            }
            self.governor = backup.clone();
            if tries >= self.step_halvings {
                step.accepted = false;
                break;
            }
            tries += 1;
            dt_try *= 0.5;
            gstep = self.governor.step(ctx.path, in_force.safety_margin_m2, dt_try)?;
            // A shortened step turns `R*` only part of the way to the lifted rotation (the same
            // fraction 2^-tries along the geodesic): the lifted heading can jump (a replanned
            // path that starts by stepping back), and a full jump costs attitude energy that no
            // shorter translation recovers, which held the governor for good. Proposition 1
            // holds for any fixed `R*`; the guard checks the margin of what is applied.
            let fraction = 0.5f64.powi(tries as i32);
            let r_old = backup.rotation();
            let turn = hamnav_lie::so3_log(&(r_old.transpose() * self.governor.rotation()));
            let r_part = r_old * hamnav_lie::so3_exp(&(turn * fraction));
            self.governor.set_rotation(r_part)?;
        }
        step.projected_goal_m = gstep.projected_goal;
        step.local_safe_radius_m = gstep.local_safe_radius_m;
        step.status = match (step.accepted, saturated) {
            (true, _) => gstep.status.into(),
            (false, true) => StepStatus::HoldingSaturated,
            (false, false) => StepStatus::HoldingStepGuard,
        };
        Ok(ControlFlow::Continue(step))
    }
}
