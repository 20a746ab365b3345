//! The geometric tracking controller of Lee, Leok and McClamroch ("Geometric tracking control
//! of a quadrotor UAV on SE(3)", CDC 2010) for an under-actuated multirotor whose rotors all
//! push along body `z`, used to fly the quadrotor's training data (the quadrotor counterpart
//! of the hexarotor's PID flights of section 3.2), regulating to a fixed pose.
//!
//! With `e_x = p - p*`, `e_v = R v` (the target is at rest) and gravity feed-forward, the
//! desired force is `F = -k_x e_x - k_v e_v + m g e3`; the collective thrust is its component
//! along the body `z` axis, `f = F . R e3`. The desired attitude has `b3* = F / |F|` and the
//! target's heading: `b2* = b3* x b1c / |b3* x b1c|`, `b1* = b2* x b3*` with `b1c` the target's
//! body `x` axis, and the torque is `tau = -k_R e_R - k_w w + w x J w` with
//! `e_R = (R*^T R - R^T R*)^vee / 2`. The wrench `[f e3, tau]` is turned into rotor thrusts by
//! the inverse of the `4 x 4` map from the thrusts to `(f_z, tau)` (rows 2..6 of the rotor map
//! `B`), each thrust clamped to `[thrust_min_n, thrust_max_n]`.

use hamnav_hamiltonian::{RigidBody, VelocityState};
use hamnav_lie::{Pose, rotation_error};
use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::pid::PidError;

/// Gains and thrust limits of [`GeometricController`] (TOML: a table with these keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometricGains {
    /// Position gain `k_x` per world axis, N/m.
    pub kx_n_per_m: [f64; 3],
    /// Velocity gain `k_v` per world axis, N s/m.
    pub kv_n_s_per_m: [f64; 3],
    /// Attitude gain `k_R` per body axis, N m/rad.
    pub kr_n_m_per_rad: [f64; 3],
    /// Angular-rate gain `k_w` per body axis, N m s/rad.
    pub kw_n_m_s_per_rad: [f64; 3],
    /// Least thrust per rotor, N.
    pub thrust_min_n: f64,
    /// Largest thrust per rotor, N.
    pub thrust_max_n: f64,
    /// Largest tilt of the desired thrust direction from world `z`, degrees (the horizontal
    /// part of `F` is scaled down beyond it).
    pub max_tilt_deg: f64,
}

impl GeometricGains {
    /// Checks every gain and limit; errors name the field and value.
    pub fn validate(&self) -> Result<(), PidError> {
        let bad = |field: String, value: f64, reason| Err(PidError::InvalidGain { field, value, reason });
        for (name, v) in [
            ("kx_n_per_m", &self.kx_n_per_m),
            ("kv_n_s_per_m", &self.kv_n_s_per_m),
            ("kr_n_m_per_rad", &self.kr_n_m_per_rad),
            ("kw_n_m_s_per_rad", &self.kw_n_m_s_per_rad),
        ] {
            for (i, x) in v.iter().enumerate() {
                if !(x.is_finite() && *x > 0.0) {
                    return bad(format!("{name}[{i}]"), *x, "must be positive and finite");
                }
            }
        }
        if !(self.thrust_min_n.is_finite() && self.thrust_min_n >= 0.0) {
            return bad("thrust_min_n".into(), self.thrust_min_n, "must be finite and not negative");
        }
        if !(self.thrust_max_n.is_finite() && self.thrust_max_n > self.thrust_min_n) {
            return bad("thrust_max_n".into(), self.thrust_max_n, "must be finite and above thrust_min_n");
        }
        if !(self.max_tilt_deg.is_finite() && self.max_tilt_deg > 0.0 && self.max_tilt_deg < 90.0) {
            return bad("max_tilt_deg".into(), self.max_tilt_deg, "must be in (0, 90) degrees");
        }
        Ok(())
    }
}

/// The geometric controller for a multirotor with `B` of 4 columns whose force rows are
/// `[0; 0; b_z]` (every thrust along body `z`).
#[derive(Clone, Debug)]
pub struct GeometricController {
    gains: GeometricGains,
    mass_kg: f64,
    inertia_kg_m2: Matrix3<f64>,
    gravity_m_s2: f64,
    wrench_from_thrusts_inv: Matrix4<f64>,
    target: Pose,
    saturated: bool,
}

impl GeometricController {
    /// A controller for `body` (its mass, inertia, gravity and 6 x 4 input matrix), target at
    /// the origin, level. Errors when `B` is not 6 x 4 with thrusts along body `z` only or its
    /// `(f_z, tau)` rows are singular.
    pub fn new(gains: GeometricGains, body: &RigidBody) -> Result<Self, PidError> {
        gains.validate()?;
        let b = body.input_matrix();
        let not_quad = |reason: &'static str| PidError::InvalidGain {
            field: "input_matrix".into(),
            value: b.ncols() as f64,
            reason,
        };
        if b.ncols() != 4 {
            return Err(not_quad("the geometric controller needs 4 rotor inputs"));
        }
        let scale = b.amax();
        if (0..2).any(|i| (0..4).any(|j| b[(i, j)].abs() > 1e-12 * scale)) {
            return Err(not_quad("every rotor must push along body z only (rows 0 and 1 of B must be 0)"));
        }
        let a = Matrix4::from_fn(|i, j| b[(i + 2, j)]);
        let inv = a.try_inverse().ok_or_else(|| not_quad("the (f_z, tau) rows of B are singular"))?;
        Ok(Self {
            gains,
            mass_kg: body.mass_kg(),
            inertia_kg_m2: *body.inertia_kg_m2(),
            gravity_m_s2: body.gravity_m_s2(),
            wrench_from_thrusts_inv: inv,
            target: Pose::identity(),
            saturated: false,
        })
    }

    /// Sets the desired pose (its heading is used; its tilt cannot be held while hovering).
    pub fn set_target(&mut self, target: &Pose) -> Result<(), PidError> {
        crate::pid::check_target(target)?;
        self.target = *target;
        Ok(())
    }

    /// Whether the last output had a thrust clamped.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// The desired attitude for the desired force `f_world` (`b3* = F / |F|`, the target's
    /// heading).
    pub fn desired_attitude(&self, f_world: &Vector3<f64>) -> Matrix3<f64> {
        let b3 = if f_world.norm() > 0.0 { f_world.normalize() } else { Vector3::z() };
        let b1c = self.target.rotation.column(0).into_owned();
        let mut b2 = b3.cross(&b1c);
        if b2.norm() < 1e-9 {
            b2 = b3.cross(&Vector3::x());
        }
        let b2 = b2.normalize();
        let b1 = b2.cross(&b3);
        Matrix3::from_columns(&[b1, b2, b3])
    }

    /// The rotor thrusts (N) for `state`.
    pub fn update(&mut self, state: &VelocityState) -> Vector4<f64> {
        let g = &self.gains;
        let r = state.rotation();
        let v_body = Vector3::new(state.zeta[0], state.zeta[1], state.zeta[2]);
        let w = Vector3::new(state.zeta[3], state.zeta[4], state.zeta[5]);
        let e_x = state.position() - self.target.translation;
        let e_v = r * v_body;
        let mut f = Vector3::new(0.0, 0.0, self.mass_kg * self.gravity_m_s2);
        for i in 0..3 {
            f[i] -= g.kx_n_per_m[i] * e_x[i] + g.kv_n_s_per_m[i] * e_v[i];
        }
        // Limit the tilt of the thrust direction (keeping the vertical part).
        let max_h = f.z.max(0.0) * g.max_tilt_deg.to_radians().tan();
        let h = f.xy().norm();
        if h > max_h && h > 0.0 {
            let s = max_h / h;
            f.x *= s;
            f.y *= s;
        }
        let r_d = self.desired_attitude(&f);
        let thrust = f.dot(&r.column(2));
        let e_r = rotation_error(&r, &r_d);
        let mut tau = w.cross(&(self.inertia_kg_m2 * w));
        for i in 0..3 {
            tau[i] -= g.kr_n_m_per_rad[i] * e_r[i] + g.kw_n_m_s_per_rad[i] * w[i];
        }
        let t = self.wrench_from_thrusts_inv * Vector4::new(thrust, tau.x, tau.y, tau.z);
        let clamped = t.map(|x| x.clamp(g.thrust_min_n, g.thrust_max_n));
        self.saturated = clamped != t;
        clamped
    }
}
