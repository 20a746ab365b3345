//! The energy-shaping (IDA-PBC) regulation controller of eq. (stab_ctrl_law) for any
//! [`HamiltonianModel`], learned or true:
//!
//! `u = B^dagger (q^x^T dU/dq - p^x M^-1 p - e(q, q*) - K_d M^-1 p)`,
//! `B^dagger = (B^T B)^-1 B^T`, `K_d = diag(k_v I, K_w)`,
//!
//! with the coordinate error `e` of eq. (coordinate_error), and the dynamic safety margin of
//! eq. (pbf) evaluated on the same terms, so that the navigation loop reads `u`, `H_d` and
//! `Delta E` from one [`ControllerOutput`].
//!
//! # Matching, and why `q^x^T dT/dq` is left alone
//!
//! The model's Hamilton's equations (eq. Ham_sys_pf_nlin), with `T = p^T M^-1(q) p / 2` and
//! `zeta = M^-1 p`, are `q' = q^x zeta` and `p' = -q^x^T (dT/dq + dU/dq) + p^x zeta + B u`.
//! With `B u = q^x^T dU/dq - p^x zeta - e - K_d zeta` (exact when `B` is invertible) the closed
//! loop is `p' = -q^x^T dT/dq - e - K_d zeta`. Along it,
//!
//! - `d/dt k_p |p - p*|^2 / 2 = k_p (p - p*)^T R v = e_p^T v` and
//!   `d/dt tr(K_R (I - R*^T R)) / 2 = e_R^T w`, so the potential terms give `zeta^T e`;
//! - `d/dt T = zeta^T p' + (dT/dq)^T q' = zeta^T p' + (dT/dq)^T q^x zeta`;
//!
//! hence `dH_d/dt = zeta^T e - zeta^T q^x^T dT/dq - zeta^T e - zeta^T K_d zeta
//! + (dT/dq)^T q^x zeta = -zeta^T K_d zeta`, which is Lemma 1 for a configuration-dependent
//! (learned) `M^-1(q)` too. The open-loop term `-q^x^T dT/dq` is exactly the kinetic part of
//! `-J^T grad_{q_e} H_d` in Appendix A's closed-loop error dynamics, so matching requires the
//! control to leave it in place: cancelling the whole `q^x^T dH/dq` (adding `q^x^T dT/dq` to
//! `B u`) would add `(dT/dq)^T q^x zeta = p^T (d/dt M^-1) p / 2` to `dH_d/dt` and break the
//! Lyapunov decrease. The law therefore needs `M^-1`, `B` and `dU/dq` only, never
//! [`HamiltonianModel::kinetic_gradient`]. The sign of the paper's `+q^x^T grad_q U` is the one
//! that cancels the `-q^x^T grad_q U` of the open loop.
//!
//! # States
//!
//! The robot measures `(q, zeta)`; [`Controller::compute`] takes that and forms the model's
//! momentum `p = M_theta(q) zeta` by a Cholesky solve with the model's `M_theta^-1(q)` (the
//! learned and the true momenta differ when the models do; `H_d` and the law use the model's).
//! [`Controller::compute_momentum`] takes `(q, p)` directly. Both reject a state at which
//! `M^-1(q)` is not positive definite: `H_d` is then not a Lyapunov function and `Delta E` would
//! not certify safety.
//!
//! # Pseudo-inverse
//!
//! `B^dagger` is applied through a one-sided Jacobi singular value decomposition of `B(q)`
//! (`u = V S^-1 U^T w`, equal to `(B^T B)^-1 B^T w` for full column rank but accurate to
//! `cond(B) eps` rather than the normal equations' `cond(B)^2 eps`), which also gives
//! `cond(B) = sigma_max / sigma_min`. When `cond(B)` exceeds
//! `input_matrix.max_condition_number` (or `B` is rank deficient) the controller returns
//! [`ControlError::IllConditionedInput`]. With fewer than six inputs the law is the paper's
//! least-squares one and matching is not exact: [`ControllerOutput::matching_residual`] reports
//! `|B u - w_d|`.

use hamnav_hamiltonian::{HamiltonianModel, ModelTerms, MomentumState, VelocityState};
use hamnav_lie::{Vector12, pose_from_coords};
use nalgebra::{Vector3, Vector6};

use crate::energy::{
    DesiredEnergy, Reference, attitude_error_rad, coordinate_error, desired_energy, energy_radius_m,
    safety_margin_m2,
};
use crate::error::ControlError;
use crate::gains::{ControlConfig, Gains};
use crate::output::{CertifiedMargin, LawCommand};
use crate::robust::MarginRule;
use crate::svd::SmallSvd;

/// Everything one evaluation of the controller produces, so that the navigation loop never
/// recomputes it. Fixed-size: evaluating does not allocate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerOutput {
    /// The input `u = B^dagger w_d` with the desired wrench `w_d = q^x^T dU/dq - p^x zeta - e -
    /// K_d zeta` (body frame), which `B u` equals when `B` is invertible
    /// ([`LawCommand::matching_residual`] positive when the model has fewer than six inputs and
    /// `w_d` is not reachable), and `cond(B)`.
    pub command: LawCommand,
    /// The dynamic safety margin `Delta E = dbar^2 - 2 H_d / k_p` of eq. (pbf), in m^2, or
    /// under [`MarginRule::Robust`] the conservative `dbar^2 - rho^2` of
    /// [`crate::RobustMargin`]; its energy radius is `sqrt(2 H_d / k_p)`.
    pub margin: CertifiedMargin,
    /// The model's generalized momentum `p = M_theta(q) zeta` used by the law and `H_d`.
    pub momentum: Vector6<f64>,
    /// The body velocity `zeta = [v, w]` (m/s, rad/s).
    pub velocity: Vector6<f64>,
    /// The coordinate error `e(q, q*)` of eq. (coordinate_error) (body frame).
    pub coordinate_error: Vector6<f64>,
    /// The position error `p - p*` in the world frame, in metres.
    pub position_error_m: Vector3<f64>,
    /// The geodesic attitude error `|log(R*^T R)|` in radians.
    pub attitude_error_rad: f64,
    /// The terms of the desired Hamiltonian, eq. (desired_hamiltonian).
    pub energy: DesiredEnergy,
    /// `H_d(x, x*)` in joules (the sum of [`Self::energy`]).
    pub desired_hamiltonian_j: f64,
    /// Lemma 1's `dH_d/dt = -zeta^T K_d zeta` (W) along the closed loop of the model (exact
    /// when `B` is invertible, i.e. [`LawCommand::matching_residual`] is zero).
    pub desired_hamiltonian_rate_w: f64,
}

impl ControllerOutput {
    /// The control input `u` (one entry per model input).
    pub fn u(&self) -> &[f64] {
        self.command.u()
    }

    /// Whether `Delta E >= 0`, i.e. the state lies in Proposition 1's safe invariant set.
    pub fn is_safe(&self) -> bool {
        self.margin.is_safe()
    }
}

/// The IDA-PBC regulation controller for a model `M` (owned, or borrowed as `&M`), with the
/// scratch storage its evaluation needs (so evaluating does not allocate).
pub struct Controller<M> {
    model: M,
    config: ControlConfig,
    terms: ModelTerms,
    margin: MarginRule,
}

impl<M: HamiltonianModel> Controller<M> {
    /// A controller for `model`. Errors when the model does not have between 1 and 6 inputs.
    pub fn new(model: M, config: ControlConfig) -> Result<Self, ControlError> {
        let input_dim = model.input_dim();
        if input_dim == 0 || input_dim > 6 {
            return Err(ControlError::UnsupportedInputDim { input_dim });
        }
        let terms = model.new_terms();
        Ok(Self { model, config, terms, margin: MarginRule::Nominal })
    }

    /// The controller with the safety margin evaluated by `rule` (the default is
    /// [`MarginRule::Nominal`], eq. pbf).
    pub fn with_margin(mut self, rule: MarginRule) -> Self {
        self.margin = rule;
        self
    }

    /// How the safety margin is evaluated.
    pub fn margin_rule(&self) -> &MarginRule {
        &self.margin
    }

    /// The model the controller shapes.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &ControlConfig {
        &self.config
    }

    /// The gains.
    pub fn gains(&self) -> &Gains {
        &self.config.gains
    }

    /// The control for a measured state `(q, zeta)`, regulating to `reference`, with the
    /// truncated obstacle distance `dbar(p*, O)` of the reference position (`f64::INFINITY`
    /// when there is no obstacle information).
    ///
    /// The momentum is the model's `p = M_theta(q) zeta` (a Cholesky solve with `M_theta^-1`).
    /// Errors when the state is not finite, `M^-1(q)` is not positive definite, `B(q)` is
    /// rank deficient or badly conditioned, or `dbar` is negative or NaN.
    pub fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<ControllerOutput, ControlError> {
        check_state(&x.q, &x.zeta, "velocity state")?;
        self.model.evaluate(&x.q, &mut self.terms);
        check_terms(&self.terms)?;
        let chol = self.terms.m_inv.cholesky().ok_or(ControlError::SingularMass)?;
        let p = chol.solve(&x.zeta);
        self.law(&x.q, &p, &x.zeta, reference, obstacle_distance_m)
    }

    /// The control for a state `(q, p)` in the model's momentum. Errors as [`Self::compute`].
    pub fn compute_momentum(
        &mut self,
        x: &MomentumState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<ControllerOutput, ControlError> {
        check_state(&x.q, &x.p, "momentum state")?;
        self.model.evaluate(&x.q, &mut self.terms);
        check_terms(&self.terms)?;
        if self.terms.m_inv.cholesky().is_none() {
            return Err(ControlError::SingularMass);
        }
        let zeta = self.terms.m_inv * x.p;
        self.law(&x.q, &x.p, &zeta, reference, obstacle_distance_m)
    }

    /// The desired Hamiltonian alone at a measured state `(q, zeta)` (with `p = M_theta zeta`).
    pub fn desired_energy(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
    ) -> Result<DesiredEnergy, ControlError> {
        check_state(&x.q, &x.zeta, "velocity state")?;
        self.model.evaluate(&x.q, &mut self.terms);
        check_terms(&self.terms)?;
        let chol = self.terms.m_inv.cholesky().ok_or(ControlError::SingularMass)?;
        let p = chol.solve(&x.zeta);
        Ok(desired_energy(&self.config.gains, &x.q, &p, &self.terms.m_inv, reference))
    }

    /// The desired Hamiltonian alone at `(q, p)`.
    pub fn desired_energy_momentum(
        &mut self,
        x: &MomentumState,
        reference: &Reference,
    ) -> Result<DesiredEnergy, ControlError> {
        check_state(&x.q, &x.p, "momentum state")?;
        self.model.evaluate(&x.q, &mut self.terms);
        check_terms(&self.terms)?;
        Ok(desired_energy(&self.config.gains, &x.q, &x.p, &self.terms.m_inv, reference))
    }

    /// Eq. (stab_ctrl_law) with `self.terms` evaluated at `q`.
    fn law(
        &self,
        q: &Vector12,
        p: &Vector6<f64>,
        zeta: &Vector6<f64>,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<ControllerOutput, ControlError> {
        if obstacle_distance_m.is_nan() || obstacle_distance_m < 0.0 {
            return Err(ControlError::InvalidParameter {
                field: "obstacle_distance_m".into(),
                value: format!("{obstacle_distance_m}"),
                reason: "must be a non-negative distance".into(),
            });
        }
        let gains = &self.config.gains;
        let terms = &self.terms;
        let (pos, r) = pose_from_coords(q);

        let e = coordinate_error(gains, q, reference);
        let energy = desired_energy(gains, q, p, &terms.m_inv, reference);

        // q^x^T dU/dq = [R^T g_p; sum_i hat(r_i)^T g_ri], hat(r)^T g = g x r.
        let g = &terms.grad_potential;
        let lin = r.transpose() * Vector3::new(g[0], g[1], g[2]);
        let mut ang = Vector3::zeros();
        for i in 0..3 {
            let ri = Vector3::new(q[3 + 3 * i], q[4 + 3 * i], q[5 + 3 * i]);
            let gi = Vector3::new(g[3 + 3 * i], g[4 + 3 * i], g[5 + 3 * i]);
            ang += gi.cross(&ri);
        }
        // p^x zeta = [p_v x w; p_v x v + p_w x w].
        let pv = Vector3::new(p[0], p[1], p[2]);
        let pw = Vector3::new(p[3], p[4], p[5]);
        let v = Vector3::new(zeta[0], zeta[1], zeta[2]);
        let w = Vector3::new(zeta[3], zeta[4], zeta[5]);
        let px_top = pv.cross(&w);
        let px_bottom = pv.cross(&v) + pw.cross(&w);
        // K_d zeta = [k_v v; K_w w].
        let damp_v = v * gains.k_v();
        let damp_w = gains.k_w() * w;
        let top = lin - px_top - damp_v;
        let bottom = ang - px_bottom - damp_w;
        let desired_wrench = Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z) - e;
        let dissipation = v.dot(&damp_v) + w.dot(&damp_w);

        let (input, input_condition_number) = self.pseudo_inverse_solve(&desired_wrench)?;
        let reached = terms.input_wrench(&input.as_slice()[..terms.input_dim()]);
        let matching_residual = (reached - desired_wrench).norm();
        if !all_finite(input.as_slice()) {
            return Err(ControlError::NonFinite { what: "control input" });
        }

        let h_d = energy.total_j();
        if !h_d.is_finite() {
            return Err(ControlError::NonFinite { what: "desired Hamiltonian" });
        }
        let k_p = gains.k_p();
        let position_error_m = pos - reference.position_m();
        let (safety_margin, certified_radius_m) = match &self.margin {
            MarginRule::Robust(robust) if robust.force_bound_n() > 0.0 => {
                let h_r = robust.attitude_energy_j(energy.rotation_j, &w);
                let radius_m2 = robust.certify(&position_error_m, &(r * v), h_r).radius_m2;
                (obstacle_distance_m * obstacle_distance_m - radius_m2, radius_m2.sqrt())
            }
            _ => (safety_margin_m2(obstacle_distance_m, h_d, k_p), energy_radius_m(h_d, k_p)),
        };
        Ok(ControllerOutput {
            command: LawCommand::new(
                input,
                terms.input_dim(),
                desired_wrench,
                matching_residual,
                input_condition_number,
            ),
            margin: CertifiedMargin {
                obstacle_distance_m,
                certified_radius_m,
                energy_radius_m: energy_radius_m(h_d, k_p),
                safety_margin_m2: safety_margin,
            },
            momentum: *p,
            velocity: *zeta,
            coordinate_error: e,
            position_error_m,
            attitude_error_rad: attitude_error_rad(&r, reference),
            energy,
            desired_hamiltonian_j: h_d,
            desired_hamiltonian_rate_w: -dissipation,
        })
    }

    /// `u = B^dagger w` through the SVD of `B`, with the condition check. Returns `u` padded
    /// to six entries and `cond(B)`.
    fn pseudo_inverse_solve(&self, w: &Vector6<f64>) -> Result<(Vector6<f64>, f64), ControlError> {
        let svd = SmallSvd::new(&self.terms.b)
            .ok_or(ControlError::NonFinite { what: "singular value decomposition of B(q)" })?;
        let largest = svd.largest();
        let smallest = svd.smallest();
        let max_condition_number = self.config.max_condition_number();
        if smallest.is_nan() || smallest <= 0.0 || largest > max_condition_number * smallest {
            return Err(ControlError::IllConditionedInput {
                condition_number: if smallest > 0.0 { largest / smallest } else { f64::INFINITY },
                largest_singular_value: largest,
                smallest_singular_value: smallest,
                max_condition_number,
            });
        }
        Ok((svd.solve(w), largest / smallest))
    }
}

/// Whether every entry is finite: `x * 0` is 0 for a finite `x` and NaN otherwise (a sum that
/// vectorizes, unlike a short-circuiting search).
#[inline]
fn all_finite(xs: &[f64]) -> bool {
    xs.iter().fold(0.0, |acc, x| acc + x * 0.0) == 0.0
}

fn check_state(q: &Vector12, y: &Vector6<f64>, what: &'static str) -> Result<(), ControlError> {
    if all_finite(q.as_slice()) && all_finite(y.as_slice()) {
        Ok(())
    } else {
        Err(ControlError::NonFinite { what })
    }
}

fn check_terms(terms: &ModelTerms) -> Result<(), ControlError> {
    if !all_finite(terms.m_inv.as_slice()) {
        return Err(ControlError::NonFinite { what: "model M^-1(q)" });
    }
    if !all_finite(terms.b.as_slice()) {
        return Err(ControlError::NonFinite { what: "model B(q)" });
    }
    if !(terms.potential.is_finite() && all_finite(terms.grad_potential.as_slice())) {
        return Err(ControlError::NonFinite { what: "model potential U(q) or dU/dq" });
    }
    Ok(())
}
