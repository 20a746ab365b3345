//! The zero-order hold covered (`docs/held-input.md`): how much the certified quantity of each
//! certificate can rise over one control period of length `h` during which the input is held
//! at `u_k = pi(x_k)` (eq. stab_ctrl_law evaluated once) and the plant, a rigid body that is
//! the controller's model, moves under it (eq. Ham_sys_pf_nlin with `u = u_k`).
//!
//! - **IDA-PBC** (Lemma 1, eq. pbf): along the held loop
//!   `dH_d/dt = -zeta^T K_d zeta + zeta^T Delta(t)`, `Delta(t) = w_d(x_k) - w_d(x(t))` (the
//!   law's desired wrench, which `B u_k` makes), so `H_d` rises by at most
//!   `int_0^h Delta^T K_d^-1 Delta / 4`, and with `|d/dt w_d| <= c0 + c1 s` (force; torque in
//!   the `K_w^-1` norm) `sup_t 2 (H_d(x(t)) - H_d(x_k)) / k_p <= (F(c_f) / k_v + F(c_tau)) /
//!   (2 k_p)`, `F(c0, c1) = h^3 (c0^2 / 3 + c0 c1 h / 4 + c1^2 h^2 / 20)`
//!   ([`HeldInput::energy_rise_m2`]).
//! - **The robust margin** (`docs/robustness.md`): `H_R` rises by at most `F(c_tau) / 4`, and
//!   each `max(V_eps, V_inf)` to at most `max(V_inf, min(A, B, C))` (the decrease outside
//!   `D` plus the first-order growth, Young's inequality against part of the decrease, or the
//!   largest growth in `h`); the certified radius is re-evaluated with the raised terms
//!   ([`HeldInput::robust_rise_m2`]).
//! - **The quadrotor's cascade** (`docs/quadrotor.md`): `Phi = ln(sqrt(E_p) + B / a) + kappa I`
//!   does not increase along the continuous loop; under the hold it rises by at most
//!   `delta Phi`, linear in the time integrals of the thrust and torque errors, whose rates
//!   are enclosed over the period's reachable boxes by interval arithmetic
//!   ([`HeldInput::cascade_rise_m2`]).
//!
//! Every bound is for the exact flow of the rigid body under the held wrench; the state
//! envelopes over the period follow from the energy of the held dynamics
//! (`d/dt (w^T J w / 2) = w . tau_k`, `d/dt (m |v|^2 / 2) = v . (net force)`).

use hamnav_hamiltonian::{HamiltonianModel, RigidBody, VelocityState};
use hamnav_lie::pose_from_coords;
use nalgebra::{Matrix3, Vector3};

use crate::controller::{Controller, ControllerOutput};
use crate::energy::Reference;
use crate::error::ControlError;
use crate::gains::Gains;
use crate::interval::{Dual, Interval, M3, Num, V3, mag_norm, mat_tr_vec, mat_vec, vee_tr_mul};
use crate::robust::{HeldGrowth, MarginRule, RobustMargin};
use crate::underactuated::{
    LyapunovConstants, UnderactuatedConfig, UnderactuatedController, UnderactuatedOutput,
};

/// The plant the held input acts on: a rigid body `M = diag(m I, J)` under gravity
/// (`U = m g e3^T p`) with a constant input matrix whose range holds the law's wrench (eq.
/// Ham_sys_pf_nlin; the true hexarotor and quadrotor). The bounds assume that the
/// controller's model is this plant, as the certificates do.
#[derive(Clone, Debug, PartialEq)]
pub struct HeldInput {
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    inertia_min_kg_m2: f64,
    inertia_max_kg_m2: f64,
    gravity_m_s2: f64,
}

/// Bounds over one held period of the rigid body's motion and of the rates of the IDA-PBC
/// wrench error (`docs/held-input.md`, section 1): at time `s` into the period the law's force
/// changes at most at `force_rate.0 + force_rate.1 s` (N/s) and its torque, in the `K_w^-1`
/// norm, at most at `torque_rate.0 + torque_rate.1 s` (sqrt(W) / s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct WrenchRates {
    pub(crate) force_rate: (f64, f64),
    pub(crate) torque_rate: (f64, f64),
    /// `V >= |v(t)|` (m/s).
    pub(crate) speed_max_m_s: f64,
    /// `E >= |p(t) - p*|` (m).
    pub(crate) error_max_m: f64,
    /// The period `h` (s).
    pub(crate) period_s: f64,
}

impl WrenchRates {
    /// `int_0^h |Delta(s)| ds` for `|Delta(s)| <= c0 s + c1 s^2 / 2`.
    fn integral((c0, c1): (f64, f64), h: f64) -> f64 {
        c0 * h * h / 2.0 + c1 * h.powi(3) / 6.0
    }

    /// `int_0^h |Delta(s)|^2 ds <= h^3 (c0^2 / 3 + c0 c1 h / 4 + c1^2 h^2 / 20)`.
    fn square_integral((c0, c1): (f64, f64), h: f64) -> f64 {
        h.powi(3) * (c0 * c0 / 3.0 + c0 * c1 * h / 4.0 + c1 * c1 * h * h / 20.0)
    }

    /// `G1 >= int_0^h |Delta_f(s)| ds` (N s).
    pub(crate) fn force_integral_n_s(&self) -> f64 {
        Self::integral(self.force_rate, self.period_s)
    }

    /// `G2 >= int_0^h |Delta_f(s)|^2 ds` (N^2 s).
    pub(crate) fn force_square_integral_n2_s(&self) -> f64 {
        Self::square_integral(self.force_rate, self.period_s)
    }

    /// `>= int_0^h |Delta_tau(s)|^2_{K_w^-1} ds` (J).
    pub(crate) fn torque_square_integral_j(&self) -> f64 {
        Self::square_integral(self.torque_rate, self.period_s)
    }
}

impl HeldInput {
    /// The plant of mass `mass_kg` (kg), body inertia `inertia_kg_m2` (kg m^2, about the
    /// centre of mass) and gravity `gravity_m_s2` (m/s^2). Errors, naming the field, when the
    /// mass is not positive and finite, gravity is negative or not finite, or the inertia is
    /// not symmetric positive definite.
    pub fn new(mass_kg: f64, inertia_kg_m2: &Matrix3<f64>, gravity_m_s2: f64) -> Result<Self, ControlError> {
        let bad = |field: &str, value: String, reason: &str| ControlError::InvalidParameter {
            field: field.into(),
            value,
            reason: reason.into(),
        };
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return Err(bad("held_input.mass_kg", format!("{mass_kg}"), "must be positive and finite"));
        }
        if !(gravity_m_s2.is_finite() && gravity_m_s2 >= 0.0) {
            return Err(bad("held_input.gravity_m_s2", format!("{gravity_m_s2}"), "must be finite and >= 0"));
        }
        let sym = (inertia_kg_m2 + inertia_kg_m2.transpose()) * 0.5;
        let eig = sym.symmetric_eigenvalues();
        let inverse = sym.cholesky().map(|c| c.inverse());
        let (Some(inertia_inv), true) = (
            inverse,
            inertia_kg_m2.iter().all(|x| x.is_finite())
                && (inertia_kg_m2 - inertia_kg_m2.transpose()).amax() <= 1e-12 * inertia_kg_m2.amax()
                && eig.min() > 0.0,
        ) else {
            return Err(bad(
                "held_input.inertia_kg_m2",
                format!("{:?}", inertia_kg_m2.as_slice()),
                "must be symmetric positive definite",
            ));
        };
        Ok(Self {
            mass_kg,
            inertia_kg_m2: sym,
            inertia_inv,
            inertia_min_kg_m2: eig.min(),
            inertia_max_kg_m2: eig.max(),
            gravity_m_s2,
        })
    }

    /// The plant of a [`RigidBody`] (its mass, inertia and gravity).
    pub fn for_body(body: &RigidBody) -> Result<Self, ControlError> {
        Self::new(body.mass_kg(), body.inertia_kg_m2(), body.gravity_m_s2())
    }

    /// The mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// The inertia (symmetrized), kg m^2.
    pub fn inertia_kg_m2(&self) -> &Matrix3<f64> {
        &self.inertia_kg_m2
    }

    /// Gravity, m/s^2.
    pub fn gravity_m_s2(&self) -> f64 {
        self.gravity_m_s2
    }

    /// The IDA-PBC certificate: an upper bound (m^2) of
    /// `sup_{t in [t_k, t_k + h]} 2 (H_d(x(t)) - H_d(x_k)) / k_p` when the input `out.u()`,
    /// computed at the measured state `x` (= `x_k`), is held for `period_s = h` (the
    /// `docs/held-input.md` derivation, section 1):
    /// `(F(c_f) / k_v + F(c_tau)) / (2 k_p)` with `F(c0, c1) = h^3 (c0^2 / 3 + c0 c1 h / 4 +
    /// c1^2 h^2 / 20)`, where `c0 + c1 s` bounds the rate of the law's force (N/s) and torque
    /// (in the `K_w^-1` norm) at time `s` into the period; about
    /// `h^3 (L_f^2 / k_v + L_tau^2) / (6 k_p)`. Zero at rest at the reference. Errors when
    /// the period is not positive and finite or the state or the output is not finite.
    pub fn energy_rise_m2(
        &self,
        gains: &Gains,
        x: &VelocityState,
        out: &ControllerOutput,
        period_s: f64,
    ) -> Result<f64, ControlError> {
        let rates = self.wrench_rates(gains, x, out, period_s, 0.0)?;
        // int (Delta^T K_d^-1 Delta) / 4 in J, times 2 / k_p.
        let rise_j =
            0.25 * (rates.force_square_integral_n2_s() / gains.k_v() + rates.torque_square_integral_j());
        Ok(2.0 * rise_j / gains.k_p())
    }

    /// The robust margin's certificate (`docs/robustness.md`): an upper bound (m^2) of the
    /// rise of its certified `rho^2 + 2 H_R / k_p` ([`RobustMargin::certify`]) over one held
    /// period of `period_s`, under any disturbance force of norm at most
    /// [`RobustMargin::force_bound_n`] (`docs/held-input.md`, section 2); `gains` are those
    /// the margin was built for. Infinite when the raised attitude energy is beyond the
    /// margin's grid. Errors as [`Self::energy_rise_m2`].
    pub fn robust_rise_m2(
        &self,
        gains: &Gains,
        robust: &RobustMargin,
        x: &VelocityState,
        out: &ControllerOutput,
        period_s: f64,
    ) -> Result<f64, ControlError> {
        let rates = self.wrench_rates(gains, x, out, period_s, robust.force_bound_n())?;
        let w = out.velocity.fixed_rows::<3>(3).into_owned();
        let v_world = x.rotation() * out.velocity.fixed_rows::<3>(0);
        let h_r = robust.attitude_energy_j(out.energy.rotation_j, &w);
        let h_r_max = h_r + 0.25 * rates.torque_square_integral_j();
        let growth = HeldGrowth {
            period_s,
            speed_max_m_s: rates.speed_max_m_s,
            error_max_m: rates.error_max_m,
            first_order_n_s: rates.force_integral_n_s(),
            second_order_n2_s: rates.force_square_integral_n2_s(),
        };
        let raised = robust.certify_raised(&out.position_error_m, &v_world, h_r_max, &growth, gains.k_v());
        let now = robust.certify(&out.position_error_m, &v_world, h_r).radius_m2;
        Ok(if raised.is_finite() { (raised - now).max(0.0) } else { f64::INFINITY })
    }

    /// The quadrotor's cascade certificate (`docs/quadrotor.md`, *A sharper margin*): an upper
    /// bound (m^2) of `sup_t rho_c(x(t))^2 - rho_c(x_k)^2` over one held period of
    /// `period_s`, `rho_c` the cascade radius (`out.cascade_radius_m`)
    /// (`docs/held-input.md`, section 3). `config` and `constants` are the law's,
    /// `reference` the one it regulated to. Infinite when the cascade certificate does not
    /// hold at `x` or its premises could fail within the period (the attitude energy reaching
    /// `k_r psi_1`, the thrust bound reaching the horizontal, or the desired attitude's
    /// construction degenerating). Errors as [`Self::energy_rise_m2`], and when the
    /// reference's heading is vertical.
    pub fn cascade_rise_m2(
        &self,
        config: &UnderactuatedConfig,
        constants: &LyapunovConstants,
        x: &VelocityState,
        reference: &Reference,
        out: &UnderactuatedOutput,
        period_s: f64,
    ) -> Result<f64, ControlError> {
        check_period(period_s)?;
        check_finite(x, out.command.desired_wrench.as_slice())?;
        if out.cascade_radius_m.is_none() {
            return Ok(f64::INFINITY);
        }
        let h = period_s;
        let g = &config.gains;
        let (k_p, k_v, k_r, k_w) = (g.k_p, g.k_v, g.k_r, g.k_w);
        let psi_1 = config.certificate.max_attitude_psi;
        let b1_ref = reference.rotation().column(0).into_owned();
        let heading = Vector3::new(b1_ref.x, b1_ref.y, 0.0);
        if heading.norm() < 1e-6 {
            return Err(ControlError::InvalidParameter {
                field: "reference.rotation".into(),
                value: format!("{:?}", reference.rotation().transpose().as_slice()),
                reason: "its x axis is vertical, so it gives no heading".into(),
            });
        }
        let law = QuadLaw {
            k_p,
            k_v,
            k_r,
            k_w,
            mass_kg: self.mass_kg,
            weight_n: Vector3::new(0.0, 0.0, self.mass_kg * self.gravity_m_s2),
            inertia_kg_m2: self.inertia_kg_m2,
            heading: heading.normalize(),
        };
        let rates = match self.cascade_rates(&law, x, out, h) {
            Some(r) => r,
            None => return Ok(f64::INFINITY),
        };

        // The perturbation channels (docs/held-input.md, section 3): on piece j the thrust
        // error |delta a| and the torque error |delta alpha| grow at most at L_a,j and L_alpha,j,
        // so |delta a(t)| <= D_a(t) = int_0^t L_a; then |eta_2| <= omega_1 D_a and
        // |eta_1| <= D_alpha + (omega_1 Omega + omega_2) D_a. The thrust error acts along b3,
        // which turns the desired attitude only through the tilt error.
        let m = constants.mass_kg;
        let j_inv_norm = 1.0 / self.inertia_min_kg_m2;
        let (f_lo, c_lo, tilt) = (rates.force_min_n, rates.cross_min, rates.tilt_max.min(1.0));
        let gamma = lambda_gain(c_lo);
        let omega_1 = k_v * gamma * tilt / f_lo;
        let omega_2 = k_v * rates.desired_rate_max_rad_s / f_lo
            + k_v * lambda_derivative_gain(c_lo) * tilt * rates.force_rate_max_n_s / (f_lo * f_lo)
            + (k_v * k_v / m - k_p).abs() * gamma * tilt / f_lo;
        let coupling = omega_1 * rates.desired_rate_max_rad_s + omega_2;
        let l_a = rates.thrust_rates_n_s.map(|l| l / self.mass_kg);
        let l_1 = std::array::from_fn::<f64, PIECES, _>(|j| {
            j_inv_norm * rates.torque_rates_n_m_s[j] + coupling * l_a[j]
        });
        let (i_a, _) = piecewise_integrals(&l_a, h);
        let (i_1, i_11) = piecewise_integrals(&l_1, h);
        let i_2 = omega_1 * i_a;

        // The cascade's constants.
        let c_a = constants.cascade_c2;
        let beta = constants.attitude_decay_per_s;
        let a = constants.force_gain;
        let weight = constants.weight_n;
        let kappa = a / (2.0 * m).sqrt();
        let ratio = 2.0 * k_r * (1.0 + c_a / k_r.sqrt()) / (k_r - c_a * c_a);
        let log_max = 0.5 * ratio.max(1.0).ln();
        let alpha_1 = (psi_1 * (2.0 - psi_1)).sqrt();

        // The attitude energy stays below k_r psi_1 over the period.
        let attitude_max = out.attitude_energy + k_r * alpha_1 * i_2 + i_11 / (4.0 * k_w);
        if attitude_max.is_nan() || attitude_max >= k_r * psi_1 {
            return Ok(f64::INFINITY);
        }
        // C' <= -beta C / 2 + ((k_r + sqrt(k_r) c_a) |eta_2| + (c_a + sqrt(k_r)) |eta_1|)
        // / (k_r - c_a^2) (|e_R| <= C, |e_W| <= sqrt(k_r) C).
        let sk = k_r.sqrt();
        let c_growth = ((k_r + sk * c_a) * i_2 + (c_a + sk) * i_1) / (k_r - c_a * c_a);
        let a_growth = log_max * (k_r * i_2 + (2.0 * k_r).sqrt() * i_1) / k_r;
        // sqrt(E_p)' gains m |delta a| |e_v| / (2 sqrt(E_p)) <= min(sqrt(m / 2), m V / (2 s_lo)) |delta a|.
        let s_lo = rates.position_energy_min_j.sqrt();
        let push = if s_lo > 0.0 {
            (0.5 * m).sqrt().min(m * rates.speed_max_m_s / (2.0 * s_lo))
        } else {
            (0.5 * m).sqrt()
        };
        let delta_phi = (a / weight) * push * i_a + 2.0 * kappa / beta * (c_growth + a_growth);

        let e_p = out.position_error_m;
        let e_v = out.velocity_m_s;
        let position_energy = 0.5 * k_p * e_p.norm_squared() + 0.5 * m * e_v.norm_squared();
        let Some((sigma, integral)) = constants.cascade_parts(
            g,
            psi_1,
            position_energy,
            out.attitude_psi,
            &out.attitude_error,
            &out.angular_velocity_error,
        ) else {
            return Ok(f64::INFINITY);
        };
        let s_max = sigma * (kappa * integral + delta_phi).exp() - weight / a;
        let radius_max = (2.0 / k_p).sqrt() * s_max;
        if !(a * s_max < weight && radius_max.is_finite() && delta_phi.is_finite()) {
            return Ok(f64::INFINITY);
        }
        let radius = out.cascade_radius_m.unwrap_or(f64::INFINITY);
        Ok((radius_max * radius_max - radius * radius).max(0.0))
    }

    /// `W >= |w(t)|` and `A_w >= |w'(t)|` over `[0, h]` under the held torque `tau_k`:
    /// `d/dt |w|_J <= |tau_k|_{J^-1}` (the gyroscopic term does no work), and
    /// `|J w x w| <= (lambda_max - lambda_min) |w|^2 / 2`.
    fn rotation_envelope(&self, w: &Vector3<f64>, torque: &Vector3<f64>, h: f64) -> (f64, f64) {
        let w_j = w.dot(&(self.inertia_kg_m2 * w)).max(0.0).sqrt();
        let tau_j = torque.dot(&(self.inertia_inv * torque)).max(0.0).sqrt();
        let w_max = (w_j + h * tau_j) / self.inertia_min_kg_m2.sqrt();
        let spread = self.inertia_max_kg_m2 - self.inertia_min_kg_m2;
        let w_rate = (torque.norm() + 0.5 * spread * w_max * w_max) / self.inertia_min_kg_m2;
        (w_max, w_rate)
    }

    /// The IDA-PBC rates and the envelope (`docs/held-input.md`, section 1), with a
    /// disturbance force of norm at most `force_bound_n` on the centre of mass.
    pub(crate) fn wrench_rates(
        &self,
        gains: &Gains,
        x: &VelocityState,
        out: &ControllerOutput,
        period_s: f64,
        force_bound_n: f64,
    ) -> Result<WrenchRates, ControlError> {
        check_period(period_s)?;
        check_finite(x, out.command.desired_wrench.as_slice())?;
        let h = period_s;
        let (m, g) = (self.mass_kg, self.gravity_m_s2);
        let (_, r) = pose_from_coords(&x.q);
        let v = x.zeta.fixed_rows::<3>(0).into_owned();
        let w = x.zeta.fixed_rows::<3>(3).into_owned();
        let wrench = &out.command.desired_wrench;
        let force = Vector3::new(wrench[0], wrench[1], wrench[2]);
        let torque = Vector3::new(wrench[3], wrench[4], wrench[5]);
        // The net force at t_k (body frame): the held force less the weight.
        let net = force - r.transpose() * Vector3::z() * (m * g);
        let (w_max, w_rate) = self.rotation_envelope(&w, &torque, h);
        // |w(s)| <= w0 + w1 s.
        let tau_j = torque.dot(&(self.inertia_inv * torque)).max(0.0).sqrt();
        let w0 = w.dot(&(self.inertia_kg_m2 * w)).max(0.0).sqrt() / self.inertia_min_kg_m2.sqrt();
        let w1 = tau_j / self.inertia_min_kg_m2.sqrt();
        let push = net.norm() + force_bound_n;
        // |v(s)| <= v0 + v1 s, |e(s)| <= e0 + V s.
        let v0 = v.norm();
        let v1 = push / m + 0.5 * g * w_max * h;
        let speed_max = v0 + v1 * h;
        let e0 = out.position_error_m.norm();
        let error_max = e0 + h * speed_max;
        let accel_max = push / m + g * h * w_max + speed_max * w_max;
        let (k_p, k_v) = (gains.k_p(), gains.k_v());
        // The force's rate, m g |w| + m (|v'| |w| + |v| |w'|) + k_v |v'| + k_p (|w| |e| + |v|),
        // with |e| at its largest: affine in s.
        let f0 =
            m * g * w0 + m * (accel_max * w0 + v0 * w_rate) + k_v * accel_max + k_p * (w0 * error_max + v0);
        let f1 = m * g * w1 + m * (accel_max * w1 + v1 * w_rate) + k_p * (w1 * error_max + v1);
        // The torque's rate in the K_w^-1 norm: |d/dt (J w x w)| + |e_R'| <= (spread |w'| +
        // |K_R|) |w|, over sqrt(lambda_min(K_w)); and |K_w w'|_{K_w^-1} = |w'|_{K_w} <=
        // sqrt(lambda_max(K_w, J)) |w'|_J, |J w'|_{J^-1} = |tau_k + J w x w|_{J^-1}.
        let k_w_min = gains.k_w().symmetric_eigenvalues().min();
        let k_r_max = gains.k_r().symmetric_eigenvalues().max();
        let spread = self.inertia_max_kg_m2 - self.inertia_min_kg_m2;
        let w_rate_j = tau_j + 0.5 * spread * w_max * w_max / self.inertia_min_kg_m2.sqrt();
        let damping = self.damping_gain(gains) * w_rate_j;
        let per = (spread * w_rate + k_r_max) / k_w_min.sqrt();
        Ok(WrenchRates {
            force_rate: (f0, f1),
            torque_rate: (damping + per * w0, per * w1),
            speed_max_m_s: speed_max,
            error_max_m: error_max,
            period_s: h,
        })
    }

    /// `sqrt(lambda_max(K_w, J))`: the largest generalized eigenvalue of `K_w` against `J`
    /// (`|a|_{K_w} <= sqrt(lambda_max) |a|_J`); `sqrt(10)` for the paper's `K_w = 10 J`.
    fn damping_gain(&self, gains: &Gains) -> f64 {
        // J = L L^T: lambda_max(L^-1 K_w L^-T).
        let Some(chol) = self.inertia_kg_m2.cholesky() else {
            return f64::INFINITY;
        };
        let l_inv = chol.l().try_inverse().unwrap_or_else(|| Matrix3::from_element(f64::INFINITY));
        let m = l_inv * gains.k_w() * l_inv.transpose();
        let m = (m + m.transpose()) * 0.5;
        m.symmetric_eigenvalues().max().max(0.0).sqrt()
    }

    /// The enclosures of the quadrotor law over the period's reachable boxes (section 3), or
    /// `None` when one is not finite or the construction could degenerate in a box.
    ///
    /// The period is cut into [`PIECES`] pieces; on the piece `[a, b]` the state lies in the
    /// box of its second-order Taylor expansion about `x_k` over `[a, b]` widened by the
    /// remainder: `e_p + s e_v + s^2 acc / 2 (+- b^3 J_p / 6)`, `e_v + s acc (+- b^2 J_p / 2)`,
    /// `R_k Exp(s w_k)` (+- entrywise `(b - a) |w_k| / 2 + e^{b |w_k|} b^2 A_w / 2`) and
    /// `w_k + s w_k' (+- b^2 A_w2 / 2)`, with `J_p = |f_k| W / m` bounding the jerk,
    /// `A_w >= |w'|` and `A_w2 = (lambda_max - lambda_min) W A_w / lambda_min >= |w''|`.
    fn cascade_rates(
        &self,
        law: &QuadLaw,
        x: &VelocityState,
        out: &UnderactuatedOutput,
        h: f64,
    ) -> Option<CascadeRates> {
        let m = self.mass_kg;
        let (_, r) = pose_from_coords(&x.q);
        let w = x.zeta.fixed_rows::<3>(3).into_owned();
        let thrust = out.command.desired_wrench[2];
        let torque = Vector3::new(
            out.command.desired_wrench[3],
            out.command.desired_wrench[4],
            out.command.desired_wrench[5],
        );
        let (w_max, w_rate) = self.rotation_envelope(&w, &torque, h);
        let spread = self.inertia_max_kg_m2 - self.inertia_min_kg_m2;
        let w_rate2 = spread * w_max * w_rate / self.inertia_min_kg_m2;
        let jerk = thrust.abs() * w_max / m;
        let b3 = r.column(2).into_owned();
        let acc = (b3 * thrust - law.weight_n) / m;
        let w_dot = self.inertia_inv * (torque + (self.inertia_kg_m2 * w).cross(&w));
        let e_p = out.position_error_m;
        let e_v = out.velocity_m_s;
        let pt = Interval::point;
        let mut rates = CascadeRates {
            thrust_rates_n_s: [0.0; PIECES],
            torque_rates_n_m_s: [0.0; PIECES],
            force_min_n: f64::INFINITY,
            cross_min: f64::INFINITY,
            force_rate_max_n_s: 0.0,
            desired_rate_max_rad_s: 0.0,
            tilt_max: 0.0,
            speed_max_m_s: 0.0,
            position_energy_min_j: f64::INFINITY,
        };
        let (k_p, mass) = (law.k_p, law.mass_kg);
        let dt = h / PIECES as f64;
        for piece in 0..PIECES {
            let (a, b) = (piece as f64 * dt, (piece + 1) as f64 * dt);
            let s = Interval { lo: a, hi: b };
            let s2 = Interval { lo: a * a, hi: b * b };
            let e_p_box = V3([0, 1, 2].map(|i| {
                pt(e_p[i])
                    + s * pt(e_v[i])
                    + s2 * pt(0.5 * acc[i])
                    + Interval::around(0.0, b.powi(3) * jerk / 6.0)
            }));
            let e_v_box =
                V3([0, 1, 2]
                    .map(|i| pt(e_v[i]) + s * pt(acc[i]) + Interval::around(0.0, 0.5 * b * b * jerk)));
            let middle = r * hamnav_lie::so3_exp(&(w * (0.5 * (a + b))));
            let spin = w.norm();
            let off = (0.5 * (b - a) * spin + (b * spin).exp() * 0.5 * b * b * w_rate).min(2.0);
            let r_box: M3<Interval> = [0, 1, 2]
                .map(|j| V3([0, 1, 2].map(|i| Interval::around(middle[(i, j)], off).clamp(-1.0, 1.0))));
            let w_box =
                V3([0, 1, 2]
                    .map(|i| pt(w[i]) + s * pt(w_dot[i]) + Interval::around(0.0, 0.5 * b * b * w_rate2)));
            // The rates of the held flow over the box.
            let e_v_rate = (r_box[2].scale(pt(thrust)) - V3::cst(&law.weight_n)).scale(pt(1.0 / m));
            // (R hat(w))_{:, j} = R (w x e_j).
            let e = |j: usize| V3::cst(&Vector3::ith(j, 1.0));
            let r_rate: M3<Interval> = [0, 1, 2].map(|j| mat_vec(&r_box, w_box.cross(e(j))));
            let jw = V3::left_mul(&self.inertia_kg_m2, w_box);
            let w_rate_box = V3::left_mul(&self.inertia_inv, V3::cst(&torque) + jw.cross(w_box));
            let dual = |v: &V3<Interval>, d: &V3<Interval>| V3([0, 1, 2].map(|i| Dual::new(v.0[i], d.0[i])));
            let terms = quad_law(
                law,
                dual(&e_p_box, &e_v_box),
                dual(&e_v_box, &e_v_rate),
                &[0, 1, 2].map(|j| dual(&r_box[j], &r_rate[j])),
                dual(&w_box, &w_rate_box),
            );
            let value = |v: &V3<Dual>| V3(v.0.map(|c| c.v));
            rates.thrust_rates_n_s[piece] = terms.thrust.d.mag();
            rates.torque_rates_n_m_s[piece] = mag_norm(&V3(terms.torque.0.map(|c| c.d)));
            rates.force_min_n = rates.force_min_n.min(value(&terms.desired_force).norm().lo);
            rates.cross_min = rates.cross_min.min(value(&terms.cross).norm().lo);
            rates.force_rate_max_n_s =
                rates.force_rate_max_n_s.max(mag_norm(&value(&terms.desired_force_rate)));
            rates.desired_rate_max_rad_s =
                rates.desired_rate_max_rad_s.max(mag_norm(&value(&terms.desired_angular_velocity)));
            rates.tilt_max = rates.tilt_max.max(terms.tilt.v.mag());
            rates.speed_max_m_s = rates.speed_max_m_s.max(mag_norm(&e_v_box));
            let energy = pt(0.5 * k_p) * e_p_box.0.map(Num::sqr).into_iter().fold(pt(0.0), |a, b| a + b)
                + pt(0.5 * mass) * e_v_box.0.map(Num::sqr).into_iter().fold(pt(0.0), |a, b| a + b);
            rates.position_energy_min_j = rates.position_energy_min_j.min(energy.lo.max(0.0));
        }
        let scalars = [
            rates.force_min_n,
            rates.cross_min,
            rates.force_rate_max_n_s,
            rates.desired_rate_max_rad_s,
            rates.tilt_max,
            rates.speed_max_m_s,
        ];
        let finite = rates
            .thrust_rates_n_s
            .iter()
            .chain(&rates.torque_rates_n_m_s)
            .chain(&scalars)
            .all(|x| x.is_finite());
        (finite && rates.force_min_n > 0.0 && rates.cross_min > 0.0).then_some(rates)
    }
}

/// Pieces of the period over which the quadrotor law's rates are enclosed.
const PIECES: usize = 8;

/// `(int_0^h D, int_0^h D^2)` for `D(s) = int_0^s L(sigma) d sigma`, `L = rates[j]` on the
/// `j`-th of `rates.len()` equal pieces of `[0, h]` (`D` piecewise linear).
fn piecewise_integrals(rates: &[f64], h: f64) -> (f64, f64) {
    let dt = h / rates.len() as f64;
    let (mut d, mut first, mut second) = (0.0, 0.0, 0.0);
    for &l in rates {
        first += dt * (d + 0.5 * l * dt);
        second += dt * (d * d + d * l * dt + l * l * dt * dt / 3.0);
        d += l * dt;
    }
    (first, second)
}

/// Enclosures over one period's reachable box (section 3).
struct CascadeRates {
    /// `sup |d/dt f|` of the law's thrust `f = F_d . b3` over each piece (N/s).
    thrust_rates_n_s: [f64; PIECES],
    /// `sup |d/dt tau_d|` of the law's torque over each piece (N m/s).
    torque_rates_n_m_s: [f64; PIECES],
    /// `inf |F_d|` (N).
    force_min_n: f64,
    /// `inf |b3_d x b1_c|`.
    cross_min: f64,
    /// `sup |F_d'|` along the design's closed loop (N/s).
    force_rate_max_n_s: f64,
    /// `sup |Omega_d|` (rad/s).
    desired_rate_max_rad_s: f64,
    /// `sup |b3 x b3_d|`.
    tilt_max: f64,
    /// `sup |e_v|` (m/s) and `inf E_p` (J) over the boxes.
    speed_max_m_s: f64,
    position_energy_min_j: f64,
}

/// `gamma(c) = sqrt(((1 + 1/c)^2 + 1/c^2 + 1) / 2)`: `|Lambda(F) y| <= gamma |y| / |F|` for
/// the angular velocity `Lambda(F) y` of the desired attitude when `F_d = F` moves at `y`
/// (`c = |b3_d x b1_c|`).
fn lambda_gain(c: f64) -> f64 {
    (((1.0 + 1.0 / c).powi(2) + 1.0 / (c * c) + 1.0) / 2.0).sqrt()
}

/// `Gamma(c)`: `|D Lambda(F)[z] y| <= Gamma |z| |y| / |F|^2` (section 3).
fn lambda_derivative_gain(c: f64) -> f64 {
    let g = lambda_gain(c);
    let col2 = 3.0 / (c * c) + 3.0 / c;
    let col1 = col2 + 2.0 / c + 3.0;
    2f64.sqrt() * g * g + (9.0 + col2 * col2 + col1 * col1).sqrt() / 2f64.sqrt()
}

fn check_period(period_s: f64) -> Result<(), ControlError> {
    if period_s.is_finite() && period_s > 0.0 {
        Ok(())
    } else {
        Err(ControlError::InvalidParameter {
            field: "period_s".into(),
            value: format!("{period_s}"),
            reason: "must be positive and finite".into(),
        })
    }
}

fn check_finite(x: &VelocityState, wrench: &[f64]) -> Result<(), ControlError> {
    if x.q.iter().chain(x.zeta.iter()).chain(wrench).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ControlError::NonFinite { what: "state or held wrench" })
    }
}

/// The quadrotor law's constants for the rigid-body plant (`docs/quadrotor.md`, *The law*).
pub(crate) struct QuadLaw {
    pub(crate) k_p: f64,
    pub(crate) k_v: f64,
    pub(crate) k_r: f64,
    pub(crate) k_w: f64,
    pub(crate) mass_kg: f64,
    /// `dU/dp` (N).
    pub(crate) weight_n: Vector3<f64>,
    pub(crate) inertia_kg_m2: Matrix3<f64>,
    /// `b1_c`, the unit horizontal heading.
    pub(crate) heading: Vector3<f64>,
}

/// What [`quad_law`] returns.
pub(crate) struct QuadTerms<T> {
    pub(crate) thrust: T,
    pub(crate) torque: V3<T>,
    pub(crate) desired_force: V3<T>,
    pub(crate) desired_force_rate: V3<T>,
    pub(crate) cross: V3<T>,
    pub(crate) desired_angular_velocity: V3<T>,
    /// `|b3 x b3_d|`, the sine of the tilt error.
    pub(crate) tilt: T,
}

/// `u / |u|` and its first two derivatives from those of `x` (as in `underactuated.rs`).
fn unit_derivatives<T: Num>(x: V3<T>, x_dot: V3<T>, x_ddot: V3<T>) -> (V3<T>, V3<T>, V3<T>) {
    let n = x.norm();
    let div = |a: V3<T>| V3(a.0.map(|c| c / n));
    let u = div(x);
    let n_dot = u.dot(x_dot);
    let u_dot = div(x_dot - u.scale(n_dot));
    let n_ddot = u_dot.dot(x_dot) + u.dot(x_ddot);
    let u_ddot = div(x_ddot - u_dot.scale(T::cst(2.0) * n_dot) - u.scale(n_ddot));
    (u, u_dot, u_ddot)
}

/// The under-actuated law of `UnderactuatedController::compute` for the rigid-body plant,
/// generic over the arithmetic: thrust `f = F_d . b3` and torque `tau_d = J alpha_d - J w x w`
/// from the world position error `e_p`, world velocity `e_v`, rotation `R` (by columns) and
/// body rate `w`.
pub(crate) fn quad_law<T: Num>(k: &QuadLaw, e_p: V3<T>, e_v: V3<T>, r: &M3<T>, w: V3<T>) -> QuadTerms<T> {
    let c = T::cst;
    let (kp, kv) = (c(k.k_p), c(k.k_v));
    let grad_p = V3::cst(&k.weight_n);
    let f_d = grad_p - e_p.scale(kp) - e_v.scale(kv);
    let b3 = r[2];
    let thrust = f_d.dot(b3);
    let acc = V3((b3.scale(thrust) - grad_p).0.map(|x| x / c(k.mass_kg)));
    // b3' = R (w x e3) = R (w_y, -w_x, 0).
    let b3_dot = r[0].scale(w.0[1]) - r[1].scale(w.0[0]);
    let f_d_dot = -e_v.scale(kp) - acc.scale(kv);
    let thrust_dot = f_d_dot.dot(b3) + f_d.dot(b3_dot);
    let jerk = V3((b3.scale(thrust_dot) + b3_dot.scale(thrust)).0.map(|x| x / c(k.mass_kg)));
    let f_d_ddot = -acc.scale(kp) - jerk.scale(kv);
    let (b3_d, b3_d_dot, b3_d_ddot) = unit_derivatives(f_d, f_d_dot, f_d_ddot);
    let b1_c = V3::cst(&k.heading);
    let cross = b3_d.cross(b1_c);
    let (b2_d, b2_d_dot, b2_d_ddot) = unit_derivatives(cross, b3_d_dot.cross(b1_c), b3_d_ddot.cross(b1_c));
    let b1_d = b2_d.cross(b3_d);
    let b1_d_dot = b2_d_dot.cross(b3_d) + b2_d.cross(b3_d_dot);
    let b1_d_ddot = b2_d_ddot.cross(b3_d) + b2_d_dot.cross(b3_d_dot).scale(c(2.0)) + b2_d.cross(b3_d_ddot);
    let r_d = [b1_d, b2_d, b3_d];
    let r_d_dot = [b1_d_dot, b2_d_dot, b3_d_dot];
    let r_d_ddot = [b1_d_ddot, b2_d_ddot, b3_d_ddot];
    let omega_d = vee_tr_mul(&r_d, &r_d_dot);
    let omega_d_dot = vee_tr_mul(&r_d, &r_d_ddot);
    let e_r = vee_tr_mul(&r_d, r);
    let w_d_body = mat_tr_vec(r, mat_vec(&r_d, omega_d));
    let e_w = w - w_d_body;
    let feed_forward = mat_tr_vec(r, mat_vec(&r_d, omega_d_dot));
    let alpha_d = -e_r.scale(c(k.k_r)) - e_w.scale(c(k.k_w)) - (w.cross(w_d_body) - feed_forward);
    let jw = V3::left_mul(&k.inertia_kg_m2, w);
    let torque = V3::left_mul(&k.inertia_kg_m2, alpha_d) - jw.cross(w);
    QuadTerms {
        thrust,
        torque,
        desired_force: f_d,
        desired_force_rate: f_d_dot,
        cross,
        desired_angular_velocity: omega_d,
        tilt: b3.cross(b3_d).norm(),
    }
}

// The laws' own entry points to the bounds (here, not in the laws' modules, so that the bound
// depends on the laws and not the other way round).
impl<M: HamiltonianModel> Controller<M> {
    /// An upper bound (m^2) of how much the margin's certified quantity (`2 H_d / k_p`, or
    /// under [`MarginRule::Robust`] the robust radius squared) can rise over one control period
    /// of `period_s` during which `out`'s input, computed at `x`, is held on `plant` (the
    /// model's rigid body): [`HeldInput::energy_rise_m2`] or [`HeldInput::robust_rise_m2`]
    /// (`docs/held-input.md`). `Delta E - bound >= 0` at `x` keeps `|p(t) - p*| <= dbar` over
    /// the whole period. Errors when the period is not positive and finite or the state is not
    /// finite.
    pub fn held_rise_m2(
        &self,
        plant: &HeldInput,
        x: &VelocityState,
        out: &ControllerOutput,
        period_s: f64,
    ) -> Result<f64, ControlError> {
        match self.margin_rule() {
            MarginRule::Robust(robust) if robust.force_bound_n() > 0.0 => {
                plant.robust_rise_m2(self.gains(), robust, x, out, period_s)
            }
            _ => plant.energy_rise_m2(self.gains(), x, out, period_s),
        }
    }
}

impl<M: HamiltonianModel> UnderactuatedController<M> {
    /// An upper bound (m^2) of how much the certified radius squared
    /// (`out.certified_radius_m`, the smaller of the cascade and `V` radii) can rise over one
    /// control period of `period_s` during which `out`'s input, computed at `x` for
    /// `reference`, is held on `plant` (the model's rigid body): every later certified radius
    /// is at most the cascade radius, so the bound is [`HeldInput::cascade_rise_m2`] plus
    /// `rho_c^2 - out.certified_radius_m^2` (`docs/held-input.md`, section 3); infinite when
    /// the cascade certificate does not hold. Errors when the period is not positive and
    /// finite or the state is not finite.
    pub fn held_rise_m2(
        &self,
        plant: &HeldInput,
        x: &VelocityState,
        reference: &Reference,
        out: &UnderactuatedOutput,
        period_s: f64,
    ) -> Result<f64, ControlError> {
        let cascade = plant.cascade_rise_m2(self.config(), self.constants(), x, reference, out, period_s)?;
        let gap = out
            .cascade_radius_m
            .map_or(f64::INFINITY, |c| c * c - out.margin.certified_radius_m * out.margin.certified_radius_m);
        Ok(cascade + gap.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ControlConfig, Controller, UnderactuatedController};
    use hamnav_hamiltonian::{Dynamics, Integrator, MomentumState, STANDARD_GRAVITY_M_S2};
    use hamnav_lie::so3_exp;

    const H: f64 = 1.0 / 120.0;
    /// Fine steps per period for the reference trajectories.
    const FINE: usize = 128;

    fn quadrotor_body() -> RigidBody {
        // B = I: the law's wrench [f e3; tau] is reached exactly, as with the rotor map.
        RigidBody::new(
            0.027,
            Matrix3::from_diagonal(&Vector3::new(1.4e-5, 1.4e-5, 2.17e-5)),
            STANDARD_GRAVITY_M_S2,
        )
        .unwrap()
    }

    /// The held trajectory over one period in `FINE` RK4 steps (the states, the first one
    /// included).
    fn held_path(body: &RigidBody, x: &VelocityState, u: &[f64]) -> Vec<VelocityState> {
        let mut d = Dynamics::new(body);
        let mut m: MomentumState = d.to_momentum(x).unwrap();
        let mut path = vec![*x];
        for _ in 0..FINE {
            m = d.step_momentum(&m, u, H / FINE as f64, Integrator::LieRk4);
            path.push(d.to_velocity(&m));
        }
        path
    }

    fn states() -> Vec<(VelocityState, Reference)> {
        let reference =
            Reference::new(Vector3::new(0.1, -0.05, 0.02), so3_exp(&Vector3::new(0.0, 0.0, 0.3))).unwrap();
        let at = |p: [f64; 3], r: [f64; 3], v: [f64; 3], w: [f64; 3]| {
            VelocityState::from_pose(
                &Vector3::from(p),
                &so3_exp(&Vector3::from(r)),
                &Vector3::from(v),
                &Vector3::from(w),
            )
        };
        vec![
            (at([0.0, 0.0, 0.0], [0.04, -0.03, 0.3], [0.05, 0.0, -0.02], [0.1, -0.2, 0.05]), reference),
            (at([0.2, 0.1, -0.1], [-0.06, 0.02, 0.25], [-0.1, 0.08, 0.05], [-0.3, 0.1, 0.2]), reference),
            (at([0.1, -0.05, 0.02], [0.0, 0.0, 0.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), reference),
        ]
    }

    /// The generic law on `f64` is the controller's law (thrust and torque), up to rounding.
    #[test]
    fn generic_law_is_the_controllers() {
        let body = quadrotor_body();
        let config = UnderactuatedConfig::crazyflie();
        let mut c = UnderactuatedController::new(&body, config.clone()).unwrap();
        let held = HeldInput::for_body(&body).unwrap();
        for (x, reference) in states() {
            let out = c.compute(&x, &reference, f64::INFINITY).unwrap();
            let law = quad_law_of(&held, &config, &reference);
            let r = x.rotation();
            let cols = [0, 1, 2].map(|j| V3::cst(&r.column(j).into_owned()));
            let w = x.zeta.fixed_rows::<3>(3).into_owned();
            let t = quad_law::<f64>(
                &law,
                V3::cst(&out.position_error_m),
                V3::cst(&out.velocity_m_s),
                &cols,
                V3::cst(&w),
            );
            assert!(
                (t.thrust - out.command.desired_wrench[2]).abs() <= 1e-14,
                "{} vs {}",
                t.thrust,
                out.command.desired_wrench[2]
            );
            for i in 0..3 {
                let (a, b) = (t.torque.0[i], out.command.desired_wrench[3 + i]);
                assert!(
                    (a - b).abs() <= 1e-12 * out.command.desired_wrench.fixed_rows::<3>(3).norm().max(1e-9),
                    "{a} vs {b}"
                );
            }
        }
    }

    fn quad_law_of(held: &HeldInput, config: &UnderactuatedConfig, reference: &Reference) -> QuadLaw {
        let b1 = reference.rotation().column(0).into_owned();
        let g = &config.gains;
        QuadLaw {
            k_p: g.k_p,
            k_v: g.k_v,
            k_r: g.k_r,
            k_w: g.k_w,
            mass_kg: held.mass_kg,
            weight_n: Vector3::new(0.0, 0.0, held.mass_kg * held.gravity_m_s2),
            inertia_kg_m2: held.inertia_kg_m2,
            heading: Vector3::new(b1.x, b1.y, 0.0).normalize(),
        }
    }

    /// Along the held trajectory (fine RK4 steps), the law's thrust and torque change no
    /// faster than the enclosures of `cascade_rates`, and `|F_d|`, `|b3_d x b1_c|`, `|F_d'|`,
    /// `|Omega_d|` stay within theirs.
    #[test]
    fn enclosures_contain_the_held_flow() {
        let body = quadrotor_body();
        let config = UnderactuatedConfig::crazyflie();
        let mut c = UnderactuatedController::new(&body, config.clone()).unwrap();
        let held = HeldInput::for_body(&body).unwrap();
        for (x, reference) in states() {
            let out = c.compute(&x, &reference, f64::INFINITY).unwrap();
            let law = quad_law_of(&held, &config, &reference);
            let rates = held.cascade_rates(&law, &x, &out, H).unwrap();
            let path = held_path(&body, &x, out.u());
            let outs: Vec<UnderactuatedOutput> =
                path.iter().map(|s| c.compute(s, &reference, f64::INFINITY).unwrap()).collect();
            let dt = H / FINE as f64;
            let per_piece = FINE / PIECES;
            let (mut thrust_ratio, mut torque_ratio) = (0.0f64, 0.0f64);
            for k in 1..FINE {
                let d =
                    (outs[k + 1].command.desired_wrench - outs[k - 1].command.desired_wrench) / (2.0 * dt);
                // The piece of s = k dt (both at a boundary).
                let (lo, hi) = if k % per_piece == 0 {
                    (k / per_piece - 1, k / per_piece)
                } else {
                    (k / per_piece, k / per_piece)
                };
                let thrust = rates.thrust_rates_n_s[lo].max(rates.thrust_rates_n_s[hi]);
                let torque = rates.torque_rates_n_m_s[lo].max(rates.torque_rates_n_m_s[hi]);
                assert!(d[2].abs() <= thrust, "thrust rate {} > {thrust} at step {k}", d[2].abs());
                assert!(d.fixed_rows::<3>(3).norm() <= torque, "torque rate at step {k}");
                thrust_ratio = thrust_ratio.max(d[2].abs() / thrust);
                torque_ratio = torque_ratio.max(d.fixed_rows::<3>(3).norm() / torque);
            }
            for (o, s) in outs.iter().zip(&path) {
                assert!(o.desired_force_n.norm() >= rates.force_min_n);
                assert!(o.desired_angular_velocity.norm() <= rates.desired_rate_max_rad_s);
                let b3 = s.rotation().column(2).into_owned();
                assert!(b3.cross(&o.desired_rotation.column(2)).norm() <= rates.tilt_max);
                assert!(o.velocity_m_s.norm() <= rates.speed_max_m_s);
                let energy = 0.5 * config.gains.k_p * o.position_error_m.norm_squared()
                    + 0.5 * held.mass_kg * o.velocity_m_s.norm_squared();
                assert!(energy >= rates.position_energy_min_j);
            }
            println!(
                "thrust rate at most {thrust_ratio:.3} of its enclosure, torque rate at most {torque_ratio:.3}, |F_d| >= {:.4} N, |c| >= {:.4}",
                rates.force_min_n, rates.cross_min
            );
        }
    }

    /// Along the held trajectory of the hexarotor, the IDA-PBC wrench changes no faster than
    /// the affine bounds of `wrench_rates` (the torque in the `K_w^-1` norm), and the speed and
    /// position error stay below `V`, `E`.
    #[test]
    fn ida_pbc_rates_bound_the_held_flow() {
        let body = RigidBody::paper_hexarotor();
        let config = ControlConfig::paper_hexarotor();
        let held = HeldInput::for_body(&body).unwrap();
        let mut c = Controller::new(&body, config.clone()).unwrap();
        let k_w_inv = config.gains.k_w().try_inverse().unwrap();
        let reference =
            Reference::new(Vector3::new(0.5, -0.3, 1.0), so3_exp(&Vector3::new(0.2, 0.1, -0.4))).unwrap();
        let at = |p: [f64; 3], r: [f64; 3], v: [f64; 3], w: [f64; 3]| {
            VelocityState::from_pose(
                &Vector3::from(p),
                &so3_exp(&Vector3::from(r)),
                &Vector3::from(v),
                &Vector3::from(w),
            )
        };
        let starts = [
            at([-1.0, 0.8, 0.2], [-0.5, 0.3, 0.6], [0.3, -0.5, 0.2], [1.0, -2.0, 0.5]),
            at([0.4, -0.2, 1.1], [0.25, 0.1, -0.3], [-0.8, 0.1, 0.4], [-3.0, 1.0, 2.0]),
            at([0.5, -0.3, 1.0], [0.5, 0.1, -0.4], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ];
        for x in starts {
            let out = c.compute(&x, &reference, f64::INFINITY).unwrap();
            let rates = held.wrench_rates(&config.gains, &x, &out, H, 0.0).unwrap();
            let path = held_path(&body, &x, out.u());
            let outs: Vec<ControllerOutput> =
                path.iter().map(|s| c.compute(s, &reference, f64::INFINITY).unwrap()).collect();
            let dt = H / FINE as f64;
            let (mut lf, mut lt) = (0.0f64, 0.0f64);
            for k in 1..FINE {
                let d =
                    (outs[k + 1].command.desired_wrench - outs[k - 1].command.desired_wrench) / (2.0 * dt);
                let s = k as f64 * dt;
                let force = d.fixed_rows::<3>(0).norm();
                let tau = d.fixed_rows::<3>(3).into_owned();
                let torque = tau.dot(&(k_w_inv * tau)).sqrt();
                assert!(force <= rates.force_rate.0 + rates.force_rate.1 * s, "force rate {force} at {s}");
                assert!(
                    torque <= rates.torque_rate.0 + rates.torque_rate.1 * s,
                    "torque rate {torque} at {s}"
                );
                lf = lf.max(force / (rates.force_rate.0 + rates.force_rate.1 * s));
                lt = lt.max(torque / (rates.torque_rate.0 + rates.torque_rate.1 * s));
            }
            for o in &outs {
                assert!(o.velocity.fixed_rows::<3>(0).norm() <= rates.speed_max_m_s);
                assert!(o.position_error_m.norm() <= rates.error_max_m);
            }
            println!("force rate at most {lf:.3} of its bound, torque rate at most {lt:.3} of its bound");
        }
    }
}
