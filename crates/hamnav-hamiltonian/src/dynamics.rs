//! Hamilton's equations on SE(3) for any [`HamiltonianModel`]:
//!
//! - (q, p) form, eq. (Ham_sys_pf_nlin): `q' = q^x M^-1 p`,
//!   `p' = -q^x^T (dT/dq + dU/dq) + p^x M^-1 p + B u`;
//! - (q, zeta) form, eqs. (Ham_sys_pf_nlin) + (hamiltonian_zetadot): `p = M zeta`,
//!   `zeta' = (d/dt M^-1) p + M^-1 p'`;
//!
//! and two fixed-step integrators: classical RK4 on R^18, as in the paper, which lets `R`
//! drift off SO(3), and a 4th-order Runge-Kutta-Munthe-Kaas integrator (RKMK4) that moves
//! `R` by the exponential map and keeps it on SO(3) to machine precision.

use hamnav_lie::{Vector12, coords_dot, coords_from_pose, pose_from_coords, so3_exp, so3_right_jacobian_inv};
use nalgebra::{Matrix3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::error::ModelError;
use crate::model::{HamiltonianModel, ModelTerms};

/// A state in the (q, p) form: generalized coordinates and generalized momentum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentumState {
    /// `q = [p, r1, r2, r3]`.
    pub q: Vector12,
    /// The generalized momentum `M zeta = [p_v, p_w]`.
    pub p: Vector6<f64>,
}

/// A state in the (q, zeta) form: generalized coordinates and body-frame velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityState {
    /// `q = [p, r1, r2, r3]`.
    pub q: Vector12,
    /// The body-frame generalized velocity `zeta = [v, w]` (m/s, rad/s).
    pub zeta: Vector6<f64>,
}

impl VelocityState {
    /// A state from a position (m), a rotation `world_from_body`, and body velocities.
    pub fn from_pose(
        position: &Vector3<f64>,
        rotation: &Matrix3<f64>,
        v_m_s: &Vector3<f64>,
        w_rad_s: &Vector3<f64>,
    ) -> Self {
        Self {
            q: coords_from_pose(position, rotation),
            zeta: Vector6::new(v_m_s.x, v_m_s.y, v_m_s.z, w_rad_s.x, w_rad_s.y, w_rad_s.z),
        }
    }

    /// Position in metres.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.q[0], self.q[1], self.q[2])
    }

    /// Rotation `world_from_body`.
    pub fn rotation(&self) -> Matrix3<f64> {
        pose_from_coords(&self.q).1
    }
}

impl MomentumState {
    /// Position in metres.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.q[0], self.q[1], self.q[2])
    }

    /// Rotation `world_from_body`.
    pub fn rotation(&self) -> Matrix3<f64> {
        pose_from_coords(&self.q).1
    }
}

/// A fixed-step integrator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Classical 4th-order Runge-Kutta on R^18 (the paper's neural ODE solver); the rotation
    /// part drifts off SO(3) at the method's truncation error.
    Rk4,
    /// 4th-order Runge-Kutta-Munthe-Kaas on SO(3) x R^3 x R^6: the rotation is advanced with the
    /// exponential map and stays on SO(3) to machine precision.
    #[default]
    LieRk4,
}

/// Hamilton's equations for a model, with the scratch storage the evaluation needs, so that
/// evaluating rates and stepping do not allocate.
pub struct Dynamics<M> {
    model: M,
    terms: ModelTerms,
}

impl<M: HamiltonianModel> Dynamics<M> {
    /// Dynamics of `model` (pass `&model` to borrow it).
    pub fn new(model: M) -> Self {
        let terms = model.new_terms();
        Self { model, terms }
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The number of control inputs.
    pub fn input_dim(&self) -> usize {
        self.model.input_dim()
    }

    /// Evaluates the model at `q` and returns its terms (valid until the next call).
    pub fn terms(&mut self, q: &Vector12) -> &ModelTerms {
        self.model.evaluate(q, &mut self.terms);
        &self.terms
    }

    /// The Hamiltonian `H = p^T M^-1(q) p / 2 + U(q)` (eq. hamiltonian_def), in joules.
    pub fn hamiltonian(&mut self, x: &MomentumState) -> f64 {
        self.model.evaluate(&x.q, &mut self.terms);
        self.terms.kinetic_energy(&x.p) + self.terms.potential
    }

    /// The momentum `p = M(q) zeta`. Errors when `M^-1(q)` is not positive definite.
    pub fn to_momentum(&mut self, x: &VelocityState) -> Result<MomentumState, ModelError> {
        self.model.evaluate(&x.q, &mut self.terms);
        let chol = self.terms.m_inv.cholesky().ok_or(ModelError::SingularMass)?;
        Ok(MomentumState { q: x.q, p: chol.solve(&x.zeta) })
    }

    /// The velocity `zeta = M^-1(q) p`.
    pub fn to_velocity(&mut self, x: &MomentumState) -> VelocityState {
        self.model.evaluate(&x.q, &mut self.terms);
        VelocityState { q: x.q, zeta: self.terms.m_inv * x.p }
    }

    /// Checks that `u` has one entry per input.
    pub fn check_input(&self, u: &[f64]) -> Result<(), ModelError> {
        if u.len() != self.model.input_dim() {
            return Err(ModelError::WrongLength {
                field: "u",
                actual: u.len(),
                expected: self.model.input_dim(),
            });
        }
        Ok(())
    }

    /// `(q', p')` of eq. (Ham_sys_pf_nlin). `u` must have [`Self::input_dim`] entries (extra
    /// entries are ignored, missing ones count as 0).
    pub fn momentum_rate(&mut self, x: &MomentumState, u: &[f64]) -> (Vector12, Vector6<f64>) {
        self.model.evaluate(&x.q, &mut self.terms);
        let zeta = self.terms.m_inv * x.p;
        let q_dot = coords_dot(&x.q, &zeta);
        let grad_q = self.model.kinetic_gradient(&x.q, &x.p) + self.terms.grad_potential;
        let p_dot = cross_dynamics(&x.q, &x.p, &zeta, &grad_q) + self.terms.input_wrench(u);
        (q_dot, p_dot)
    }

    /// `(q', zeta')` of eqs. (Ham_sys_pf_nlin) + (hamiltonian_zetadot). Errors when `M^-1(q)` is
    /// not positive definite (the momentum `M zeta` is then undefined).
    pub fn velocity_rate(
        &mut self,
        x: &VelocityState,
        u: &[f64],
    ) -> Result<(Vector12, Vector6<f64>), ModelError> {
        self.model.evaluate(&x.q, &mut self.terms);
        let chol = self.terms.m_inv.cholesky().ok_or(ModelError::SingularMass)?;
        let p = chol.solve(&x.zeta);
        let q_dot = coords_dot(&x.q, &x.zeta);
        let grad_q = self.model.kinetic_gradient(&x.q, &p) + self.terms.grad_potential;
        let p_dot = cross_dynamics(&x.q, &p, &x.zeta, &grad_q) + self.terms.input_wrench(u);
        let zeta_dot = self.model.m_inv_rate(&x.q, &q_dot) * p + self.terms.m_inv * p_dot;
        Ok((q_dot, zeta_dot))
    }

    /// One step of `dt_s` seconds in the (q, p) form with the input held constant.
    pub fn step_momentum(
        &mut self,
        x: &MomentumState,
        u: &[f64],
        dt_s: f64,
        integrator: Integrator,
    ) -> MomentumState {
        let mut rate = |q: &Vector12, p: &Vector6<f64>| {
            let (q_dot, p_dot) = self.momentum_rate(&MomentumState { q: *q, p: *p }, u);
            (q_dot, p_dot)
        };
        let (q, p) = match integrator {
            Integrator::Rk4 => rk4(&x.q, &x.p, dt_s, &mut rate),
            Integrator::LieRk4 => rkmk4(&x.q, &x.p, dt_s, &mut rate),
        };
        MomentumState { q, p }
    }

    /// One step of `dt_s` seconds in the (q, zeta) form with the input held constant.
    pub fn step_velocity(
        &mut self,
        x: &VelocityState,
        u: &[f64],
        dt_s: f64,
        integrator: Integrator,
    ) -> Result<VelocityState, ModelError> {
        let mut err = None;
        let mut rate = |q: &Vector12, zeta: &Vector6<f64>| match self
            .velocity_rate(&VelocityState { q: *q, zeta: *zeta }, u)
        {
            Ok(r) => r,
            Err(e) => {
                err = Some(e);
                (Vector12::zeros(), Vector6::zeros())
            }
        };
        let (q, zeta) = match integrator {
            Integrator::Rk4 => rk4(&x.q, &x.zeta, dt_s, &mut rate),
            Integrator::LieRk4 => rkmk4(&x.q, &x.zeta, dt_s, &mut rate),
        };
        match err {
            Some(e) => Err(e),
            None => Ok(VelocityState { q, zeta }),
        }
    }
}

/// `-q^x^T grad_q + p^x zeta`, computed without forming the operators.
#[inline]
fn cross_dynamics(q: &Vector12, p: &Vector6<f64>, zeta: &Vector6<f64>, grad_q: &Vector12) -> Vector6<f64> {
    let (_, r) = pose_from_coords(q);
    let gp = Vector3::new(grad_q[0], grad_q[1], grad_q[2]);
    // q^x^T grad = [R^T g_p ; sum_i hat(r_i)^T g_ri] and hat(r)^T g = g x r.
    let mut ang = Vector3::zeros();
    for i in 0..3 {
        let ri = Vector3::new(q[3 + 3 * i], q[4 + 3 * i], q[5 + 3 * i]);
        let gi = Vector3::new(grad_q[3 + 3 * i], grad_q[4 + 3 * i], grad_q[5 + 3 * i]);
        ang += gi.cross(&ri);
    }
    let lin = r.transpose() * gp;
    let pv = Vector3::new(p[0], p[1], p[2]);
    let pw = Vector3::new(p[3], p[4], p[5]);
    let v = Vector3::new(zeta[0], zeta[1], zeta[2]);
    let w = Vector3::new(zeta[3], zeta[4], zeta[5]);
    let top = pv.cross(&w) - lin;
    let bottom = pv.cross(&v) + pw.cross(&w) - ang;
    Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z)
}

/// Classical RK4 on R^12 x R^6.
pub fn rk4<F>(q: &Vector12, y: &Vector6<f64>, h: f64, f: &mut F) -> (Vector12, Vector6<f64>)
where
    F: FnMut(&Vector12, &Vector6<f64>) -> (Vector12, Vector6<f64>),
{
    let (k1q, k1y) = f(q, y);
    let (k2q, k2y) = f(&(q + k1q * (0.5 * h)), &(y + k1y * (0.5 * h)));
    let (k3q, k3y) = f(&(q + k2q * (0.5 * h)), &(y + k2y * (0.5 * h)));
    let (k4q, k4y) = f(&(q + k3q * h), &(y + k3y * h));
    (q + (k1q + (k2q + k3q) * 2.0 + k4q) * (h / 6.0), y + (k1y + (k2y + k3y) * 2.0 + k4y) * (h / 6.0))
}

/// RKMK4 on SO(3) x R^3 x R^6 for a rate function given in the `q` coordinates. The angular
/// velocity is read from the rate of the rotation rows, `r_i' = r_i x w`, as
/// `w = (R^T R')^vee`, and the rotation is advanced as `R0 exp(theta)` with
/// `theta' = J_r(theta)^-1 w`.
pub fn rkmk4<F>(q: &Vector12, y: &Vector6<f64>, h: f64, f: &mut F) -> (Vector12, Vector6<f64>)
where
    F: FnMut(&Vector12, &Vector6<f64>) -> (Vector12, Vector6<f64>),
{
    let (p0, r0) = pose_from_coords(q);
    // Body angular velocity from q' = (p', rows of R hat(w)).
    let omega = |qq: &Vector12, q_dot: &Vector12| -> Vector3<f64> {
        let (_, r) = pose_from_coords(qq);
        let (_, r_dot) = pose_from_coords(q_dot);
        hamnav_lie::vee(&(r.transpose() * r_dot))
    };
    let at = |theta: &Vector3<f64>, dp: &Vector3<f64>| coords_from_pose(&(p0 + dp), &(r0 * so3_exp(theta)));
    let pdot = |q_dot: &Vector12| Vector3::new(q_dot[0], q_dot[1], q_dot[2]);

    let (k1q, k1y) = f(q, y);
    let t1 = omega(q, &k1q);
    let v1 = pdot(&k1q);

    let th2 = t1 * (0.5 * h);
    let q2 = at(&th2, &(v1 * (0.5 * h)));
    let (k2q, k2y) = f(&q2, &(y + k1y * (0.5 * h)));
    let t2 = so3_right_jacobian_inv(&th2) * omega(&q2, &k2q);
    let v2 = pdot(&k2q);

    let th3 = t2 * (0.5 * h);
    let q3 = at(&th3, &(v2 * (0.5 * h)));
    let (k3q, k3y) = f(&q3, &(y + k2y * (0.5 * h)));
    let t3 = so3_right_jacobian_inv(&th3) * omega(&q3, &k3q);
    let v3 = pdot(&k3q);

    let th4 = t3 * h;
    let q4 = at(&th4, &(v3 * h));
    let (k4q, k4y) = f(&q4, &(y + k3y * h));
    let t4 = so3_right_jacobian_inv(&th4) * omega(&q4, &k4q);
    let v4 = pdot(&k4q);

    let theta = (t1 + (t2 + t3) * 2.0 + t4) * (h / 6.0);
    let dp = (v1 + (v2 + v3) * 2.0 + v4) * (h / 6.0);
    (at(&theta, &dp), y + (k1y + (k2y + k3y) * 2.0 + k4y) * (h / 6.0))
}
