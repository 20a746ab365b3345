//! Closed-loop regulation runs for Lemma 1 and Proposition 1 (section 4.1, eq. cls_nln): a
//! plant model, stepped with [`hamnav_hamiltonian::Dynamics`] as the simulator steps it, under
//! a [`Controller`] built on any model (the plant's own, or a learned one). The same helper
//! checks convergence with the true model and, later, the learned model controlling the true
//! plant.
//!
//! The helpers run any [`RegulationLaw`]: the IDA-PBC [`Controller`] (whose Lyapunov function
//! is `H_d`) and the under-actuated [`crate::UnderactuatedController`] (whose Lyapunov function
//! is `V` of `docs/quadrotor.md`). "`H_d`" below is the law's Lyapunov function.
//!
//! Every step records `H_d` (with the controller's model), its increase over the step, the
//! position error against Proposition 1's bound `dbar`, and the dynamic safety margin. Two
//! ways of applying the control are offered:
//!
//! - [`ControlHold::ZeroOrderHold`]: `u` is computed once per physics step and held over it, as
//!   a digital controller at the physics rate (and the simulator) applies it. The closed loop is
//!   then sampled: over a step `dH_d/dt = -zeta^T K_d zeta + zeta^T B (u_k - pi(x(t)))`, and `H_d`
//!   may rise by the hold's error, of order `dt^3` per step where the dissipation vanishes.
//! - [`ControlHold::Continuous`]: `u = pi(x)` is recomputed at every integrator stage, so the
//!   integrator integrates the closed-loop ODE itself and `H_d` can rise only by the
//!   integrator's truncation error (order `dt^5` per step for the 4th-order methods), which the
//!   run can estimate by step doubling ([`RegulationSettings::estimate_step_error`]).

use hamnav_hamiltonian::{Dynamics, HamiltonianModel, Integrator, MomentumState, VelocityState, rk4, rkmk4};
use hamnav_lie::{Vector12, random_rotation};
use nalgebra::{Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::controller::{Controller, ControllerOutput};
use crate::energy::Reference;
use crate::error::ControlError;
use crate::gains::ControlConfig;

/// A control law the regulation helpers can run: it maps a measured state `(q, zeta)` and a
/// reference to an input and a value of its Lyapunov function. Implemented by the IDA-PBC
/// [`Controller`] (Lyapunov function `H_d`) and by [`crate::UnderactuatedController`].
pub trait RegulationLaw {
    /// What one evaluation returns.
    type Output: RegulationSample;

    /// The control at a measured state, with the truncated obstacle distance `dbar(p*, O)` of
    /// the reference position (`f64::INFINITY` for none).
    fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<Self::Output, ControlError>;

    /// The law's Lyapunov function alone at a measured state (J).
    fn lyapunov_j(&mut self, x: &VelocityState, reference: &Reference) -> Result<f64, ControlError>;
}

/// What the regulation helpers read from one evaluation of a [`RegulationLaw`].
pub trait RegulationSample {
    /// The input `u` (one entry per model input).
    fn u(&self) -> &[f64];
    /// The law's Lyapunov function at the state (J).
    fn lyapunov_j(&self) -> f64;
    /// The position error `p - p*` (world frame, m).
    fn position_error_m(&self) -> Vector3<f64>;
    /// The attitude error the law converges to zero (rad).
    fn attitude_error_rad(&self) -> f64;
    /// The dynamic safety margin `Delta E` (m^2).
    fn safety_margin_m2(&self) -> f64;
    /// Whether the law's conditions for the Lyapunov decrease hold at this state (always for
    /// the IDA-PBC law with an invertible `B`).
    fn in_domain(&self) -> bool {
        true
    }
}

impl RegulationSample for ControllerOutput {
    fn u(&self) -> &[f64] {
        ControllerOutput::u(self)
    }
    fn lyapunov_j(&self) -> f64 {
        self.desired_hamiltonian_j
    }
    fn position_error_m(&self) -> Vector3<f64> {
        self.position_error_m
    }
    fn attitude_error_rad(&self) -> f64 {
        self.attitude_error_rad
    }
    fn safety_margin_m2(&self) -> f64 {
        self.margin.safety_margin_m2
    }
}

impl<M: HamiltonianModel> RegulationLaw for Controller<M> {
    type Output = ControllerOutput;

    fn compute(
        &mut self,
        x: &VelocityState,
        reference: &Reference,
        obstacle_distance_m: f64,
    ) -> Result<ControllerOutput, ControlError> {
        Controller::compute(self, x, reference, obstacle_distance_m)
    }

    fn lyapunov_j(&mut self, x: &VelocityState, reference: &Reference) -> Result<f64, ControlError> {
        Ok(self.desired_energy(x, reference)?.total_j())
    }
}

/// How the control input is applied between physics steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlHold {
    /// Computed once per physics step and held over it (a digital controller at the physics
    /// rate; what a simulator does).
    #[default]
    ZeroOrderHold,
    /// Recomputed at every integrator stage (the integrator integrates eq. (cls_nln)).
    Continuous,
}

/// Settings of one regulation run.
#[derive(Clone, Debug, PartialEq)]
pub struct RegulationSettings {
    /// Physics step in seconds.
    pub dt_s: f64,
    /// Length of the run in seconds.
    pub duration_s: f64,
    /// The plant's integrator.
    pub integrator: Integrator,
    /// How the input is applied between steps.
    pub hold: ControlHold,
    /// Convergence: final position error below this (m).
    pub position_tolerance_m: f64,
    /// Convergence: final attitude error below this (rad).
    pub attitude_tolerance_rad: f64,
    /// The truncated obstacle distance `dbar(p*, O)` (m) for `Delta E` and Proposition 1's
    /// bound `|p(t) - p*| <= dbar`; `f64::INFINITY` for none.
    pub obstacle_distance_m: f64,
    /// Also take each step as two half steps and record the step-doubling (Richardson)
    /// estimate `|H_d(x_h) - H_d(x_h/2,h/2)| * 16/15` of the integrator's one-step error in
    /// `H_d` (triples the cost).
    pub estimate_step_error: bool,
}

impl RegulationSettings {
    /// The convergence test: 20 s at a 2 ms physics step (500 Hz control with the
    /// input held), RKMK4, position error < 1 mm and attitude error < 0.1 degree at the end.
    pub fn paper_hexarotor() -> Self {
        Self {
            dt_s: 2e-3,
            duration_s: 20.0,
            integrator: Integrator::LieRk4,
            hold: ControlHold::ZeroOrderHold,
            position_tolerance_m: 1e-3,
            attitude_tolerance_rad: 0.1f64.to_radians(),
            obstacle_distance_m: f64::INFINITY,
            estimate_step_error: false,
        }
    }

    fn validate(&self) -> Result<usize, ControlError> {
        let bad = |field: &str, value: f64, reason: &str| ControlError::InvalidParameter {
            field: format!("regulation.{field}"),
            value: format!("{value}"),
            reason: reason.into(),
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(bad("dt_s", self.dt_s, "must be positive and finite"));
        }
        if !(self.duration_s.is_finite() && self.duration_s >= 0.0) {
            return Err(bad("duration_s", self.duration_s, "must be non-negative and finite"));
        }
        if self.position_tolerance_m.is_nan() || self.position_tolerance_m <= 0.0 {
            return Err(bad("position_tolerance_m", self.position_tolerance_m, "must be positive"));
        }
        if self.attitude_tolerance_rad.is_nan() || self.attitude_tolerance_rad <= 0.0 {
            return Err(bad("attitude_tolerance_rad", self.attitude_tolerance_rad, "must be positive"));
        }
        if self.obstacle_distance_m.is_nan() || self.obstacle_distance_m < 0.0 {
            return Err(bad("obstacle_distance_m", self.obstacle_distance_m, "must be non-negative"));
        }
        Ok((self.duration_s / self.dt_s).round() as usize)
    }
}

impl Default for RegulationSettings {
    fn default() -> Self {
        Self::paper_hexarotor()
    }
}

/// How a regulation run ended.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum RegulationStatus {
    /// Both errors were within tolerance at the end of the run.
    Converged,
    /// The run ended with an error above tolerance.
    NotConverged,
    /// The controller could not act at some state (for example a learned `B(q)` that became
    /// ill conditioned); the statistics cover the run up to that time.
    ControlFailed {
        /// When it failed (s).
        time_s: f64,
        /// Why.
        error: ControlError,
    },
}

/// What a regulation run measured. `H_d` and `Delta E` are the controller's (its model's);
/// positions and attitudes are the plant's.
#[derive(Clone, Debug, PartialEq)]
pub struct RegulationOutcome {
    /// How it ended.
    pub status: RegulationStatus,
    /// Physics steps taken.
    pub steps: usize,
    /// `|p - p*|` at the end (m).
    pub final_position_error_m: f64,
    /// `|log(R*^T R)|` at the end (rad).
    pub final_attitude_error_rad: f64,
    /// The time from which both errors stayed within tolerance to the end, if they were
    /// within tolerance at the end (s).
    pub settling_time_s: Option<f64>,
    /// `H_d` at the start (J).
    pub initial_desired_hamiltonian_j: f64,
    /// `H_d` at the end (J).
    pub final_desired_hamiltonian_j: f64,
    /// The largest increase of `H_d` over one control step, `max_k H_d(k+1) - H_d(k)`, or 0
    /// if it never increased (J).
    pub max_desired_hamiltonian_increase_j: f64,
    /// The step at which that largest increase happened.
    pub max_increase_step: usize,
    /// With [`RegulationSettings::estimate_step_error`]: the largest step-doubling estimate of
    /// the integrator's one-step error in `H_d` (J).
    pub max_step_error_estimate_j: Option<f64>,
    /// With [`RegulationSettings::estimate_step_error`]: `max_k (H_d(k+1) - H_d(k) - est_k)`,
    /// which is `<= 0` when every increase is within the integrator's estimated error (J).
    pub max_increase_beyond_estimate_j: Option<f64>,
    /// `max_t |p(t) - p*|` (m).
    pub max_position_error_m: f64,
    /// `Delta E` at the start (m^2).
    pub initial_safety_margin_m2: f64,
    /// `min_t Delta E` (m^2).
    pub min_safety_margin_m2: f64,
    /// `max_t (|p(t) - p*| - dbar)`: Proposition 1 says it is `<= 0` when
    /// `Delta E(x0, x*) >= 0` (m).
    pub max_bound_violation_m: f64,
    /// Control steps (the start included) at which the law's conditions for the Lyapunov
    /// decrease did not hold ([`RegulationSample::in_domain`]; always 0 for IDA-PBC).
    pub out_of_domain_steps: usize,
}

/// Tracks the statistics of a run.
struct Recorder {
    tol_p: f64,
    tol_r: f64,
    dbar: f64,
    dt: f64,
    steps: usize,
    initial_h: f64,
    prev_h: f64,
    last_h: f64,
    last_p: f64,
    last_r: f64,
    last_outside_step: Option<usize>,
    max_increase: f64,
    max_increase_step: usize,
    max_est: Option<f64>,
    max_beyond: Option<f64>,
    max_p: f64,
    initial_margin: f64,
    min_margin: f64,
    max_violation: f64,
    out_of_domain: usize,
}

impl Recorder {
    fn new(settings: &RegulationSettings, first: &impl RegulationSample) -> Self {
        let h0 = first.lyapunov_j();
        let mut r = Self {
            tol_p: settings.position_tolerance_m,
            tol_r: settings.attitude_tolerance_rad,
            dbar: settings.obstacle_distance_m,
            dt: settings.dt_s,
            steps: 0,
            initial_h: h0,
            prev_h: h0,
            last_h: h0,
            last_p: 0.0,
            last_r: 0.0,
            last_outside_step: None,
            max_increase: 0.0,
            max_increase_step: 0,
            max_est: settings.estimate_step_error.then_some(0.0),
            max_beyond: settings.estimate_step_error.then_some(f64::NEG_INFINITY),
            max_p: 0.0,
            initial_margin: first.safety_margin_m2(),
            min_margin: f64::INFINITY,
            max_violation: f64::NEG_INFINITY,
            out_of_domain: 0,
        };
        r.observe(first, 0, None);
        r
    }

    /// Records the state after `step` steps; `est` is the step-error estimate of the step that
    /// led to it.
    fn observe(&mut self, out: &impl RegulationSample, step: usize, est: Option<f64>) {
        let h = out.lyapunov_j();
        if step > 0 {
            let increase = h - self.prev_h;
            if increase > self.max_increase {
                self.max_increase = increase;
                self.max_increase_step = step;
            }
            if let (Some(e), Some(me), Some(mb)) = (est, self.max_est.as_mut(), self.max_beyond.as_mut()) {
                *me = me.max(e);
                *mb = mb.max(increase - e);
            }
        }
        self.prev_h = h;
        self.last_h = h;
        self.steps = step;
        let p_err = out.position_error_m().norm();
        let r_err = out.attitude_error_rad();
        self.last_p = p_err;
        self.last_r = r_err;
        if !(p_err < self.tol_p && r_err < self.tol_r) {
            self.last_outside_step = Some(step);
        }
        if !out.in_domain() {
            self.out_of_domain += 1;
        }
        self.max_p = self.max_p.max(p_err);
        self.min_margin = self.min_margin.min(out.safety_margin_m2());
        self.max_violation = self.max_violation.max(p_err - self.dbar);
    }

    fn finish(self, failure: Option<(f64, ControlError)>) -> RegulationOutcome {
        let converged = self.last_p < self.tol_p && self.last_r < self.tol_r;
        let status = match failure {
            Some((time_s, error)) => RegulationStatus::ControlFailed { time_s, error },
            None if converged => RegulationStatus::Converged,
            None => RegulationStatus::NotConverged,
        };
        let settling_time_s = if converged {
            Some(self.last_outside_step.map_or(0.0, |k| (k + 1) as f64 * self.dt))
        } else {
            None
        };
        RegulationOutcome {
            status,
            steps: self.steps,
            final_position_error_m: self.last_p,
            final_attitude_error_rad: self.last_r,
            settling_time_s,
            initial_desired_hamiltonian_j: self.initial_h,
            final_desired_hamiltonian_j: self.last_h,
            max_desired_hamiltonian_increase_j: self.max_increase,
            max_increase_step: self.max_increase_step,
            max_step_error_estimate_j: self.max_est,
            max_increase_beyond_estimate_j: self.max_beyond,
            max_position_error_m: self.max_p,
            initial_safety_margin_m2: self.initial_margin,
            min_safety_margin_m2: self.min_margin,
            max_bound_violation_m: self.max_violation,
            out_of_domain_steps: self.out_of_domain,
        }
    }
}

/// Runs the closed loop from `start` (the plant's state, in body velocities) to `reference`:
/// the controller measures `(q, zeta)` of the plant at every step (or stage) and the plant is
/// stepped with `plant`'s own model. Errors only for invalid settings or a start at which the
/// plant's `M` or the controller cannot be evaluated; a failure later in the run is the
/// outcome [`RegulationStatus::ControlFailed`]. `controller` is any [`RegulationLaw`].
pub fn regulate<P: HamiltonianModel, L: RegulationLaw>(
    plant: &mut Dynamics<P>,
    controller: &mut L,
    start: &VelocityState,
    reference: &Reference,
    settings: &RegulationSettings,
) -> Result<RegulationOutcome, ControlError> {
    let steps = settings.validate()?;
    let dbar = settings.obstacle_distance_m;
    let dt = settings.dt_s;
    let mut x = plant.to_momentum(start).map_err(|_| ControlError::SingularMass)?;
    let first = controller.compute(&plant.to_velocity(&x), reference, dbar)?;
    let mut rec = Recorder::new(settings, &first);
    let mut out = first;
    let mut failure = None;
    for k in 0..steps {
        let t = k as f64 * dt;
        let stepped = match settings.hold {
            ControlHold::ZeroOrderHold => {
                let u = out.u();
                let next = plant.step_momentum(&x, u, dt, settings.integrator);
                let est = if settings.estimate_step_error {
                    let half = plant.step_momentum(&x, u, 0.5 * dt, settings.integrator);
                    let two = plant.step_momentum(&half, u, 0.5 * dt, settings.integrator);
                    Some((next, two))
                } else {
                    None
                };
                Ok((next, est))
            }
            ControlHold::Continuous => continuous_step(plant, controller, &x, reference, dt, settings)
                .map(|(next, two)| (next, two.map(|t| (next, t)))),
        };
        let (next, pair) = match stepped {
            Ok(s) => s,
            Err(e) => {
                failure = Some((t, e));
                break;
            }
        };
        let est = match pair {
            Some((one, two)) => {
                let h_one = controller.lyapunov_j(&plant.to_velocity(&one), reference);
                let h_two = controller.lyapunov_j(&plant.to_velocity(&two), reference);
                match (h_one, h_two) {
                    (Ok(a), Ok(b)) => Some((a - b).abs() * 16.0 / 15.0),
                    (Err(e), _) | (_, Err(e)) => {
                        failure = Some((t + dt, e));
                        break;
                    }
                }
            }
            None => None,
        };
        x = next;
        match controller.compute(&plant.to_velocity(&x), reference, dbar) {
            Ok(o) => {
                rec.observe(&o, k + 1, est);
                out = o;
            }
            Err(e) => {
                failure = Some((t + dt, e));
                break;
            }
        }
    }
    Ok(rec.finish(failure))
}

/// One step with the control recomputed at every stage; with step doubling, also the result of
/// two half steps.
fn continuous_step<P: HamiltonianModel, L: RegulationLaw>(
    plant: &mut Dynamics<P>,
    controller: &mut L,
    x: &MomentumState,
    reference: &Reference,
    dt: f64,
    settings: &RegulationSettings,
) -> Result<(MomentumState, Option<MomentumState>), ControlError> {
    let dbar = settings.obstacle_distance_m;
    let mut failure: Option<ControlError> = None;
    let mut rate = |q: &Vector12, p: &Vector6<f64>| -> (Vector12, Vector6<f64>) {
        let xs = MomentumState { q: *q, p: *p };
        let vel = plant.to_velocity(&xs);
        match controller.compute(&vel, reference, dbar) {
            Ok(o) => plant.momentum_rate(&xs, o.u()),
            Err(e) => {
                failure.get_or_insert(e);
                (Vector12::zeros(), Vector6::zeros())
            }
        }
    };
    let mut step = |x: &MomentumState, h: f64| -> MomentumState {
        let (q, p) = match settings.integrator {
            Integrator::Rk4 => rk4(&x.q, &x.p, h, &mut rate),
            Integrator::LieRk4 => rkmk4(&x.q, &x.p, h, &mut rate),
        };
        MomentumState { q, p }
    };
    let next = step(x, dt);
    let two = if settings.estimate_step_error {
        let half = step(x, 0.5 * dt);
        Some(step(&half, 0.5 * dt))
    } else {
        None
    };
    match failure {
        Some(e) => Err(e),
        None => Ok((next, two)),
    }
}

/// The distribution of the random regulation problems: start positions and reference
/// positions uniform in a ball, uniform (Haar) start and reference orientations (or, with
/// `max_tilt_rad < pi`, a uniform heading composed with a rotation of at most `max_tilt_rad`
/// about a uniform axis, the orientations a learned model was trained on), and body
/// velocities uniform in balls.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialDistribution {
    /// Radius of the ball of start and reference positions (m).
    pub max_position_m: f64,
    /// Radius of the ball of start linear velocities (m/s).
    pub max_speed_m_s: f64,
    /// Radius of the ball of start angular velocities (rad/s).
    pub max_rate_rad_s: f64,
    /// Largest rotation away from a level pose of the start and reference orientations (rad);
    /// `pi` or more draws them uniformly from SO(3).
    pub max_tilt_rad: f64,
    /// With `max_tilt_rad < pi`: the largest difference between the reference's heading and the
    /// start's (rad), drawn uniformly in `[-max_heading_change_rad, max_heading_change_rad]`;
    /// `pi` or more draws the two headings independently and uniformly.
    pub max_heading_change_rad: f64,
}

impl TrialDistribution {
    /// The issue's: positions within 2 m, velocities up to 1 m/s and 2 rad/s, any orientation.
    pub fn paper_hexarotor() -> Self {
        Self {
            max_position_m: 2.0,
            max_speed_m_s: 1.0,
            max_rate_rad_s: 2.0,
            max_tilt_rad: std::f64::consts::PI,
            max_heading_change_rad: std::f64::consts::PI,
        }
    }

    /// The quadrotor trials of `docs/quadrotor.md`: start and reference positions within
    /// 1 m (so `|p - p*| <= 2 m`), start velocities up to 0.5 m/s and 1 rad/s, start tilts up
    /// to 20 degrees, and a reference heading within 45 degrees of the start's (the law uses
    /// only the reference's heading; its tilt is drawn as the start's but ignored).
    pub fn quadrotor() -> Self {
        Self {
            max_position_m: 1.0,
            max_speed_m_s: 0.5,
            max_rate_rad_s: 1.0,
            max_tilt_rad: 20f64.to_radians(),
            max_heading_change_rad: 45f64.to_radians(),
        }
    }

    /// An orientation and its heading draw; with `base_yaw`, the heading is `base_yaw` plus at
    /// most `max_heading_change_rad` (the same random numbers are drawn either way).
    fn orientation(&self, rng: &mut ChaCha8Rng, base_yaw: Option<f64>) -> (nalgebra::Matrix3<f64>, f64) {
        if self.max_tilt_rad >= std::f64::consts::PI {
            return (random_rotation(rng), 0.0);
        }
        let axis = loop {
            let v = in_ball(rng, 1.0);
            if v.norm() > 1e-6 {
                break v.normalize();
            }
        };
        let tilt = hamnav_lie::so3_exp(&(axis * (rng.random::<f64>() * self.max_tilt_rad)));
        let unit = rng.random::<f64>() * 2.0 - 1.0;
        let yaw = match base_yaw {
            Some(base) if self.max_heading_change_rad < std::f64::consts::PI => {
                base + unit * self.max_heading_change_rad
            }
            _ => unit * std::f64::consts::PI,
        };
        (hamnav_lie::so3_exp(&(Vector3::z() * yaw)) * tilt, yaw)
    }

    /// Trial `index` of the stream seeded by `seed`; it depends only on `(seed, index)`.
    pub fn sample(&self, seed: u64, index: u64) -> Trial {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index);
        let position = in_ball(&mut rng, self.max_position_m);
        let (rotation, yaw) = self.orientation(&mut rng, None);
        let v = in_ball(&mut rng, self.max_speed_m_s);
        let w = in_ball(&mut rng, self.max_rate_rad_s);
        let ref_position = in_ball(&mut rng, self.max_position_m);
        let (ref_rotation, _) = self.orientation(&mut rng, Some(yaw));
        let start = VelocityState::from_pose(&position, &rotation, &v, &w);
        // random_rotation returns an exact rotation (to rounding), within tolerance.
        let reference = match Reference::new(ref_position, ref_rotation) {
            Ok(r) => r,
            Err(e) => unreachable!("a random rotation is a rotation: {e}"),
        };
        Trial { index, start, reference }
    }
}

impl Default for TrialDistribution {
    fn default() -> Self {
        Self::paper_hexarotor()
    }
}

fn in_ball(rng: &mut ChaCha8Rng, radius: f64) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random::<f64>() * 2.0 - 1.0,
            rng.random::<f64>() * 2.0 - 1.0,
            rng.random::<f64>() * 2.0 - 1.0,
        );
        if v.norm_squared() <= 1.0 {
            return v * radius;
        }
    }
}

/// One random regulation problem.
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// Its index in the stream.
    pub index: u64,
    /// The plant's start state.
    pub start: VelocityState,
    /// The reference pose.
    pub reference: Reference,
}

/// Runs trials `0..count` of `distribution` seeded by `seed`: the plant `plant_model` stepped
/// under a controller on `controller_model` with `config`. Trials run on `threads` worker
/// threads (1 for the calling thread only); the result, in trial order, does not depend on
/// `threads`.
pub fn run_trials<P: HamiltonianModel, M: HamiltonianModel>(
    plant_model: &P,
    controller_model: &M,
    config: &ControlConfig,
    distribution: &TrialDistribution,
    seed: u64,
    count: u64,
    settings: &RegulationSettings,
    threads: usize,
) -> Result<Vec<(Trial, RegulationOutcome)>, ControlError> {
    let never = AtomicBool::new(false);
    let make = || Controller::new(controller_model, config.clone());
    // Never stopped, so always `Some`.
    Ok(run_law_trials(plant_model, &make, distribution, seed, count, settings, threads, &never, &|| {})?
        .unwrap_or_default())
}

/// The trial harness for any [`RegulationLaw`]: trials `0..count` of `distribution` seeded by
/// `seed`, the plant `plant_model` stepped under a law made by `make_law` (once per trial, on
/// the worker that runs it; and once up front, so that a model the law cannot use fails
/// early), on `threads` worker threads (1 for the calling thread only). `stop` is checked
/// before each trial (for Ctrl-C): `Ok(None)` once it is set. `on_trial_done` is called after
/// each trial finishes (from the worker that ran it, in any order; e.g. to advance a progress
/// bar). The result, in trial order, depends on neither `threads` nor `on_trial_done`.
pub fn run_law_trials<P, L, F>(
    plant_model: &P,
    make_law: &F,
    distribution: &TrialDistribution,
    seed: u64,
    count: u64,
    settings: &RegulationSettings,
    threads: usize,
    stop: &AtomicBool,
    on_trial_done: &(dyn Fn() + Sync),
) -> Result<Option<Vec<(Trial, RegulationOutcome)>>, ControlError>
where
    P: HamiltonianModel,
    L: RegulationLaw,
    F: Fn() -> Result<L, ControlError> + Sync,
{
    settings.validate()?;
    // Fail early (and only once) on a model the controller cannot use.
    make_law()?;
    let run_one = |index: u64| -> Result<Option<(Trial, RegulationOutcome)>, ControlError> {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let trial = distribution.sample(seed, index);
        let mut plant = Dynamics::new(plant_model);
        let mut controller = make_law()?;
        let outcome = regulate(&mut plant, &mut controller, &trial.start, &trial.reference, settings)?;
        on_trial_done();
        Ok(Some((trial, outcome)))
    };
    let pool =
        if threads > 1 { rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok() } else { None };
    let results: Vec<Option<_>> = match pool {
        Some(pool) => pool.install(|| (0..count).into_par_iter().map(run_one).collect::<Result<_, _>>())?,
        None => (0..count).map(run_one).collect::<Result<_, _>>()?,
    };
    Ok(results.into_iter().collect())
}
