//! A PID pose controller for a fully-actuated rigid body, used to mimic the manual flights
//! that produce the training data of section 3.2 (the paper drives the hexarotor "from a
//! random initial pose near the origin to a desired pose" with a PID controller).
//!
//! Position loop (world frame), with `e_p = p - p*`, `e_v = R v` and gravity feed-forward:
//! `f_world = -K_p e_p - K_i int(e_p) - K_d e_v + m g e3`, turned into the body-frame force
//! `f = R^T f_world`. The integral is clamped per axis (anti-windup).
//!
//! Attitude loop (body frame), PD on the SO(3) rotation error of eq. (coordinate_error),
//! `e_R = (R*^T R - R^T R*)^vee / 2`, with gyroscopic compensation:
//! `tau = -K_R e_R - K_w w + w x (J w)`.
//!
//! The output is the 6-D body wrench `u = [f, tau]` (the input of the true model, `B = I`),
//! saturated to a box by scaling the force and the torque separately, which keeps their
//! directions.

use std::path::Path;

use hamnav_hamiltonian::{RigidBody, VelocityState};
use hamnav_lie::{Pose, is_rotation, rotation_error};
use nalgebra::{Matrix3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// An invalid gain, limit or target, or an unreadable gains file.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PidError {
    /// A gain or limit is out of its domain.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidGain {
        /// The field, e.g. `kp_n_per_m[2]`.
        field: String,
        /// The offending value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// A gains file could not be read or parsed.
    #[error("{file}: {reason}")]
    File {
        /// The file.
        file: String,
        /// What went wrong.
        reason: String,
    },
    /// The target pose is not finite or its rotation is not on SO(3).
    #[error("invalid target pose: {reason}")]
    InvalidTarget {
        /// What is wrong.
        reason: String,
    },
}

/// Gains and saturation limits of [`PidController`] (TOML: a table with these keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Position proportional gain per world axis (N/m).
    pub kp_n_per_m: [f64; 3],
    /// Position integral gain per world axis (N/(m s)); 0 disables the integral.
    pub ki_n_per_m_s: [f64; 3],
    /// Velocity (derivative) gain per world axis (N s/m).
    pub kd_n_s_per_m: [f64; 3],
    /// Clamp of each component of the position-error integral (m s).
    pub integral_limit_m_s: f64,
    /// Rotation-error gain per body axis (N m/rad).
    pub kr_n_m_per_rad: [f64; 3],
    /// Angular-velocity gain per body axis (N m s/rad).
    pub kw_n_m_s_per_rad: [f64; 3],
    /// Body-frame force limits per axis (N).
    pub max_force_n: [f64; 3],
    /// Body-frame torque limits per axis (N m).
    pub max_torque_n_m: [f64; 3],
}

impl Default for PidGains {
    /// Gains for the paper's hexarotor (m = 0.027 kg, J = 1e-5 diag(2.4, 2.4, 3.2) kg m^2)
    /// with the controller at 24 Hz: the position loop has a natural frequency of 3 rad/s
    /// and damping 0.8, the attitude loop 6 rad/s and 0.8, both far below the 24 Hz
    /// sampling so the zero-order hold costs little phase. Limits are about twice the
    /// hover thrust and a Crazyflie-sized rotor's torque.
    fn default() -> Self {
        Self {
            kp_n_per_m: [0.108; 3],
            ki_n_per_m_s: [0.02; 3],
            kd_n_s_per_m: [0.0864; 3],
            integral_limit_m_s: 0.05,
            kr_n_m_per_rad: [3.84e-4, 3.84e-4, 5.12e-4],
            kw_n_m_s_per_rad: [1.536e-4, 1.536e-4, 2.048e-4],
            max_force_n: [0.4, 0.4, 0.6],
            max_torque_n_m: [6e-3, 6e-3, 7.5e-3],
        }
    }
}

impl PidGains {
    /// Checks every gain and limit: gains and limits positive and finite, integral gains
    /// and the integral clamp finite and not negative. The error names the field and value.
    pub fn validate(&self) -> Result<(), PidError> {
        fn each(name: &str, v: &[f64], allow_zero: bool) -> Result<(), PidError> {
            for (i, &x) in v.iter().enumerate() {
                let ok = x.is_finite() && if allow_zero { x >= 0.0 } else { x > 0.0 };
                if !ok {
                    let field = if v.len() == 1 { name.to_string() } else { format!("{name}[{i}]") };
                    let reason = if allow_zero {
                        "must be finite and not negative"
                    } else {
                        "must be positive and finite"
                    };
                    return Err(PidError::InvalidGain { field, value: x, reason });
                }
            }
            Ok(())
        }
        each("kp_n_per_m", &self.kp_n_per_m, false)?;
        each("ki_n_per_m_s", &self.ki_n_per_m_s, true)?;
        each("kd_n_s_per_m", &self.kd_n_s_per_m, false)?;
        each("integral_limit_m_s", &[self.integral_limit_m_s], true)?;
        each("kr_n_m_per_rad", &self.kr_n_m_per_rad, false)?;
        each("kw_n_m_s_per_rad", &self.kw_n_m_s_per_rad, false)?;
        each("max_force_n", &self.max_force_n, false)?;
        each("max_torque_n_m", &self.max_torque_n_m, false)?;
        Ok(())
    }

    /// Parses and validates gains from TOML text (the keys of this struct); `source` names the
    /// text in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self, PidError> {
        let gains: Self = toml::from_str(text)
            .map_err(|e| PidError::File { file: source.to_string(), reason: e.to_string() })?;
        gains.validate().map_err(|e| PidError::File { file: source.to_string(), reason: e.to_string() })?;
        Ok(gains)
    }

    /// Reads and validates gains from a TOML file.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, PidError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| PidError::File { file: path.display().to_string(), reason: e.to_string() })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }
}

/// The PID pose controller; call [`PidController::update`] once per control period.
#[derive(Clone, Debug)]
pub struct PidController {
    gains: PidGains,
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    gravity_m_s2: f64,
    integral_m_s: Vector3<f64>,
    target: Pose,
    saturated: bool,
}

impl PidController {
    /// A controller for `body` (its mass, inertia and gravity feed the gravity and gyroscopic
    /// compensation), with the target at the origin, level.
    pub fn new(gains: PidGains, body: &RigidBody) -> Result<Self, PidError> {
        gains.validate()?;
        Ok(Self {
            gains,
            mass_kg: body.mass_kg(),
            inertia_kg_m2: *body.inertia_kg_m2(),
            gravity_m_s2: body.gravity_m_s2(),
            integral_m_s: Vector3::zeros(),
            target: Pose::identity(),
            saturated: false,
        })
    }

    /// The gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// Sets the desired pose `world_from_body` (the integral is kept; call [`Self::reset`] to
    /// clear it).
    pub fn set_target(&mut self, target: &Pose) -> Result<(), PidError> {
        check_target(target)?;
        self.target = *target;
        Ok(())
    }

    /// The desired pose.
    pub fn target(&self) -> &Pose {
        &self.target
    }

    /// Clears the integral.
    pub fn reset(&mut self) {
        self.integral_m_s = Vector3::zeros();
        self.saturated = false;
    }

    /// The position-error integral (m s).
    pub fn integral_m_s(&self) -> &Vector3<f64> {
        &self.integral_m_s
    }

    /// Whether the last output was saturated.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// The body wrench `[f, tau]` for `state`, integrating the position error over `dt_s`
    /// (the control period; the output is meant to be held for that long).
    pub fn update(&mut self, state: &VelocityState, dt_s: f64) -> Vector6<f64> {
        let g = &self.gains;
        let r = state.rotation();
        let v_body = Vector3::new(state.zeta[0], state.zeta[1], state.zeta[2]);
        let w = Vector3::new(state.zeta[3], state.zeta[4], state.zeta[5]);
        let e_p = state.position() - self.target.translation;
        let e_v = r * v_body;
        let limit = g.integral_limit_m_s;
        if dt_s.is_finite() && dt_s > 0.0 {
            self.integral_m_s = (self.integral_m_s + e_p * dt_s).map(|x| x.clamp(-limit, limit));
        }
        let mut f_world = Vector3::new(0.0, 0.0, self.mass_kg * self.gravity_m_s2);
        for i in 0..3 {
            f_world[i] -= g.kp_n_per_m[i] * e_p[i]
                + g.ki_n_per_m_s[i] * self.integral_m_s[i]
                + g.kd_n_s_per_m[i] * e_v[i];
        }
        let f_body = r.transpose() * f_world;
        let e_r = rotation_error(&r, &self.target.rotation);
        let mut tau = w.cross(&(self.inertia_kg_m2 * w));
        for i in 0..3 {
            tau[i] -= g.kr_n_m_per_rad[i] * e_r[i] + g.kw_n_m_s_per_rad[i] * w[i];
        }
        let (f, sf) = scale_into_box(&f_body, &g.max_force_n);
        let (t, st) = scale_into_box(&tau, &g.max_torque_n_m);
        self.saturated = sf || st;
        Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z)
    }
}

/// Scales `v` down (keeping its direction) until every `|v_i| <= limit_i`.
fn scale_into_box(v: &Vector3<f64>, limit: &[f64; 3]) -> (Vector3<f64>, bool) {
    let mut s: f64 = 1.0;
    for i in 0..3 {
        let a = v[i].abs();
        if a > limit[i] {
            s = s.min(limit[i] / a);
        }
    }
    if s < 1.0 { (v * s, true) } else { (*v, false) }
}

/// Checks a desired pose: a finite position and a rotation on SO(3) (within 1e-6); shared by
/// the PID and the geometric controller.
pub(crate) fn check_target(target: &Pose) -> Result<(), PidError> {
    if !target.translation.iter().all(|x| x.is_finite()) {
        return Err(PidError::InvalidTarget {
            reason: format!("position {:?} is not finite", target.translation.as_slice()),
        });
    }
    if !is_rotation(&target.rotation, 1e-6) {
        return Err(PidError::InvalidTarget { reason: "rotation is not on SO(3) within 1e-6".into() });
    }
    Ok(())
}
