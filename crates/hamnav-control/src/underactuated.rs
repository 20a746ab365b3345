//! Energy-based control of the under-actuated SE(3) Hamiltonian system (a quadrotor: every
//! thrust along body z, `B(q)` 6 x 4), after Duong & Atanasov (RSS 2021, section on
//! energy-based control for under-actuated systems), for any [`HamiltonianModel`]:
//!
//! - the position part of the paper's `H_d` (eq. desired_hamiltonian) shapes a desired thrust
//!   vector `F_d = dU/dp - k_p (p - p*) - k_v p'` (world frame; `dU/dp` is the model's
//!   gravity compensation);
//! - the desired attitude `R_d = [b1_d, b2_d, b3_d]` is built from the thrust direction
//!   `b3_d = F_d / |F_d|` and the reference heading `b1_c` (`b2_d = b3_d x b1_c / |.|`,
//!   `b1_d = b2_d x b3_d`), with its angular velocity `Omega_d` and acceleration `Omega_d'`
//!   from the exact derivatives of `F_d` along the model's closed loop;
//! - the attitude is shaped with `k_r Psi(R, R_d)`, `Psi = tr(I - R_d^T R) / 2`, and damped
//!   with `k_w`: the desired angular acceleration is
//!   `alpha_d = -k_r e_R - k_w e_W - (w x R^T R_d Omega_d - R^T R_d Omega_d')`,
//!   `e_R = (R_d^T R - R^T R_d)^vee / 2`, `e_W = w - R^T R_d Omega_d`;
//! - the desired body wrench `w_d = [f e3; tau_d]`, the thrust `f = F_d . b3` along body z
//!   and `tau_d` the model's torque for `alpha_d` (its `M(q)`, `dM/dt`, `dT/dq`, `dU/dq` and
//!   `p^x zeta`, as eq. Ham_sys_pf_nlin), is mapped to the inputs by `u = B^dagger w_d` (the
//!   model's `B(q)`). The lateral part of `R^T F_d`, which no input makes, is left out of `w_d`
//!   rather than handed to the least squares: with a learned `B` whose force rows are off by
//!   0.03%, asking `B^dagger` for a 0.1 N lateral force buys it with torque errors several
//!   times the needed 1e-4 N m (measured: 115 of 200 learned-model trials failed so).
//!
//! Its Lyapunov function (derivation, constants and conditions in `docs/quadrotor.md`) is
//! `V = k_p |e_p|^2 / 2 + m |e_v|^2 / 2 + c1 e_p . e_v + gamma (k_r Psi + |e_W|^2 / 2 + c2 e_R . e_W)`
//! with `e_p = p - p*`, `e_v = p'`; `V' < 0` away from the equilibrium while
//! `Psi < psi_1 < 1`, `|e_p| <= e_max` and `|e_v| <= v_max`, and
//! `k_p e_max + k_v v_max < |dU/dp|` (the thrust never has to point down). The attitude energy
//! `E_R = k_r Psi + |e_W|^2 / 2` never increases, so `E_R < k_r psi_1` at the start keeps
//! `Psi < psi_1`; the sublevel set `V < lambda_z min(e_max^2, v_max^2 s^2)` inside it is
//! invariant ([`UnderactuatedOutput::certified`]). There, as in Proposition 1,
//! `|p(t) - p*|^2 <= V(0) / lambda_e`, and the dynamic safety margin is
//! `Delta E = dbar^2 - V / lambda_e` (`-inf` outside the certified set).
//!
//! The certificate assumes what the quadrotor models here satisfy: a translational mass
//! `m I` that does not change (the true body; `known-mass` learned models), a potential whose
//! position gradient is constant (gravity, or the learned `w^T p + s V(r)`), and the input
//! reaching `w_d` but for its lateral force (`B`'s range holds every `[f e3; tau]`). The law
//! itself runs with any model; with a learned `J^-1(R)` and `B(R)` it is exact for the model.

use std::path::Path;

use hamnav_hamiltonian::{HamiltonianModel, ModelTerms, VelocityState};
use hamnav_lie::{Vector12, pose_from_coords, q_cross, vee};
use nalgebra::{Matrix2, Matrix3, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::energy::Reference;
use crate::error::ControlError;
use crate::gains::DEFAULT_MAX_CONDITION_NUMBER;
use crate::output::{CertifiedMargin, LawCommand};
use crate::regulation::{RegulationLaw, RegulationSample};
use crate::svd::SmallSvd;

/// Gains and certificate bounds of the under-actuated law, read from TOML
/// (`configs/control-quadrotor.toml`). Missing fields take the Crazyflie-class defaults of
/// [`UnderactuatedConfig::crazyflie`]; unknown fields are errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnderactuatedConfig {
    /// The gains.
    #[serde(default)]
    pub gains: UnderactuatedGains,
    /// The bounds of the region in which the Lyapunov decrease is certified.
    #[serde(default)]
    pub certificate: CertificateBounds,
    /// The pseudo-inverse's limit.
    #[serde(default)]
    pub input_matrix: InputMatrixLimit,
}

/// The gains: force level for the position (`k_p`, `k_v`), acceleration level for the
/// attitude (`k_r`, `k_w`: the closed loop is `e_W' = -k_r e_R - k_w e_W`, whatever `J`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnderactuatedGains {
    /// Position stiffness (N/m).
    pub k_p: f64,
    /// Linear damping (N s/m).
    pub k_v: f64,
    /// Attitude stiffness per unit inertia (1/s^2).
    pub k_r: f64,
    /// Angular damping per unit inertia (1/s).
    pub k_w: f64,
}

/// The region of the certificate (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CertificateBounds {
    /// `psi_1` in `(0, 1)`: the largest `Psi = 1 - cos(angle)` of the attitude error
    /// (0.25 is 41.4 degrees).
    pub max_attitude_psi: f64,
    /// `e_max` (m).
    pub max_position_error_m: f64,
    /// `v_max` (m/s).
    pub max_speed_m_s: f64,
}

/// The largest accepted condition number of `B(q)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputMatrixLimit {
    /// `sigma_max / sigma_min` of `B(q)` at most this.
    pub max_condition_number: f64,
}

impl Default for UnderactuatedGains {
    fn default() -> Self {
        UnderactuatedConfig::crazyflie().gains
    }
}

impl Default for CertificateBounds {
    fn default() -> Self {
        UnderactuatedConfig::crazyflie().certificate
    }
}

impl Default for InputMatrixLimit {
    fn default() -> Self {
        Self { max_condition_number: DEFAULT_MAX_CONDITION_NUMBER }
    }
}

impl Default for UnderactuatedConfig {
    fn default() -> Self {
        Self::crazyflie()
    }
}

impl UnderactuatedConfig {
    /// The Crazyflie-class defaults (`configs/control-quadrotor.toml`): position loop 1.5 rad/s
    /// at damping 0.8 for `m = 0.027 kg` (`k_p = m w^2`, `k_v = 2 z w m`), attitude loop
    /// 8 rad/s at 0.8 (`k_r = 64`, `k_w = 12.8`), certified for `Psi < 0.25`,
    /// `|e_p| <= 2 m`, `|e_v| <= 1 m/s` (`k_p e_max + k_v v_max` = 70% of the weight).
    pub fn crazyflie() -> Self {
        Self {
            gains: UnderactuatedGains { k_p: 0.06075, k_v: 0.0648, k_r: 64.0, k_w: 12.8 },
            certificate: CertificateBounds {
                max_attitude_psi: 0.25,
                max_position_error_m: 2.0,
                max_speed_m_s: 1.0,
            },
            input_matrix: InputMatrixLimit { max_condition_number: DEFAULT_MAX_CONDITION_NUMBER },
        }
    }

    /// Checks every field (positive and finite; `max_attitude_psi` in `(0, 1)`;
    /// `max_condition_number >= 1`), naming the field and value.
    pub fn validate(&self) -> Result<(), ControlError> {
        let g = &self.gains;
        let c = &self.certificate;
        for (field, value) in [
            ("gains.k_p", g.k_p),
            ("gains.k_v", g.k_v),
            ("gains.k_r", g.k_r),
            ("gains.k_w", g.k_w),
            ("certificate.max_attitude_psi", c.max_attitude_psi),
            ("certificate.max_position_error_m", c.max_position_error_m),
            ("certificate.max_speed_m_s", c.max_speed_m_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(field, value, "must be positive and finite"));
            }
        }
        if c.max_attitude_psi >= 1.0 {
            return Err(invalid(
                "certificate.max_attitude_psi",
                c.max_attitude_psi,
                "must be below 1 (an attitude error below 90 degrees)",
            ));
        }
        let k = self.input_matrix.max_condition_number;
        if k.is_nan() || k < 1.0 {
            return Err(invalid("input_matrix.max_condition_number", k, "must be a number >= 1"));
        }
        Ok(())
    }

    /// Parses and validates a configuration; `file` names the source in error messages.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ControlError> {
        let config: Self = toml::from_str(text)
            .map_err(|e| ControlError::Config { file: file.into(), message: e.to_string() })?;
        config.validate().map_err(|e| ControlError::Config { file: file.into(), message: e.to_string() })?;
        Ok(config)
    }

    /// Reads, parses and validates a configuration file.
    pub fn from_toml_file(path: &Path) -> Result<Self, ControlError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ControlError::Io { file: file.clone(), message: e.to_string() })?;
        Self::from_toml_str(&text, &file)
    }
}

fn invalid(field: &str, value: f64, reason: &str) -> ControlError {
    ControlError::InvalidParameter { field: field.into(), value: format!("{value}"), reason: reason.into() }
}

/// The constants of the Lyapunov function `V` for a model and a configuration
/// (`docs/quadrotor.md`): `alpha = sqrt(psi_1 (2 - psi_1))` bounds `|e_R|`; `c1`, `c2` are half
/// their bounds; `gamma = |W12|^2 / (2 lambda_min(W1) lambda_min(W2))` makes
/// `V' <= -z^T W z` with `W` positive definite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LyapunovConstants {
    /// The translational mass `m` (kg) the certificate uses (the model's, at the identity).
    pub mass_kg: f64,
    /// `B = |dU/dp|` (N): the weight the thrust carries at rest.
    pub weight_n: f64,
    /// `alpha = sqrt(psi_1 (2 - psi_1))`.
    pub alpha: f64,
    /// The position cross-term weight `c1` (kg/s).
    pub c1: f64,
    /// The attitude cross-term weight `c2` (1/s).
    pub c2: f64,
    /// The attitude weight `gamma` (kg m^2 = J s^2).
    pub gamma: f64,
    /// `lambda_min(W1)`, `lambda_min(W2)` and `|W12|` of the derivation.
    pub lambda_w1: f64,
    /// See [`Self::lambda_w1`].
    pub lambda_w2: f64,
    /// See [`Self::lambda_w1`].
    pub norm_w12: f64,
    /// `lambda_e = (k_p - c1^2 / m) / 2`: `V >= lambda_e |e_p|^2`.
    pub lambda_e: f64,
    /// `lambda_z`: `V >= lambda_z (|e_p|^2 + |e_v|^2 s^2)`.
    pub lambda_z: f64,
    /// The level `V_max = lambda_z min(e_max^2, v_max^2 s^2)` below which (with
    /// `E_R < k_r psi_1`) the certificate holds for all future time (J).
    pub certified_level_j: f64,
    /// The cascade certificate's attitude cross weight `c_a` (1/s), chosen to maximise
    /// [`Self::attitude_decay_per_s`].
    pub cascade_c2: f64,
    /// `beta`: `V_a = k_r Psi + |e_W|^2 / 2 + c_a e_R . e_W` obeys `V_a' <= -beta V_a` while
    /// `Psi <= psi_1` (1/s).
    pub attitude_decay_per_s: f64,
    /// `a = sqrt(2 k_p + 2 k_v^2 / m)`: `k_p |e_p| + k_v |e_v| <= a sqrt(E_p)` (sqrt(N/m)).
    pub force_gain: f64,
}

impl LyapunovConstants {
    /// The cascade certificate (`docs/quadrotor.md`, *A sharper margin*): the bound on
    /// `sup_{t >= 0} |p(t) - p*|` for a reference held from now on, given the position
    /// energy `E_p = k_p |e_p|^2 / 2 + m |e_v|^2 / 2` and the attitude terms `Psi`, `e_R`,
    /// `e_W` now (`E_R = k_r Psi + |e_W|^2 / 2`). `None` when the state is outside its
    /// premises: `E_R >= k_r psi_1`, or a bound that lets the desired thrust reach the
    /// horizontal (`a S >= B`).
    ///
    /// `|e_R(t)| <= min(A, C e^{-beta t / 2})` with `A = sqrt(psi_0 (2 - psi_0))`,
    /// `psi_0 = E_R / k_r`, and `C = sqrt(2 V_a / (k_r - c_a^2))`, so
    /// `I = int_0^inf |e_R| dt <= 2 C / beta` (`C <= A`) or `(2 A / beta) (1 + ln(C / A))`;
    /// then `sqrt(E_p(t)) <= S = (sqrt(E_p) + B / a) exp(a I / sqrt(2 m)) - B / a` and
    /// `|e_p(t)| <= sqrt(2 / k_p) S`.
    pub fn cascade_radius_m(
        &self,
        gains: &UnderactuatedGains,
        max_attitude_psi: f64,
        position_energy_j: f64,
        psi: f64,
        attitude_error: &Vector3<f64>,
        angular_velocity_error: &Vector3<f64>,
    ) -> Option<f64> {
        let (sigma, integral) = self.cascade_parts(
            gains,
            max_attitude_psi,
            position_energy_j,
            psi,
            attitude_error,
            angular_velocity_error,
        )?;
        let a = self.force_gain;
        let b_over_a = self.weight_n / a;
        let kappa = a / (2.0 * self.mass_kg).sqrt();
        let s = sigma * (kappa * integral).exp() - b_over_a;
        let radius = (2.0 / gains.k_p).sqrt() * s;
        (a * s < self.weight_n && radius.is_finite()).then_some(radius)
    }

    /// The two factors of [`Self::cascade_radius_m`] at a state: `sigma = sqrt(E_p) + B / a`
    /// and the bound `I` of `int_0^inf |e_R| dt`, so that `S = sigma e^{kappa I} - B / a`
    /// (`kappa = a / sqrt(2 m)`). `None` when `E_R >= k_r psi_1` or `E_p < 0`.
    pub(crate) fn cascade_parts(
        &self,
        gains: &UnderactuatedGains,
        max_attitude_psi: f64,
        position_energy_j: f64,
        psi: f64,
        attitude_error: &Vector3<f64>,
        angular_velocity_error: &Vector3<f64>,
    ) -> Option<(f64, f64)> {
        let k_r = gains.k_r;
        let attitude_energy = k_r * psi + 0.5 * angular_velocity_error.norm_squared();
        if !(attitude_energy < k_r * max_attitude_psi && position_energy_j >= 0.0) {
            return None;
        }
        let c_a = self.cascade_c2;
        let beta = self.attitude_decay_per_s;
        let v_a = (attitude_energy + c_a * attitude_error.dot(angular_velocity_error)).max(0.0);
        let psi_0 = (attitude_energy / k_r).max(0.0);
        let a_bound = (psi_0 * (2.0 - psi_0)).sqrt();
        let c_bound = (2.0 * v_a / (k_r - c_a * c_a)).sqrt();
        // `2 C / beta` always holds; with `C > A` the bound that uses `A` first is smaller. At
        // `A = 0` (an attitude energy rounded to zero or below, with `V_a` still positive by
        // rounding) the second form is `0 * inf`: the first is taken.
        let integral = if c_bound <= a_bound || a_bound <= 0.0 {
            2.0 * c_bound / beta
        } else {
            2.0 * a_bound / beta * (1.0 + (c_bound / a_bound).ln())
        };
        Some((position_energy_j.sqrt() + self.weight_n / self.force_gain, integral))
    }

    /// The constants for mass `mass_kg` and weight `weight_n`. Errors (naming the fields) when
    /// `k_p e_max + k_v v_max >= weight_n`: the desired thrust could then vanish or point down.
    pub fn new(config: &UnderactuatedConfig, mass_kg: f64, weight_n: f64) -> Result<Self, ControlError> {
        config.validate()?;
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return Err(invalid("model mass_kg", mass_kg, "must be positive and finite"));
        }
        let g = &config.gains;
        let c = &config.certificate;
        let (k_p, k_v, k_r, k_w, m) = (g.k_p, g.k_v, g.k_r, g.k_w, mass_kg);
        let e_max = c.max_position_error_m;
        let v_max = c.max_speed_m_s;
        let demanded = k_p * e_max + k_v * v_max;
        if demanded.is_nan() || demanded >= weight_n {
            return Err(ControlError::InvalidParameter {
                field: "gains.k_p * certificate.max_position_error_m + gains.k_v * certificate.max_speed_m_s"
                    .into(),
                value: format!("{demanded}"),
                reason: format!(
                    "must be below the weight |dU/dp| = {weight_n} N, so that the desired thrust stays within 90 degrees of up"
                ),
            });
        }
        let alpha = (c.max_attitude_psi * (2.0 - c.max_attitude_psi)).sqrt();
        let c1_bound = (k_v * (1.0 - alpha))
            .min(
                4.0 * m * k_p * k_v * (1.0 - alpha).powi(2)
                    / (k_v.powi(2) * (1.0 + alpha).powi(2) + 4.0 * m * k_p * (1.0 - alpha)),
            )
            .min((k_p * m).sqrt());
        let c1 = 0.5 * c1_bound;
        let c2_bound = k_w.min(4.0 * k_r * k_w / (k_w * k_w + 4.0 * k_r)).min(k_r.sqrt());
        let c2 = 0.5 * c2_bound;
        let off1 = -c1 * k_v * (1.0 + alpha) / (2.0 * m);
        let w1 = Matrix2::new(c1 * k_p * (1.0 - alpha) / m, off1, off1, k_v * (1.0 - alpha) - c1);
        let w2 = Matrix2::new(c2 * k_r, -0.5 * c2 * k_w, -0.5 * c2 * k_w, k_w - c2);
        let lambda_w1 = w1.symmetric_eigenvalues().min();
        let lambda_w2 = w2.symmetric_eigenvalues().min();
        let norm_w12 = ((c1 * weight_n / m).powi(2) + (weight_n + k_p * e_max).powi(2)).sqrt();
        let gamma = norm_w12 * norm_w12 / (2.0 * lambda_w1 * lambda_w2);
        let lambda_e = 0.5 * (k_p - c1 * c1 / m);
        let lambda_z = Matrix2::new(0.5 * k_p, 0.5 * c1, 0.5 * c1, 0.5 * m).symmetric_eigenvalues().min();
        let certified_level_j = lambda_z * e_max.powi(2).min(v_max.powi(2));
        let (cascade_c2, attitude_decay_per_s) = cascade_attitude_rate(k_r, k_w, c.max_attitude_psi);
        let force_gain = (2.0 * k_p + 2.0 * k_v * k_v / m).sqrt();
        let constants = Self {
            mass_kg: m,
            weight_n,
            alpha,
            c1,
            c2,
            gamma,
            lambda_w1,
            lambda_w2,
            norm_w12,
            lambda_e,
            lambda_z,
            certified_level_j,
            cascade_c2,
            attitude_decay_per_s,
            force_gain,
        };
        let all = [
            alpha,
            c1,
            c2,
            gamma,
            lambda_w1,
            lambda_w2,
            lambda_e,
            lambda_z,
            certified_level_j,
            cascade_c2,
            attitude_decay_per_s,
            force_gain,
        ];
        if all.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(ControlError::InvalidParameter {
                field: "gains".into(),
                value: format!("{constants:?}"),
                reason: "give no positive definite Lyapunov function (see docs/quadrotor.md)".into(),
            });
        }
        Ok(constants)
    }
}

/// The terms of the Lyapunov function `V` at one state (J).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LyapunovTerms {
    /// `k_p |e_p|^2 / 2 + m |e_v|^2 / 2 + c1 e_p . e_v`.
    pub position_j: f64,
    /// `gamma (k_r Psi + |e_W|^2 / 2 + c2 e_R . e_W)`.
    pub attitude_j: f64,
}

impl LyapunovTerms {
    /// `V`.
    pub fn total_j(&self) -> f64 {
        self.position_j + self.attitude_j
    }
}

/// One evaluation of the under-actuated law. Fixed-size: evaluating does not allocate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnderactuatedOutput {
    /// The input and the desired body wrench `w_d = [(F_d . b3) e3; tau_d]` it was solved for
    /// (`|B u - w_d|` zero up to rounding for the true quadrotor, whose `B` makes every
    /// `[f e3; tau]`; the error of a learned `B` otherwise), and `cond(B(q))`.
    pub command: LawCommand,
    /// The margin `Delta E = dbar(p*, O)^2 - r^2` with `r` the smaller of the radii certified
    /// here (`sqrt(V / lambda_e)` when [`Self::certified`], the cascade radius when it holds;
    /// infinite, and `Delta E = -inf`, when neither does); its energy radius is
    /// `sqrt(V / lambda_e)`.
    pub margin: CertifiedMargin,
    /// The part of `F_d` no input makes, `|F_d - (F_d . b3) b3| = |F_d| sin angle(b3, b3_d)`
    /// (N): the `X` of `docs/quadrotor.md` that the Lyapunov analysis bounds.
    pub lateral_force_n: f64,
    /// The desired thrust vector `F_d` (world frame, N).
    pub desired_force_n: Vector3<f64>,
    /// The collective thrust the design asks for, `F_d . b3` (N).
    pub thrust_n: f64,
    /// The desired attitude `R_d` (`world_from_desired_body`).
    pub desired_rotation: Matrix3<f64>,
    /// `Omega_d` (rad/s, in the desired body frame).
    pub desired_angular_velocity: Vector3<f64>,
    /// `Omega_d'` (rad/s^2).
    pub desired_angular_acceleration: Vector3<f64>,
    /// `e_R = (R_d^T R - R^T R_d)^vee / 2`.
    pub attitude_error: Vector3<f64>,
    /// `e_W = w - R^T R_d Omega_d` (rad/s).
    pub angular_velocity_error: Vector3<f64>,
    /// `Psi = tr(I - R_d^T R) / 2`.
    pub attitude_psi: f64,
    /// The attitude energy `E_R = k_r Psi + |e_W|^2 / 2` (1/s^2), which never increases.
    pub attitude_energy: f64,
    /// `p - p*` (world, m).
    pub position_error_m: Vector3<f64>,
    /// `p'` (world, m/s).
    pub velocity_m_s: Vector3<f64>,
    /// The geodesic error to the hover attitude at the reference heading (rad): what
    /// regulation converges to zero.
    pub hover_attitude_error_rad: f64,
    /// The terms of `V`.
    pub lyapunov: LyapunovTerms,
    /// `V` (J).
    pub lyapunov_j: f64,
    /// Whether the decrease conditions hold here (`Psi < psi_1`, `|e_p| <= e_max`,
    /// `|e_v| <= v_max`): `V' < 0` now.
    pub in_domain: bool,
    /// Whether the state is in the invariant certified set (`E_R < k_r psi_1` and
    /// `V < V_max`): `V` then never increases and `|p(t) - p*|^2 <= V / lambda_e` for ever.
    pub certified: bool,
    /// The cascade certificate's bound on `|p(t) - p*|` for a reference held from now on
    /// ([`LyapunovConstants::cascade_radius_m`], m); `None` outside its premises.
    pub cascade_radius_m: Option<f64>,
}

impl UnderactuatedOutput {
    /// The control input `u` (one entry per model input).
    pub fn u(&self) -> &[f64] {
        self.command.u()
    }

    /// Whether `Delta E >= 0` (which implies that a certificate holds).
    pub fn is_safe(&self) -> bool {
        self.margin.is_safe()
    }
}

impl RegulationSample for UnderactuatedOutput {
    fn u(&self) -> &[f64] {
        UnderactuatedOutput::u(self)
    }
    fn lyapunov_j(&self) -> f64 {
        self.lyapunov_j
    }
    fn position_error_m(&self) -> Vector3<f64> {
        self.position_error_m
    }
    fn attitude_error_rad(&self) -> f64 {
        self.hover_attitude_error_rad
    }
    fn safety_margin_m2(&self) -> f64 {
        self.margin.safety_margin_m2
    }
    fn in_domain(&self) -> bool {
        self.in_domain
    }
}

/// The under-actuated energy-based controller for a model `M` (owned or `&M`).
pub struct UnderactuatedController<M> {
    model: M,
    config: UnderactuatedConfig,
    constants: LyapunovConstants,
    terms: ModelTerms,
}

impl<M: HamiltonianModel> UnderactuatedController<M> {
    /// A controller for `model`. The certificate's mass and weight are the model's at the
    /// identity pose (`m = tr(M_v) / 3`, `B = |dU/dp|`). Errors when the model has no inputs
    /// or more than six, its `M^-1` is not positive definite there, or the gains give no
    /// certificate ([`LyapunovConstants::new`]).
    pub fn new(model: M, config: UnderactuatedConfig) -> Result<Self, ControlError> {
        let input_dim = model.input_dim();
        if input_dim == 0 || input_dim > 6 {
            return Err(ControlError::UnsupportedInputDim { input_dim });
        }
        let mut terms = model.new_terms();
        let identity = hamnav_lie::coords_from_pose(&Vector3::zeros(), &Matrix3::identity());
        model.evaluate(&identity, &mut terms);
        let mass_matrix = terms.m_inv.cholesky().ok_or(ControlError::SingularMass)?.inverse();
        let mass_kg = mass_matrix.fixed_view::<3, 3>(0, 0).trace() / 3.0;
        let weight_n =
            Vector3::new(terms.grad_potential[0], terms.grad_potential[1], terms.grad_potential[2]).norm();
        let constants = LyapunovConstants::new(&config, mass_kg, weight_n)?;
        Ok(Self { model, config, constants, terms })
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &UnderactuatedConfig {
        &self.config
    }

    /// The Lyapunov function's constants.
    pub fn constants(&self) -> &LyapunovConstants {
        &self.constants
    }

    /// The control at a measured state `(q, zeta)` for `reference` (its position and its
    /// heading, the horizontal direction of `R* e1`; its tilt is not used), with the obstacle
    /// distance `dbar(p*, O)` (`f64::INFINITY` for none). Errors when the state or the model is
    /// not finite, `M^-1(q)` is not positive definite, `B(q)` is badly conditioned, the heading
    /// is undefined (`R* e1` vertical), or the desired attitude does not exist
    /// ([`ControlError::NoDesiredAttitude`]).
    pub fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<UnderactuatedOutput, ControlError> {
        if obstacle_distance_m.is_nan() || obstacle_distance_m < 0.0 {
            return Err(invalid(
                "obstacle_distance_m",
                obstacle_distance_m,
                "must be a non-negative distance",
            ));
        }
        if !(x.q.iter().chain(x.zeta.iter()).all(|v| v.is_finite())) {
            return Err(ControlError::NonFinite { what: "velocity state" });
        }
        let q = &x.q;
        let zeta = &x.zeta;
        self.model.evaluate(q, &mut self.terms);
        let terms = &self.terms;
        if !(terms
            .m_inv
            .iter()
            .chain(terms.b.iter())
            .chain(terms.grad_potential.iter())
            .all(|v| v.is_finite()))
        {
            return Err(ControlError::NonFinite { what: "model terms M^-1(q), B(q) or dU/dq" });
        }
        let mass_matrix: Matrix6<f64> = terms.m_inv.cholesky().ok_or(ControlError::SingularMass)?.inverse();
        let p = mass_matrix * zeta;
        let g = &self.config.gains;
        let k = &self.constants;
        let (pos, r) = pose_from_coords(q);
        let v = Vector3::new(zeta[0], zeta[1], zeta[2]);
        let w = Vector3::new(zeta[3], zeta[4], zeta[5]);
        let m = mass_matrix.fixed_view::<3, 3>(0, 0).trace() / 3.0;

        // Heading of the reference.
        let b1_ref = reference.rotation().column(0).into_owned();
        let heading = Vector3::new(b1_ref.x, b1_ref.y, 0.0);
        if heading.norm() < 1e-6 {
            return Err(ControlError::InvalidParameter {
                field: "reference.rotation".into(),
                value: format!("{:?}", reference.rotation().transpose().as_slice()),
                reason: "its x axis is vertical, so it gives no heading".into(),
            });
        }
        let b1_c = heading.normalize();
        let e3 = Vector3::z();
        let hover = Matrix3::from_columns(&[b1_c, e3.cross(&b1_c), e3]);

        // The desired thrust vector and its derivatives along the design's closed loop
        // m p'' = f b3 - dU/dp, f = F_d . b3 (dU/dp constant).
        let grad_p = Vector3::new(terms.grad_potential[0], terms.grad_potential[1], terms.grad_potential[2]);
        let e_p = pos - reference.position_m();
        let e_v = r * v;
        let f_d = grad_p - e_p * g.k_p - e_v * g.k_v;
        let b3 = r.column(2).into_owned();
        let thrust = f_d.dot(&b3);
        let acc = (b3 * thrust - grad_p) / m;
        let b3_dot = r * w.cross(&e3);
        let f_d_dot = -e_v * g.k_p - acc * g.k_v;
        let thrust_dot = f_d_dot.dot(&b3) + f_d.dot(&b3_dot);
        let jerk = (b3 * thrust_dot + b3_dot * thrust) / m;
        let f_d_ddot = -acc * g.k_p - jerk * g.k_v;

        if f_d.norm() <= 1e-9 * k.weight_n.max(f64::MIN_POSITIVE) {
            return Err(ControlError::NoDesiredAttitude { reason: "the desired thrust vector F_d vanishes" });
        }
        let (b3_d, b3_d_dot, b3_d_ddot) = unit_derivatives(&f_d, &f_d_dot, &f_d_ddot);
        let c = b3_d.cross(&b1_c);
        if c.norm() < 1e-6 {
            return Err(ControlError::NoDesiredAttitude {
                reason: "the desired thrust direction is along the reference heading",
            });
        }
        let (b2_d, b2_d_dot, b2_d_ddot) =
            unit_derivatives(&c, &b3_d_dot.cross(&b1_c), &b3_d_ddot.cross(&b1_c));
        let b1_d = b2_d.cross(&b3_d);
        let b1_d_dot = b2_d_dot.cross(&b3_d) + b2_d.cross(&b3_d_dot);
        let b1_d_ddot = b2_d_ddot.cross(&b3_d) + b2_d_dot.cross(&b3_d_dot) * 2.0 + b2_d.cross(&b3_d_ddot);
        let r_d = Matrix3::from_columns(&[b1_d, b2_d, b3_d]);
        let r_d_dot = Matrix3::from_columns(&[b1_d_dot, b2_d_dot, b3_d_dot]);
        let r_d_ddot = Matrix3::from_columns(&[b1_d_ddot, b2_d_ddot, b3_d_ddot]);
        // vee takes the skew part; R_d^T R_d'' = hat(Omega_d') + hat(Omega_d)^2, the square
        // symmetric.
        let omega_d = vee(&(r_d.transpose() * r_d_dot));
        let omega_d_dot = vee(&(r_d.transpose() * r_d_ddot));

        // Attitude errors and the desired angular acceleration.
        let r_e = r_d.transpose() * r;
        let e_r = vee(&r_e);
        let psi = attitude_psi(&r_e, &e_r);
        let w_d_body = r.transpose() * r_d * omega_d;
        let e_w = w - w_d_body;
        let alpha_d = -e_r * g.k_r - e_w * g.k_w - (w.cross(&w_d_body) - r.transpose() * r_d * omega_d_dot);

        // The model's torque for alpha_d (eq. Ham_sys_pf_nlin: p' = -q^x^T (dT/dq + dU/dq) +
        // p^x zeta + B u, p = M zeta, so B u = M zeta_d' + M' zeta + q^x^T (dT/dq + dU/dq) - p^x zeta).
        let qx = q_cross(q);
        let q_dot: Vector12 = qx * zeta;
        let m_dot = -(mass_matrix * self.model.m_inv_rate(q, &q_dot) * mass_matrix);
        let grad = self.model.kinetic_gradient(q, &p) + terms.grad_potential;
        let generalized: Vector6<f64> = qx.transpose() * grad;
        let v_dot = r.transpose() * acc - w.cross(&v);
        let zeta_dot_d = Vector6::new(v_dot.x, v_dot.y, v_dot.z, alpha_d.x, alpha_d.y, alpha_d.z);
        let full = mass_matrix * zeta_dot_d + m_dot * zeta + generalized;
        let pv = Vector3::new(p[0], p[1], p[2]);
        let pw = Vector3::new(p[3], p[4], p[5]);
        let px_bottom = pv.cross(&v) + pw.cross(&w);
        let tau = Vector3::new(full[3], full[4], full[5]) - px_bottom;
        let desired_wrench = Vector6::new(0.0, 0.0, thrust, tau.x, tau.y, tau.z);
        let lateral_force_n = (f_d - b3 * thrust).norm();

        let (input, input_condition_number) =
            pseudo_inverse_solve(terms, &desired_wrench, self.config.input_matrix.max_condition_number)?;
        if !input.iter().all(|u| u.is_finite()) {
            return Err(ControlError::NonFinite { what: "control input" });
        }
        let matching_residual =
            (terms.input_wrench(&input.as_slice()[..terms.input_dim()]) - desired_wrench).norm();

        // The Lyapunov function.
        let m_c = k.mass_kg;
        let position_j =
            0.5 * g.k_p * e_p.norm_squared() + 0.5 * m_c * e_v.norm_squared() + k.c1 * e_p.dot(&e_v);
        let attitude_energy = g.k_r * psi + 0.5 * e_w.norm_squared();
        let attitude_j = k.gamma * (attitude_energy + k.c2 * e_r.dot(&e_w));
        let lyapunov = LyapunovTerms { position_j, attitude_j };
        let v_total = lyapunov.total_j();
        if !v_total.is_finite() {
            return Err(ControlError::NonFinite { what: "Lyapunov function" });
        }
        let bounds = &self.config.certificate;
        let in_domain = psi < bounds.max_attitude_psi
            && e_p.norm() <= bounds.max_position_error_m
            && e_v.norm() <= bounds.max_speed_m_s;
        let certified = attitude_energy < g.k_r * bounds.max_attitude_psi && v_total < k.certified_level_j;
        let energy_radius_m = (v_total.max(0.0) / k.lambda_e).sqrt();
        let position_energy_j = 0.5 * g.k_p * e_p.norm_squared() + 0.5 * m_c * e_v.norm_squared();
        let cascade_radius_m =
            k.cascade_radius_m(g, bounds.max_attitude_psi, position_energy_j, psi, &e_r, &e_w);
        // Both certificates bound |p(t) - p*| for all future time: the margin takes the
        // smaller radius of those that hold.
        let certified_radius_m = match (certified, cascade_radius_m) {
            (true, Some(c)) => energy_radius_m.min(c),
            (true, None) => energy_radius_m,
            (false, Some(c)) => c,
            (false, None) => f64::INFINITY,
        };
        let safety_margin_m2 = if certified_radius_m.is_finite() {
            obstacle_distance_m * obstacle_distance_m - certified_radius_m * certified_radius_m
        } else {
            f64::NEG_INFINITY
        };
        let r_hover = hover.transpose() * r;
        let hover_attitude_error_rad = vee(&r_hover).norm().atan2(0.5 * (r_hover.trace() - 1.0));
        Ok(UnderactuatedOutput {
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
                energy_radius_m,
                safety_margin_m2,
            },
            lateral_force_n,
            desired_force_n: f_d,
            thrust_n: thrust,
            desired_rotation: r_d,
            desired_angular_velocity: omega_d,
            desired_angular_acceleration: omega_d_dot,
            attitude_error: e_r,
            angular_velocity_error: e_w,
            attitude_psi: psi,
            attitude_energy,
            position_error_m: e_p,
            velocity_m_s: e_v,
            hover_attitude_error_rad,
            lyapunov,
            lyapunov_j: v_total,
            in_domain,
            certified,
            cascade_radius_m,
        })
    }
}

impl<M: HamiltonianModel> RegulationLaw for UnderactuatedController<M> {
    type Output = UnderactuatedOutput;

    fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<UnderactuatedOutput, ControlError> {
        UnderactuatedController::compute(self, x, reference, obstacle_distance_m)
    }

    fn lyapunov_j(&mut self, x: &VelocityState, reference: &Reference) -> Result<f64, ControlError> {
        Ok(UnderactuatedController::compute(self, x, reference, f64::INFINITY)?.lyapunov_j)
    }
}

/// The cross weight `c_a` in `(0, min(k_w, sqrt(k_r), 4 k_r k_w / (k_w^2 + 4 k_r)))` that
/// maximises the certified decay rate `beta` of `V_a = k_r Psi + |e_W|^2 / 2 + c_a e_R . e_W`,
/// and that rate: `V_a' <= -z^T W z` (`z = (|e_R|, |e_W|)`,
/// `W = [[c_a k_r, -c_a k_w / 2], [-c_a k_w / 2, k_w - c_a]]`) and `V_a <= z^T P z` with
/// `P = [[k_r / (2 - psi_1), c_a / 2], [c_a / 2, 1 / 2]]` (as `Psi = |e_R|^2 / (2 - Psi)`), so
/// `beta` is the least generalized eigenvalue of `(W, P)`. A fixed grid of 400 weights, so the
/// choice is deterministic.
fn cascade_attitude_rate(k_r: f64, k_w: f64, max_attitude_psi: f64) -> (f64, f64) {
    let bound = k_w.min(k_r.sqrt()).min(4.0 * k_r * k_w / (k_w * k_w + 4.0 * k_r));
    let mut best = (0.0, 0.0);
    for i in 1..400 {
        let c = bound * f64::from(i) / 400.0;
        let w = Matrix2::new(c * k_r, -0.5 * c * k_w, -0.5 * c * k_w, k_w - c);
        let p = Matrix2::new(k_r / (2.0 - max_attitude_psi), 0.5 * c, 0.5 * c, 0.5);
        // det(W - beta P) = 0: qa beta^2 - qb beta + qc = 0, the least root.
        let qa = p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(0, 1)];
        let qb = w[(0, 0)] * p[(1, 1)] + w[(1, 1)] * p[(0, 0)] - 2.0 * w[(0, 1)] * p[(0, 1)];
        let qc = w[(0, 0)] * w[(1, 1)] - w[(0, 1)] * w[(0, 1)];
        if qa <= 0.0 || qc <= 0.0 {
            continue;
        }
        let beta = (qb - (qb * qb - 4.0 * qa * qc).max(0.0).sqrt()) / (2.0 * qa);
        if beta > best.1 {
            best = (c, beta);
        }
    }
    best
}

/// `Psi = tr(I - R_e) / 2 = 1 - cos(theta)` of the attitude error `R_e = R_d^T R`, with
/// `e_R = vee(R_e) = sin(theta) n`. Below 90 degrees it is evaluated as
/// `|e_R|^2 / (1 + cos theta)`, accurate to rounding relative to `Psi` itself: the direct
/// `(3 - tr R_e) / 2` has an absolute error of a few `eps`, which the square roots of the
/// cascade certificate (`A = sqrt(psi_0 (2 - psi_0))`) turn into `1e-8` near the equilibrium.
fn attitude_psi(r_e: &Matrix3<f64>, e_r: &Vector3<f64>) -> f64 {
    let cos = 0.5 * (r_e.trace() - 1.0);
    if cos > 0.0 { e_r.norm_squared() / (1.0 + cos) } else { 1.0 - cos }
}

/// The unit vector `u = x / |x|` and its first two time derivatives from those of `x`:
/// `u' = (x' - u (u . x')) / |x|`, `u'' = (x'' - 2 n' u' - n'' u) / |x|` with `n' = u . x'`,
/// `n'' = u' . x' + u . x''`.
fn unit_derivatives(
    x: &Vector3<f64>,
    x_dot: &Vector3<f64>,
    x_ddot: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let n = x.norm();
    let u = x / n;
    let n_dot = u.dot(x_dot);
    let u_dot = (x_dot - u * n_dot) / n;
    let n_ddot = u_dot.dot(x_dot) + u.dot(x_ddot);
    let u_ddot = (x_ddot - u_dot * (2.0 * n_dot) - u * n_ddot) / n;
    (u, u_dot, u_ddot)
}

/// `u = B^dagger w` through the SVD of `B(q)`, with the condition check; `u` padded to six.
fn pseudo_inverse_solve(
    terms: &ModelTerms,
    w: &Vector6<f64>,
    max_condition_number: f64,
) -> Result<(Vector6<f64>, f64), ControlError> {
    let svd = SmallSvd::new(&terms.b)
        .ok_or(ControlError::NonFinite { what: "singular value decomposition of B(q)" })?;
    let largest = svd.largest();
    let smallest = svd.smallest();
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
