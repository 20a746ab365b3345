//! Disturbances and errors beyond the paper, whose guarantee (Theorem 1) assumes an exact
//! model, the exact state and no external force. Each is seeded, set in the scenario's
//! `[disturbance]` section and off by default:
//!
//! - **wind** (`[disturbance.wind]`): a world-frame force on the plant, `f_w = f_0 + g(t)`: a
//!   constant `force_n` plus gusts `g`, each axis a Dryden-like first-order filtered white noise
//!   (the Dryden spectrum's `1 / (1 + (L/V) s)` shape, time constant `tau = L / V`) of stationary
//!   standard deviation `gust_std_n`, stepped exactly at the physics rate:
//!   `g_{k+1} = a g_k + sqrt(1 - a^2) sigma n_k`, `a = exp(-dt / tau)`, `n_k ~ N(0, 1)`;
//!   the plant gets `u + [R^T f_w, 0]` (eq. Ham_sys_pf_nlin with the body-frame wrench);
//!   with `max_force_n` the force is scaled down to at most that norm (a bounded disturbance,
//!   what the robust margin of `[safety] margin` is designed for);
//! - **state-estimate noise** (`[disturbance.state_noise]`): the controller and the safety
//!   method see `p + n_p`, `R exp(n_R^)`, `v + n_v`, `w + n_w` (white Gaussian, drawn each
//!   control step); the plant, the LiDAR, the safety check and the logged trajectory keep the
//!   truth;
//! - **payload** (`[disturbance.payload]`): from `time_s` on, the plant's mass and inertia grow
//!   by `mass_kg` and `inertia_kg_m2` (the controller's model does not know it).
//!
//! Under any of them `Delta E >= 0` no longer implies safety: the loop still checks
//! `d(p, O) > r` on the truth at every physics step and records what happens.

use anyhow::{Result, bail};
use hamnav_hamiltonian::{RigidBody, VelocityState};
use hamnav_lie::so3_exp;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `[disturbance]`: the seed and the disturbances (each absent: off).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceConfig {
    /// Seed of the gusts and of the state noise (each its own stream).
    pub seed: u64,
    /// Wind on the plant.
    pub wind: Option<WindConfig>,
    /// Noise on the state the controller and the safety method see.
    pub state_noise: Option<StateNoiseConfig>,
    /// A payload changing the plant's mass and inertia.
    pub payload: Option<PayloadConfig>,
}

/// `[disturbance.wind]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// The constant part, world frame, N.
    pub force_n: [f64; 3],
    /// Stationary standard deviation of each axis of the gust force, N.
    pub gust_std_n: f64,
    /// The gusts' time constant `L / V` (turbulence length over airspeed), s.
    pub gust_time_constant_s: f64,
    /// When set, the force (constant part plus gusts) is scaled down to at most this norm, N:
    /// a wind that respects the design bound of `[safety] margin = { robust = ... }`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_force_n: Option<f64>,
}

impl Default for WindConfig {
    fn default() -> Self {
        Self { force_n: [0.0; 3], gust_std_n: 0.0, gust_time_constant_s: 1.0, max_force_n: None }
    }
}

/// `[disturbance.state_noise]`: standard deviations of white Gaussian noise per axis.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateNoiseConfig {
    /// Position, m.
    pub position_std_m: f64,
    /// Attitude (a rotation vector applied in the body frame), rad.
    pub attitude_std_rad: f64,
    /// Body-frame linear velocity, m/s.
    pub velocity_std_m_s: f64,
    /// Body-frame angular velocity, rad/s.
    pub angular_velocity_std_rad_s: f64,
}

/// `[disturbance.payload]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PayloadConfig {
    /// When the payload is attached (0: from the start), s.
    pub time_s: f64,
    /// Added mass, kg (negative: a payload dropped).
    pub mass_kg: f64,
    /// Added inertia about the centre of mass, diagonal in the body frame, kg m^2.
    pub inertia_kg_m2: [f64; 3],
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        bail!("`{field}` = {v}: must be finite and >= 0");
    }
    Ok(())
}

impl DisturbanceConfig {
    /// Whether any disturbance is on.
    pub fn any(&self) -> bool {
        self.wind.is_some() || self.state_noise.is_some() || self.payload.is_some()
    }

    /// Checks every field; errors name the field and the value. `mass_kg` is checked against
    /// the robot when the disturbances are set up for a run.
    pub fn validate(&self) -> Result<()> {
        if let Some(w) = &self.wind {
            if let Some(x) = w.force_n.iter().find(|x| !x.is_finite()) {
                bail!("`disturbance.wind.force_n` = {:?}: every entry must be finite (found {x})", w.force_n);
            }
            non_negative("disturbance.wind.gust_std_n", w.gust_std_n)?;
            let tau = w.gust_time_constant_s;
            if !(tau.is_finite() && tau > 0.0) {
                bail!("`disturbance.wind.gust_time_constant_s` = {tau}: must be finite and > 0");
            }
            if let Some(m) = w.max_force_n {
                non_negative("disturbance.wind.max_force_n", m)?;
            }
        }
        if let Some(n) = &self.state_noise {
            non_negative("disturbance.state_noise.position_std_m", n.position_std_m)?;
            non_negative("disturbance.state_noise.attitude_std_rad", n.attitude_std_rad)?;
            non_negative("disturbance.state_noise.velocity_std_m_s", n.velocity_std_m_s)?;
            non_negative("disturbance.state_noise.angular_velocity_std_rad_s", n.angular_velocity_std_rad_s)?;
        }
        if let Some(p) = &self.payload {
            non_negative("disturbance.payload.time_s", p.time_s)?;
            if !p.mass_kg.is_finite() {
                bail!("`disturbance.payload.mass_kg` = {}: must be finite", p.mass_kg);
            }
            if let Some(x) = p.inertia_kg_m2.iter().find(|x| !x.is_finite()) {
                bail!(
                    "`disturbance.payload.inertia_kg_m2` = {:?}: every entry must be finite (found {x})",
                    p.inertia_kg_m2
                );
            }
        }
        Ok(())
    }
}

/// A standard normal sample (Box-Muller).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    // 1 - u is in (0, 1], so the log is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn normal3(rng: &mut ChaCha8Rng, std: f64) -> Vector3<f64> {
    Vector3::new(standard_normal(rng), standard_normal(rng), standard_normal(rng)) * std
}

/// The wind force: its constant part and the gust filter's state.
pub(crate) struct Wind {
    force_n: Vector3<f64>,
    gust_n: Vector3<f64>,
    std_n: f64,
    a: f64,
    max_n: Option<f64>,
    rng: ChaCha8Rng,
}

impl Wind {
    /// The wind of `config` stepped every `dt_s`, its gusts started from their stationary
    /// distribution.
    pub(crate) fn new(config: &WindConfig, seed: u64, dt_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        let gust_n = normal3(&mut rng, config.gust_std_n);
        Self {
            force_n: Vector3::from(config.force_n),
            gust_n,
            std_n: config.gust_std_n,
            a: (-dt_s / config.gust_time_constant_s).exp(),
            max_n: config.max_force_n,
            rng,
        }
    }

    /// The world-frame force now, N.
    pub(crate) fn force_n(&self) -> Vector3<f64> {
        let f = self.force_n + self.gust_n;
        match self.max_n {
            Some(max) if f.norm() > max => f * (max / f.norm()),
            _ => f,
        }
    }

    /// Advances the gusts by one step.
    pub(crate) fn step(&mut self) {
        if self.std_n > 0.0 {
            let b = (1.0 - self.a * self.a).sqrt() * self.std_n;
            self.gust_n = self.gust_n * self.a + normal3(&mut self.rng, b);
        }
    }
}

/// The disturbances of a run, and their record.
pub(crate) struct Disturbances {
    wind: Option<Wind>,
    noise: Option<(StateNoiseConfig, ChaCha8Rng)>,
    payload: Option<(f64, RigidBody)>,
    summary: DisturbanceSummary,
}

/// What the disturbances did over a run (`summary.json`'s `disturbance`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DisturbanceSummary {
    /// Whether any disturbance was on.
    pub any: bool,
    /// The scenario's `[disturbance]` section.
    pub config: DisturbanceConfig,
    /// The largest wind force magnitude applied, N.
    pub max_wind_force_n: f64,
    /// The largest position error of the state the controller saw, m.
    pub max_position_error_m: f64,
    /// When the payload was attached (null: never), s.
    pub payload_attached_s: Option<f64>,
}

impl Disturbances {
    /// The disturbances of `config` for a plant `body` stepped every `physics_dt_s`.
    pub(crate) fn new(config: &DisturbanceConfig, body: &RigidBody, physics_dt_s: f64) -> Result<Self> {
        config.validate()?;
        let wind = config.wind.as_ref().map(|w| Wind::new(w, config.seed, physics_dt_s));
        let noise = config.state_noise.as_ref().map(|n| {
            let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
            rng.set_stream(2);
            (n.clone(), rng)
        });
        let payload = match &config.payload {
            None => None,
            Some(p) => {
                let m = body.mass_kg() + p.mass_kg;
                let j = body.inertia_kg_m2() + Matrix3::from_diagonal(&Vector3::from(p.inertia_kg_m2));
                let loaded = RigidBody::new(m, j, body.gravity_m_s2()).map_err(|e| {
                    anyhow::anyhow!(
                        "`disturbance.payload` (mass_kg = {}, inertia_kg_m2 = {:?}): the loaded robot (mass {m} kg) \
                         is not a valid rigid body: {e}",
                        p.mass_kg,
                        p.inertia_kg_m2
                    )
                })?;
                Some((p.time_s, loaded))
            }
        };
        let summary = DisturbanceSummary { any: config.any(), config: config.clone(), ..Default::default() };
        Ok(Self { wind, noise, payload, summary })
    }

    /// Whether the plant's input changes within a control period (wind).
    pub(crate) fn has_wind(&self) -> bool {
        self.wind.is_some()
    }

    /// The loaded plant, once, at the first physics step at or after the payload's time.
    pub(crate) fn payload_due(&mut self, t_s: f64) -> Option<RigidBody> {
        let due = self.payload.as_ref().is_some_and(|(at, _)| t_s >= *at);
        if !due {
            return None;
        }
        self.summary.payload_attached_s = Some(t_s);
        self.payload.take().map(|(_, body)| body)
    }

    /// Adds the wind's body-frame force to `wrench` for rotation `world_from_body` and advances
    /// the gusts.
    pub(crate) fn add_wind(&mut self, world_from_body: &Matrix3<f64>, wrench: &mut [f64]) {
        let Some(w) = self.wind.as_mut() else { return };
        let f = w.force_n();
        self.summary.max_wind_force_n = self.summary.max_wind_force_n.max(f.norm());
        let body = world_from_body.transpose() * f;
        for k in 0..3 {
            wrench[k] += body[k];
        }
        w.step();
    }

    /// The state the navigator sees for the true state `x`.
    pub(crate) fn estimate(&mut self, x: &VelocityState) -> VelocityState {
        let Some((n, rng)) = self.noise.as_mut() else { return *x };
        let p = x.position() + normal3(rng, n.position_std_m);
        let r = x.rotation() * so3_exp(&normal3(rng, n.attitude_std_rad));
        let v = x.zeta.fixed_rows::<3>(0) + normal3(rng, n.velocity_std_m_s);
        let w = x.zeta.fixed_rows::<3>(3) + normal3(rng, n.angular_velocity_std_rad_s);
        self.summary.max_position_error_m = self.summary.max_position_error_m.max((p - x.position()).norm());
        VelocityState::from_pose(&p, &r, &v, &w)
    }

    /// The record of the run.
    pub(crate) fn summary(&self) -> DisturbanceSummary {
        self.summary.clone()
    }
}
