//! The data generation of `hamnav generate-data` (and Python's `generate_data`): simulated PID flights, the train/test datasets
//! (paper section 3.2: "we mimic manual flights ... using a PID controller and drive the
//! hexarotor from a random initial pose near the origin to a desired pose, generating 18
//! one-second trajectories ... N = 5 and D = 432").
//!
//! Every flight is flown with a zero-order hold (controller at 24 Hz, state sampled at
//! 120 Hz, physics at a multiple of that) for `train + test` holds; each hold is one window
//! `{t_0:N, q_0:N, zeta_0:N, u}` of the dataset of section 2, shifted to start at position
//! 0. The first holds of a flight go to the training file, the rest (a contiguous held-out
//! tail) to the test file. Output depends only on the configuration and the seed.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{Dataset, DatasetMeta, Integrator, VelocityState, Window};
use hamnav_lie::{Pose, so3_exp};
use hamnav_sim::{
    GeometricController, GeometricGains, HoldSchedule, Multirotor, PidController, PidGains, Simulator,
    fly_holds,
};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use serde::{Deserialize, Serialize};

/// The default configuration file, looked up in the working directory and its parents.
pub const DEFAULT_CONFIG: &str = "configs/generate-data.toml";

/// The most windows one generation may hold (both splits).
const MAX_WINDOWS: f64 = 1e7;

/// Ranges of the initial states.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialRanges {
    /// Position uniform in `[-h, h]` per axis (m).
    pub position_half_extent_m: [f64; 3],
    /// Orientation: a rotation about a uniform random axis by an angle uniform in
    /// `[0, max_angle_deg]`, applied after a heading (yaw about the world `e3`) uniform in
    /// `[-yaw_half_range_deg, yaw_half_range_deg]`.
    pub max_angle_deg: f64,
    /// Half range of the initial heading (degrees); 180 covers every heading, as a
    /// navigating robot will fly them all.
    #[serde(default)]
    pub yaw_half_range_deg: f64,
    /// Body linear velocity uniform in `[-h, h]` per axis (m/s).
    pub linear_velocity_half_extent_m_s: [f64; 3],
    /// Body angular velocity uniform in `[-h, h]` per axis (rad/s).
    pub angular_velocity_half_extent_rad_s: [f64; 3],
}

/// Ranges of the desired poses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetRanges {
    /// Position uniform in `[-h, h]` per axis (m).
    pub position_half_extent_m: [f64; 3],
    /// Orientation as for [`InitialRanges::max_angle_deg`], after a heading that differs from
    /// the initial heading by an angle uniform in `[-max_yaw_change_deg, max_yaw_change_deg]`.
    pub max_angle_deg: f64,
    /// Largest change of heading between the initial and the desired pose (degrees).
    #[serde(default)]
    pub max_yaw_change_deg: f64,
}

/// The controller that flies the data.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// The PID pose controller (`[pid]`): a body wrench, for a fully-actuated robot (`B = I`).
    #[default]
    Pid,
    /// The geometric controller of Lee, Leok and McClamroch (`[geometric]`): rotor thrusts,
    /// for a quadrotor (4 rotors along body z, `B` its 6 x 4 rotor map).
    Geometric,
}

/// The `generate-data` configuration (`configs/generate-data.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateConfig {
    /// Output files are `<name>-train.mcap` and `<name>-test.mcap`.
    pub name: String,
    /// The random seed.
    pub seed: u64,
    /// The robot URDF, relative to the configuration file.
    pub robot: PathBuf,
    /// Number of flights.
    pub flights: u32,
    /// Controller rate (Hz); the control is held between updates.
    pub control_rate_hz: f64,
    /// State sample rate (Hz), a whole multiple `N` of the controller rate.
    pub sample_rate_hz: f64,
    /// Physics steps per sample interval.
    pub physics_steps_per_sample: u32,
    /// The integrator of the true dynamics.
    pub integrator: Integrator,
    /// Training windows (holds) per flight.
    pub train_windows_per_flight: u32,
    /// Held-out test windows per flight, following the training ones.
    pub test_windows_per_flight: u32,
    /// Initial states.
    pub initial: InitialRanges,
    /// Desired poses.
    pub target: TargetRanges,
    /// The controller flying the data.
    #[serde(default)]
    pub controller: ControllerKind,
    /// PID gains and limits (with `controller = "pid"`).
    #[serde(default)]
    pub pid: PidGains,
    /// Geometric-controller gains and thrust limits (with `controller = "geometric"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geometric: Option<GeometricGains>,
}

impl GenerateConfig {
    /// Parses a configuration; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self> {
        let config: Self =
            toml::from_str(text).with_context(|| format!("{}: invalid configuration", file.display()))?;
        config.validate().with_context(|| format!("{}: invalid configuration", file.display()))?;
        Ok(config)
    }

    /// Reads a configuration file.
    pub fn from_file(file: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        Self::from_toml_str(&text, file)
    }

    /// Checks every field; errors name the field and value.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            bail!("name = {:?}: must be a non-empty file name without separators", self.name);
        }
        if self.flights == 0 {
            bail!("flights = 0: must be at least 1");
        }
        if self.train_windows_per_flight == 0 {
            bail!("train_windows_per_flight = 0: must be at least 1");
        }
        if self.test_windows_per_flight == 0 {
            bail!("test_windows_per_flight = 0: must be at least 1");
        }
        // Every window is kept in memory until both splits are written.
        let windows = f64::from(self.flights)
            * (f64::from(self.train_windows_per_flight) + f64::from(self.test_windows_per_flight));
        if windows > MAX_WINDOWS {
            bail!(
                "flights x (train_windows_per_flight + test_windows_per_flight) = {} x ({} + {}) = {windows:.3e} \
                 windows: at most {MAX_WINDOWS:.0e}",
                self.flights,
                self.train_windows_per_flight,
                self.test_windows_per_flight
            );
        }
        self.schedule()?;
        let half = |field: &str, v: &[f64; 3]| -> Result<()> {
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                bail!("{field} = {v:?}: every entry must be finite and not negative (found {x})");
            }
            Ok(())
        };
        let angle = |field: &str, a: f64| -> Result<()> {
            if !(a.is_finite() && (0.0..=180.0).contains(&a)) {
                bail!("{field} = {a}: must be within [0, 180] degrees");
            }
            Ok(())
        };
        half("initial.position_half_extent_m", &self.initial.position_half_extent_m)?;
        angle("initial.max_angle_deg", self.initial.max_angle_deg)?;
        half("initial.linear_velocity_half_extent_m_s", &self.initial.linear_velocity_half_extent_m_s)?;
        half("initial.angular_velocity_half_extent_rad_s", &self.initial.angular_velocity_half_extent_rad_s)?;
        half("target.position_half_extent_m", &self.target.position_half_extent_m)?;
        angle("target.max_angle_deg", self.target.max_angle_deg)?;
        self.pid.validate().context("[pid]")?;
        match (self.controller, &self.geometric) {
            (ControllerKind::Geometric, None) => {
                bail!("controller = \"geometric\" needs a [geometric] table")
            }
            (_, Some(g)) => g.validate().context("[geometric]")?,
            _ => {}
        }
        Ok(())
    }

    /// The zero-order-hold schedule.
    pub fn schedule(&self) -> Result<HoldSchedule> {
        Ok(HoldSchedule::from_rates(
            self.control_rate_hz,
            self.sample_rate_hz,
            self.physics_steps_per_sample,
        )?)
    }
}

/// The two splits produced by [`generate`].
#[derive(Clone, Debug, PartialEq)]
pub struct Generated {
    /// The first `train_windows_per_flight` windows of every flight.
    pub train: Dataset,
    /// The held-out tails.
    pub test: Dataset,
}

fn uniform_box<R: Rng>(rng: &mut R, half: &[f64; 3]) -> Vector3<f64> {
    Vector3::from_fn(|i, _| (2.0 * rng.random::<f64>() - 1.0) * half[i])
}

/// A rotation about a uniformly random axis by an angle uniform in `[0, max_angle_rad]`.
fn random_tilt<R: Rng>(rng: &mut R, max_angle_rad: f64) -> Matrix3<f64> {
    let z = 2.0 * rng.random::<f64>() - 1.0;
    let phi = std::f64::consts::TAU * rng.random::<f64>();
    let s = (1.0 - z * z).max(0.0).sqrt();
    let axis = Vector3::new(s * phi.cos(), s * phi.sin(), z);
    let angle = rng.random::<f64>() * max_angle_rad;
    so3_exp(&(axis * angle))
}

/// One flight's initial state and target, drawn from the flight's own random stream (so a
/// flight does not change when the number of flights does).
pub fn flight_setup(config: &GenerateConfig, flight: u32) -> (VelocityState, Pose) {
    let mut rng = ChaCha12Rng::seed_from_u64(config.seed);
    rng.set_stream(u64::from(flight));
    let p0 = uniform_box(&mut rng, &config.initial.position_half_extent_m);
    let r0 = random_tilt(&mut rng, config.initial.max_angle_deg.to_radians());
    let v0 = uniform_box(&mut rng, &config.initial.linear_velocity_half_extent_m_s);
    let w0 = uniform_box(&mut rng, &config.initial.angular_velocity_half_extent_rad_s);
    let pd = uniform_box(&mut rng, &config.target.position_half_extent_m);
    let rd = random_tilt(&mut rng, config.target.max_angle_deg.to_radians());
    // Headings are drawn last so that the draws above do not depend on them.
    let yaw0 = (2.0 * rng.random::<f64>() - 1.0) * config.initial.yaw_half_range_deg.to_radians();
    let yaw_d = yaw0 + (2.0 * rng.random::<f64>() - 1.0) * config.target.max_yaw_change_deg.to_radians();
    let heading = |yaw: f64| so3_exp(&(Vector3::z() * yaw));
    let r0 = heading(yaw0) * r0;
    let rd = heading(yaw_d) * rd;
    (VelocityState::from_pose(&p0, &r0, &v0, &w0), Pose::new(rd, pd))
}

/// Flies every flight and cuts it into train and test windows. `on_flight` is called after
/// each flight (for progress reporting).
pub fn generate(
    config: &GenerateConfig,
    robot: &Multirotor,
    on_flight: impl FnMut(u32),
) -> Result<Generated> {
    Ok(generate_until(config, robot, &AtomicBool::new(false), on_flight)?
        .unwrap_or_else(|| unreachable!("generate-data was not stopped")))
}

/// [`generate`] that stops once `stop` is set (checked before every flight): `None` then.
pub fn generate_until(
    config: &GenerateConfig,
    robot: &Multirotor,
    stop: &AtomicBool,
    mut on_flight: impl FnMut(u32),
) -> Result<Option<Generated>> {
    config.validate()?;
    let schedule = config.schedule()?;
    let sim_config = schedule.simulator_config(config.integrator);
    let holds = (config.train_windows_per_flight + config.test_windows_per_flight) as usize;
    let n_train = config.train_windows_per_flight as usize;
    let hold_s = schedule.hold_s();
    let mut train = Vec::with_capacity(config.flights as usize * n_train);
    let mut test = Vec::with_capacity(config.flights as usize * (holds - n_train));
    let (x0, _) = flight_setup(config, 0);
    let mut sim = Simulator::new(robot.rigid_body().clone(), &sim_config, &x0)?;
    let mut pid = PidController::new(config.pid.clone(), robot.rigid_body())?;
    let mut geometric = match (config.controller, &config.geometric) {
        (ControllerKind::Geometric, Some(g)) => Some(
            GeometricController::new(g.clone(), robot.rigid_body())
                .context("[geometric]: the robot cannot be flown by the geometric controller")?,
        ),
        _ => None,
    };
    if geometric.is_none() && robot.input_dim() != 6 {
        bail!(
            "controller = \"pid\" flies a body wrench (6 inputs), but the robot {} has {} inputs (rotor thrusts): \
             use controller = \"geometric\" (e.g. configs/generate-data-quadrotor.toml)",
            config.robot.display(),
            robot.input_dim()
        );
    }
    for flight in 0..config.flights {
        if stop.load(Ordering::SeqCst) {
            return Ok(None);
        }
        let (x0, target) = flight_setup(config, flight);
        sim.reset(&x0)?;
        let (t_s, states, controls): (Vec<f64>, Vec<VelocityState>, Vec<Vec<f64>>) = match geometric.as_mut()
        {
            None => {
                pid.reset();
                pid.set_target(&target)?;
                let recorded = fly_holds(&mut sim, &schedule, holds, |x| pid.update(x, hold_s))?;
                let controls = recorded.controls.iter().map(|u| u.as_slice().to_vec()).collect();
                (recorded.t_s, recorded.states, controls)
            }
            Some(ctrl) => {
                ctrl.set_target(&target)?;
                // The same zero-order hold as `fly_holds`, with the rotor thrusts as the input.
                let n = schedule.samples_per_hold() as usize;
                let (mut t_s, mut states, mut controls) =
                    (vec![sim.time_s()], vec![*sim.state()], Vec::new());
                for _ in 0..holds {
                    let u = ctrl.update(sim.state());
                    sim.set_input(u.as_slice())?;
                    controls.push(u.as_slice().to_vec());
                    for _ in 0..n {
                        sim.step_n(u64::from(schedule.physics_steps_per_sample()));
                        t_s.push(sim.time_s());
                        states.push(*sim.state());
                    }
                }
                (t_s, states, controls)
            }
        };
        let n = schedule.samples_per_hold() as usize;
        for (k, u) in controls.into_iter().enumerate() {
            let range = k * n..=(k + 1) * n;
            let q: Vec<_> = states[range.clone()].iter().map(|s| s.q).collect();
            let window = Window::from_world_samples(
                flight,
                k as u32,
                t_s[range.clone()].to_vec(),
                &q,
                states[range].iter().map(|s| s.zeta).collect(),
                u,
            );
            if k < n_train { train.push(window) } else { test.push(window) }
        }
        on_flight(flight);
    }
    Ok(Some(Generated { train: Dataset { windows: train }, test: Dataset { windows: test } }))
}

/// The metadata of one split.
pub fn metadata(config: &GenerateConfig, robot: &Multirotor, split: &str) -> Result<DatasetMeta> {
    let schedule = config.schedule()?;
    let mut extra = std::collections::BTreeMap::new();
    let j = robot.inertia_kg_m2();
    extra.insert("robot_file".to_string(), config.robot.display().to_string());
    extra.insert("mass_kg".to_string(), format!("{}", robot.mass_kg()));
    extra.insert(
        "inertia_kg_m2".to_string(),
        format!(
            "[{}]",
            j.transpose().as_slice().iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(", ")
        ),
    );
    extra.insert("collision_radius_m".to_string(), format!("{}", robot.collision_radius_m()));
    extra.insert("control_rate_hz".to_string(), format!("{}", schedule.control_rate_hz()));
    extra.insert("sample_rate_hz".to_string(), format!("{}", schedule.sample_rate_hz()));
    extra.insert("physics_rate_hz".to_string(), format!("{}", schedule.physics_rate_hz()));
    let input = match config.controller {
        ControllerKind::Pid => "body wrench [f_x, f_y, f_z, tau_x, tau_y, tau_z] (N, N m)".to_string(),
        ControllerKind::Geometric => {
            format!("rotor thrusts [T_0 .. T_{}] (N)", robot.input_dim().saturating_sub(1))
        }
    };
    extra.insert("input".to_string(), input);
    let b = robot.input_matrix();
    extra.insert(
        "input_matrix".to_string(),
        format!(
            "[{}]",
            (0..6)
                .map(|i| format!(
                    "[{}]",
                    (0..b.ncols()).map(|j| format!("{}", b[(i, j)])).collect::<Vec<_>>().join(", ")
                ))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    Ok(DatasetMeta {
        robot: robot.name().to_string(),
        split: split.to_string(),
        source: format!("hamnav generate-data {}", env!("CARGO_PKG_VERSION")),
        seed: Some(config.seed),
        config: toml::to_string(config).context("cannot serialize the configuration")?,
        extra,
    })
}
