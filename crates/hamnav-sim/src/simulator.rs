//! A fixed-rate simulator of Hamilton's equations on SE(3) (eq. Ham_sys_pf_nlin) for a
//! [`HamiltonianModel`], by default the true rigid body of section 3.2, with the input (the
//! 6-D body wrench `[force, torque]` for `B = I`) held constant between steps.
//!
//! Time is an integer step counter divided by the physics rate, so it never drifts from
//! the sample grid. The state is kept in (q, p) form, where stepping is cheapest, and
//! mirrored in (q, zeta) form for the accessors. Stepping does not allocate.

use hamnav_hamiltonian::{Dynamics, HamiltonianModel, Integrator, MomentumState, RigidBody, VelocityState};
use hamnav_lie::{Pose, Vector12, coords_from_pose, is_rotation, pose_from_coords, project_to_so3};
use nalgebra::{Matrix3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Tolerance on `max |R^T R - I|` for a state given to the simulator; rotations within it
/// but further than 1e-12 from SO(3) are projected onto it.
pub const STATE_ROTATION_TOLERANCE: f64 = 1e-6;

/// An invalid simulator setting, input or state.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    /// A setting is out of its domain.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidParameter {
        /// The setting's name.
        field: &'static str,
        /// The offending value.
        value: String,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// The input has the wrong number of entries.
    #[error("input u has {actual} entries, the model takes {expected}")]
    WrongInputLength {
        /// Entries given.
        actual: usize,
        /// The model's input dimension.
        expected: usize,
    },
    /// An input entry is NaN or infinite.
    #[error("input u[{index}] = {value} is not finite")]
    NonFiniteInput {
        /// The entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A state is not finite or its rotation is not on SO(3).
    #[error("invalid state: {field}: {reason}")]
    InvalidState {
        /// Which part of the state.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Settings of a [`Simulator`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorConfig {
    /// Physics steps per second.
    pub physics_rate_hz: f64,
    /// The integrator.
    #[serde(default)]
    pub integrator: Integrator,
}

impl Default for SimulatorConfig {
    /// 480 Hz (four steps per 120 Hz sample) with the Lie-group RK4.
    fn default() -> Self {
        Self { physics_rate_hz: 480.0, integrator: Integrator::LieRk4 }
    }
}

/// Simulates a [`HamiltonianModel`] at a fixed physics rate with a held input.
pub struct Simulator<M: HamiltonianModel = RigidBody> {
    dynamics: Dynamics<M>,
    momentum: MomentumState,
    velocity: VelocityState,
    input: Vec<f64>,
    steps: u64,
    rate_hz: f64,
    dt_s: f64,
    integrator: Integrator,
}

impl<M: HamiltonianModel> Simulator<M> {
    /// A simulator of `model` starting at `initial` (time 0) with zero input.
    pub fn new(model: M, config: &SimulatorConfig, initial: &VelocityState) -> Result<Self, SimError> {
        let rate = config.physics_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(SimError::InvalidParameter {
                field: "physics_rate_hz",
                value: format!("{rate}"),
                reason: "must be positive and finite",
            });
        }
        let input = vec![0.0; model.input_dim()];
        let mut dynamics = Dynamics::new(model);
        let velocity = checked_state(initial)?;
        let momentum = dynamics.to_momentum(&velocity).map_err(|e| SimError::InvalidState {
            field: "q",
            reason: format!("the model's mass matrix is singular here ({e})"),
        })?;
        Ok(Self {
            dynamics,
            momentum,
            velocity,
            input,
            steps: 0,
            rate_hz: rate,
            dt_s: 1.0 / rate,
            integrator: config.integrator,
        })
    }

    /// Restarts from `state` at time 0; the input is kept.
    pub fn reset(&mut self, state: &VelocityState) -> Result<(), SimError> {
        let velocity = checked_state(state)?;
        self.momentum = self.dynamics.to_momentum(&velocity).map_err(|e| SimError::InvalidState {
            field: "q",
            reason: format!("the model's mass matrix is singular here ({e})"),
        })?;
        self.velocity = velocity;
        self.steps = 0;
        Ok(())
    }

    /// Replaces the simulated model from now on (e.g. a payload changing the mass and inertia),
    /// keeping the time, the input and the state in (q, zeta) form: the velocities are
    /// unchanged and the momenta follow the new mass matrix.
    pub fn replace_model(&mut self, model: M) -> Result<(), SimError> {
        if model.input_dim() != self.input.len() {
            return Err(SimError::WrongInputLength { actual: model.input_dim(), expected: self.input.len() });
        }
        let mut dynamics = Dynamics::new(model);
        self.momentum = dynamics.to_momentum(&self.velocity).map_err(|e| SimError::InvalidState {
            field: "q",
            reason: format!("the new model's mass matrix is singular here ({e})"),
        })?;
        self.dynamics = dynamics;
        Ok(())
    }

    /// Sets the input held from now on (the body wrench `[f_x, f_y, f_z, tau_x, tau_y, tau_z]`
    /// in N and N m for the rigid body).
    pub fn set_input(&mut self, u: &[f64]) -> Result<(), SimError> {
        if u.len() != self.input.len() {
            return Err(SimError::WrongInputLength { actual: u.len(), expected: self.input.len() });
        }
        if let Some((index, &value)) = u.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(SimError::NonFiniteInput { index, value });
        }
        self.input.copy_from_slice(u);
        Ok(())
    }

    /// The input currently held.
    pub fn input(&self) -> &[f64] {
        &self.input
    }

    /// Advances one physics step of [`Self::dt_s`].
    pub fn step(&mut self) {
        self.momentum = self.dynamics.step_momentum(&self.momentum, &self.input, self.dt_s, self.integrator);
        self.velocity = self.dynamics.to_velocity(&self.momentum);
        self.steps += 1;
    }

    /// Advances `n` physics steps.
    pub fn step_n(&mut self, n: u64) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Simulated time in seconds: the step counter divided by the rate.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 / self.rate_hz
    }

    /// Physics steps taken since the start (or the last reset).
    pub fn step_count(&self) -> u64 {
        self.steps
    }

    /// The physics rate in Hz.
    pub fn physics_rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The physics step in seconds.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The model.
    pub fn model(&self) -> &M {
        self.dynamics.model()
    }

    /// The state in (q, zeta) form.
    pub fn state(&self) -> &VelocityState {
        &self.velocity
    }

    /// The state in (q, p) form.
    pub fn momentum_state(&self) -> &MomentumState {
        &self.momentum
    }

    /// The generalized coordinates `q = [p, r1, r2, r3]`.
    pub fn coords(&self) -> &Vector12 {
        &self.velocity.q
    }

    /// Position in the world frame (m).
    pub fn position_m(&self) -> Vector3<f64> {
        self.velocity.position()
    }

    /// Rotation `world_from_body`.
    pub fn rotation(&self) -> Matrix3<f64> {
        self.velocity.rotation()
    }

    /// The pose `world_from_body`.
    pub fn pose(&self) -> Pose {
        let (p, r) = pose_from_coords(&self.velocity.q);
        Pose::new(r, p)
    }

    /// Body-frame generalized velocity `zeta = [v, w]`.
    pub fn zeta(&self) -> &Vector6<f64> {
        &self.velocity.zeta
    }

    /// Body-frame linear velocity (m/s).
    pub fn velocity_body_m_s(&self) -> Vector3<f64> {
        self.velocity.zeta.fixed_rows::<3>(0).into_owned()
    }

    /// World-frame linear velocity `R v` (m/s).
    pub fn velocity_world_m_s(&self) -> Vector3<f64> {
        self.rotation() * self.velocity_body_m_s()
    }

    /// Body-frame angular velocity (rad/s).
    pub fn angular_velocity_body_rad_s(&self) -> Vector3<f64> {
        self.velocity.zeta.fixed_rows::<3>(3).into_owned()
    }

    /// The Hamiltonian (total energy, eq. hamiltonian_def) of the current state in joules.
    pub fn energy_j(&mut self) -> f64 {
        let x = self.momentum;
        self.dynamics.hamiltonian(&x)
    }
}

/// Checks a state (finite, rotation on SO(3) within [`STATE_ROTATION_TOLERANCE`]) and
/// returns it with the rotation projected onto SO(3) when it is not already there to 1e-12.
fn checked_state(x: &VelocityState) -> Result<VelocityState, SimError> {
    if let Some(i) = x.q.iter().position(|v| !v.is_finite()) {
        return Err(SimError::InvalidState {
            field: "q",
            reason: format!("q[{i}] = {} is not finite", x.q[i]),
        });
    }
    if let Some(i) = x.zeta.iter().position(|v| !v.is_finite()) {
        return Err(SimError::InvalidState {
            field: "zeta",
            reason: format!("zeta[{i}] = {} is not finite", x.zeta[i]),
        });
    }
    let (p, r) = pose_from_coords(&x.q);
    if !is_rotation(&r, STATE_ROTATION_TOLERANCE) {
        return Err(SimError::InvalidState {
            field: "q (rotation rows)",
            reason: format!(
                "R is not a rotation within {STATE_ROTATION_TOLERANCE}: max |R^T R - I| = {:e}, det R = {}",
                hamnav_lie::orthonormality_error(&r),
                r.determinant()
            ),
        });
    }
    let r = if hamnav_lie::orthonormality_error(&r) > 1e-12 { project_to_so3(&r).unwrap_or(r) } else { r };
    Ok(VelocityState { q: coords_from_pose(&p, &r), zeta: x.zeta })
}
