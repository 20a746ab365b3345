//! The scenario configuration of `hamnav navigate` (`configs/navigate-*.toml`): the robot, the
//! world, start and goal, the loop rates, the LiDAR, the governor, the map and planner, the
//! safety margin's distance source, the run limits, the actuators (`[actuation]`) and the
//! disturbances (`[disturbance]`). Every field is checked and an error names
//! the file, the field and the value.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hamnav_governor::{Aabb, GovernorConfig, MapConfig, MapTuning, PlannerConfig, SensorResolution};
use hamnav_sim::{LidarConfig, WorldConfig};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::actuation::ActuationConfig;
use super::disturbance::DisturbanceConfig;
use super::method::{CarrotConfig, CbfConfig};
use super::sensing::DistanceSource;

/// Where the robot starts: at rest (or with the given world-frame velocity), level, facing
/// `yaw_rad`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartConfig {
    /// Position, metres (the path's `r(0) = p(t0) = g0` of Theorem 1).
    pub position_m: [f64; 3],
    /// Heading about the world z axis, radians.
    #[serde(default)]
    pub yaw_rad: f64,
    /// Initial world-frame linear velocity, m/s.
    #[serde(default)]
    pub velocity_m_s: [f64; 3],
    /// Radius of the ball around the start assumed free of obstacles, metres [default 1.0]: the
    /// start premise of the `known_free` distance (`[safety] distance`), under which the map
    /// counts the ball as observed free before the first scan (the space right above and below
    /// a LiDAR is never in its field of view). The premise monitors check it with the true
    /// world; 0 assumes nothing.
    #[serde(default = "default_free_radius_m")]
    pub free_radius_m: f64,
}

fn default_free_radius_m() -> f64 {
    1.0
}

/// The goal `r(1)` and when it counts as reached.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalConfig {
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Reached when `|p - goal|` is at most this (and the speed is low), metres.
    #[serde(default = "default_position_tolerance")]
    pub position_tolerance_m: f64,
    /// ... and the speed `|v|` is at most this, m/s.
    #[serde(default = "default_velocity_tolerance")]
    pub velocity_tolerance_m_s: f64,
}

fn default_position_tolerance() -> f64 {
    0.1
}
fn default_velocity_tolerance() -> f64 {
    0.05
}

/// Loop rates. The LiDAR and map run at `lidar.rate_hz`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RatesConfig {
    /// True dynamics (the simulator), Hz: a whole multiple of `control_hz`.
    pub physics_hz: f64,
    /// Controller, governor and lifting (zero-order hold between updates), Hz: a whole multiple
    /// of the LiDAR rate.
    pub control_hz: f64,
    /// A* replanning from the governor's position, Hz (also replanned after a scan that blocks
    /// the current path).
    pub planning_hz: f64,
}

impl Default for RatesConfig {
    fn default() -> Self {
        Self { physics_hz: 480.0, control_hz: 120.0, planning_hz: 1.0 }
    }
}

/// The dynamic safety margin `Delta E = dbar^2(g, O) - 2 H_d / k_p` (eq. pbf) as the loop
/// evaluates it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// The truncation `beta` of eq. (dyO), metres [default: the LiDAR range].
    pub beta_m: Option<f64>,
    /// The distance source.
    pub distance: DistanceSource,
    /// The largest surface incidence angle assumed by the conservative distance bound
    /// (`SensorResolution::max_incidence_rad`), radians.
    pub max_incidence_rad: f64,
    /// Extra margin subtracted from `dbar` for range noise, metres [default: 3 x the LiDAR's
    /// range noise standard deviation].
    pub range_noise_margin_m: Option<f64>,
    /// A governor move is applied only if the margin at the moved reference, for the current
    /// state, is at least this (m^2): the discrete-time guard that keeps `Delta E >= 0` at the
    /// sampled steps (the continuous-time argument of Theorem 1 does not cover a finite step).
    pub accept_margin_m2: f64,
    /// Shorter governor steps tried (each half the last) before holding, when a move fails the
    /// guard.
    pub step_halvings: u32,
    /// How the margin is evaluated: `"nominal"` (the paper's eq. pbf, the default) or
    /// `{ robust = { force_bound_n = ... } }`, the conservative margin that still certifies
    /// `d(p, O) > r` under any force of at most that norm on the centre of mass
    /// (`hamnav_control::RobustMargin`, docs/robustness.md).
    pub margin: MarginChoice,
}

/// `[safety] margin`: which dynamic safety margin the loop evaluates.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MarginChoice {
    /// The paper's `Delta E = dbar^2 - 2 H_d / k_p`: no disturbance assumed.
    #[default]
    Nominal,
    /// The conservative margin for a disturbance force bounded in norm.
    Robust {
        /// The bound on the norm of the force (world or body frame: the same norm), N.
        force_bound_n: f64,
    },
}

impl MarginChoice {
    /// The design bound, N (0 for the nominal margin).
    pub fn force_bound_n(&self) -> f64 {
        match self {
            Self::Nominal => 0.0,
            Self::Robust { force_bound_n } => *force_bound_n,
        }
    }
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            beta_m: None,
            distance: DistanceSource::KnownFree,
            max_incidence_rad: 60f64.to_radians(),
            range_noise_margin_m: None,
            accept_margin_m2: 1e-6,
            step_halvings: 3,
            margin: MarginChoice::Nominal,
        }
    }
}

/// The occupancy map: its [`MapTuning`] (flattened: `voxel_size_m`, the log-odds,
/// `no_return_clear_range_m` and `inflation_margin_m` are keys of `[map]`) and how the run sets
/// the rest of `hamnav_governor::MapConfig` (the robot radius comes from the URDF, the sensor
/// resolution and range from `[lidar]`, the bounds from here or the world).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapSection {
    /// The voxel size, the log-odds, the no-return clearing and the planning inflation beyond
    /// the robot radius [default inflation: 0.4 m, `DEFAULT_INFLATION_MARGIN_M`]. The path
    /// must keep more room than the conservative `dbar` gives away (voxel boxes, the
    /// sample-spacing error), or `Delta E` stays near zero along it and the governor crawls:
    /// with 0.2 m voxels and an 8 x 90 LiDAR a 0.15 m margin stalled a 5 m flight past a
    /// pillar, 0.4 m reached the goal in 15 s.
    #[serde(flatten)]
    pub tuning: MapTuning,
    /// Returns farther than this mark nothing (their rays only clear free space), metres
    /// [default: the LiDAR range]. The map's conservative distance subtracts, per occupied
    /// voxel, the sample-spacing error `k' rho_v / (1 - k')` of the voxel's nearest return, so a
    /// voxel seen only from far away costs a large error; the current scan covers far surfaces
    /// anyway, and fewer marked voxels keep the mapping cheap.
    pub max_hit_range_m: Option<f64>,
    /// Mapping and planning bounds [default: the world's bounds grown by `bounds_margin_m`].
    pub bounds: Option<Aabb>,
    /// Growth of the world's bounds when `bounds` is not given, metres.
    pub bounds_margin_m: f64,
    /// The ground height the fallback bounds do not go below, metres [default: the bottom of
    /// the world's declared bounds]. Only used when `bounds` is not given.
    pub ground_z_m: Option<f64>,
}

/// The app's default planning inflation beyond the robot radius (see [`MapSection::tuning`]).
pub const DEFAULT_INFLATION_MARGIN_M: f64 = 0.4;

impl MapSection {
    /// Every key of `[map]` (sorted), quoted in backticks.
    pub fn keys() -> Vec<String> {
        let full = Self {
            max_hit_range_m: Some(1.0),
            bounds: Some(Aabb::new(Point3::origin(), Point3::new(1.0, 1.0, 1.0))),
            ground_z_m: Some(0.0),
            ..Self::default()
        };
        match toml::Value::try_from(full) {
            Ok(toml::Value::Table(t)) => t.keys().map(|k| format!("`{k}`")).collect(),
            _ => Vec::new(),
        }
    }
}

impl Default for MapSection {
    fn default() -> Self {
        Self {
            tuning: MapTuning { inflation_margin_m: DEFAULT_INFLATION_MARGIN_M, ..MapTuning::default() },
            max_hit_range_m: None,
            bounds: None,
            bounds_margin_m: 1.0,
            ground_z_m: None,
        }
    }
}

/// Limits of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Simulated seconds before the run ends with `timeout`.
    pub timeout_s: f64,
    /// The run ends with `no_path` when the planner has found no path for this long, s.
    pub no_path_timeout_s: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self { timeout_s: 300.0, no_path_timeout_s: 10.0 }
    }
}

/// What goes into the run folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// Rate of the pose, TF, governor and time-series messages of the MCAP log, Hz (at most the
    /// control rate).
    pub rate_hz: f64,
    /// Log every n-th LiDAR scan's points.
    pub lidar_every: u32,
    /// Period of the occupied-voxel messages (voxels near the robot), s.
    pub voxels_period_s: f64,
    /// Radius around the robot of those messages, metres (the whole map is logged at the end).
    pub voxels_radius_m: f64,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self { rate_hz: 30.0, lidar_every: 5, voxels_period_s: 1.0, voxels_radius_m: 10.0 }
    }
}

/// A navigation scenario (`configs/navigate-forest.toml`, `configs/navigate-cluttered.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// The scenario's name (used in the default run folder).
    pub name: String,
    /// The robot URDF, relative to the configuration file.
    #[serde(default = "default_robot")]
    pub robot: PathBuf,
    /// The controller gains file (`configs/control.toml` format), relative to the configuration
    /// file [default: the paper's gains].
    #[serde(default)]
    pub control: Option<PathBuf>,
    /// The world (a `kind = "file"` reference, or an inline forest / cluttered / custom world).
    pub world: WorldConfig,
    /// Start.
    pub start: StartConfig,
    /// Goal.
    pub goal: GoalConfig,
    /// Loop rates.
    #[serde(default)]
    pub rates: RatesConfig,
    /// The LiDAR (default: VLP-16, 16 x 360 over +-15 degrees, 10 Hz, 30 m).
    #[serde(default)]
    pub lidar: LidarConfig,
    /// The reference governor.
    #[serde(default)]
    pub governor: GovernorConfig,
    /// The occupancy map.
    #[serde(default)]
    pub map: MapSection,
    /// The A* planner.
    #[serde(default)]
    pub planner: PlannerConfig,
    /// The safety margin.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Run limits.
    #[serde(default)]
    pub run: RunConfig,
    /// Outputs.
    #[serde(default)]
    pub logging: LoggingConfig,
    /// The carrot of the `direct` and `cbf-qp` methods.
    #[serde(default)]
    pub direct: CarrotConfig,
    /// The barrier of the `cbf-qp` method.
    #[serde(default)]
    pub cbf: CbfConfig,
    /// The plant's actuators (rotor limits; off by default).
    #[serde(default)]
    pub actuation: ActuationConfig,
    /// Wind, state-estimate noise and payload (each off by default).
    #[serde(default)]
    pub disturbance: DisturbanceConfig,
    /// The folder relative paths are resolved against (the configuration file's folder).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The configuration file, for error messages.
    #[serde(skip)]
    pub source: PathBuf,
}

fn default_robot() -> PathBuf {
    PathBuf::from("hexarotor.urdf")
}

fn finite3(field: &str, v: &[f64; 3]) -> Result<()> {
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        bail!("`{field}` = {v:?}: every entry must be finite (found {x})");
    }
    Ok(())
}

fn positive(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        bail!("`{field}` = {v}: must be finite and > 0");
    }
    Ok(())
}

fn whole_ratio(field: &str, fast: f64, slow: f64, slow_field: &str) -> Result<u64> {
    let n = fast / slow;
    let r = n.round();
    if r < 1.0 || (n - r).abs() > 1e-9 * n.max(1.0) {
        bail!("`{field}` = {fast}: must be a whole multiple of `{slow_field}` = {slow} (ratio {n})");
    }
    Ok(r as u64)
}

/// The fastest physics rate a scenario may ask for, Hz.
const MAX_PHYSICS_HZ: f64 = 100_000.0;
/// The fastest control rate, Hz.
const MAX_CONTROL_HZ: f64 = 10_000.0;
/// The longest run, simulated seconds.
const MAX_TIMEOUT_S: f64 = 1e6;
/// The most control steps a run may keep samples of (`timeout_s x control_hz`).
const MAX_CONTROL_STEPS: f64 = 1e7;

impl ScenarioConfig {
    /// Parses a scenario; `file` names it in errors and its folder resolves relative paths.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self> {
        let mut config: Self = toml::from_str(text).map_err(|e| {
            // serde's flatten (the map's tuning in `[map]`) drops the list of valid keys from
            // an unknown-key error: give it back.
            let mut message = e.to_string();
            if message.contains("unknown field") && !message.contains("expected") {
                message.push_str(&format!("(the keys of [map] are {})\n", MapSection::keys().join(", ")));
            }
            anyhow::anyhow!("{}: invalid scenario: {message}", file.display())
        })?;
        config.base_dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        config.source = file.to_path_buf();
        config.validate().with_context(|| format!("{}: invalid scenario", file.display()))?;
        Ok(config)
    }

    /// Reads a scenario file.
    pub fn from_file(file: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
        Self::from_toml_str(&text, file)
    }

    /// Checks every field; errors name the field and the value.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            bail!("`name` = {:?}: must be a non-empty name without path separators", self.name);
        }
        finite3("start.position_m", &self.start.position_m)?;
        finite3("start.velocity_m_s", &self.start.velocity_m_s)?;
        if !self.start.yaw_rad.is_finite() {
            bail!("`start.yaw_rad` = {}: must be finite", self.start.yaw_rad);
        }
        if !(self.start.free_radius_m.is_finite() && (0.0..=100.0).contains(&self.start.free_radius_m)) {
            bail!("`start.free_radius_m` = {}: must be in [0, 100]", self.start.free_radius_m);
        }
        finite3("goal.position_m", &self.goal.position_m)?;
        positive("goal.position_tolerance_m", self.goal.position_tolerance_m)?;
        positive("goal.velocity_tolerance_m_s", self.goal.velocity_tolerance_m_s)?;
        positive("rates.physics_hz", self.rates.physics_hz)?;
        positive("rates.control_hz", self.rates.control_hz)?;
        positive("rates.planning_hz", self.rates.planning_hz)?;
        for (field, v, max) in [
            ("rates.physics_hz", self.rates.physics_hz, MAX_PHYSICS_HZ),
            ("rates.control_hz", self.rates.control_hz, MAX_CONTROL_HZ),
        ] {
            if v > max {
                bail!("`{field}` = {v}: at most {max}");
            }
        }
        self.lidar.validate().context("[lidar]")?;
        self.physics_steps_per_control()?;
        self.control_steps_per_scan()?;
        if self.rates.planning_hz > self.rates.control_hz {
            bail!(
                "`rates.planning_hz` = {}: must not exceed `rates.control_hz` = {}",
                self.rates.planning_hz,
                self.rates.control_hz
            );
        }
        self.governor.validate().context("[governor]")?;
        self.planner.validate().context("[planner]")?;
        if let Some(b) = self.safety.beta_m {
            positive("safety.beta_m", b)?;
        }
        let a = self.safety.max_incidence_rad;
        if !(a.is_finite() && (0.0..std::f64::consts::FRAC_PI_2 - 1e-6).contains(&a)) {
            bail!("`safety.max_incidence_rad` = {a}: must be in [0, pi/2)");
        }
        if let Some(m) = self.safety.range_noise_margin_m
            && !(m.is_finite() && m >= 0.0)
        {
            bail!("`safety.range_noise_margin_m` = {m}: must be finite and >= 0");
        }
        let g = self.safety.accept_margin_m2;
        if !(g.is_finite() && g >= 0.0) {
            bail!("`safety.accept_margin_m2` = {g}: must be finite and >= 0");
        }
        if let MarginChoice::Robust { force_bound_n } = self.safety.margin
            && !(force_bound_n.is_finite() && force_bound_n >= 0.0)
        {
            bail!("`safety.margin.robust.force_bound_n` = {force_bound_n}: must be finite and >= 0");
        }
        if self.safety.step_halvings > 30 {
            bail!("`safety.step_halvings` = {}: must be at most 30", self.safety.step_halvings);
        }
        if !(self.map.bounds_margin_m.is_finite() && self.map.bounds_margin_m >= 0.0) {
            bail!("`map.bounds_margin_m` = {}: must be finite and >= 0", self.map.bounds_margin_m);
        }
        if let Some(z) = self.map.ground_z_m
            && !z.is_finite()
        {
            bail!("`map.ground_z_m` = {z}: must be finite");
        }
        self.map_config(0.0, None).validate().context("[map]")?;
        positive("run.timeout_s", self.run.timeout_s)?;
        // Time and memory a run may take, checked before anything is built: every control step
        // keeps a sample (the plots, the summary and the MCAP time series come from them).
        if self.run.timeout_s > MAX_TIMEOUT_S {
            bail!("`run.timeout_s` = {}: at most {MAX_TIMEOUT_S}", self.run.timeout_s);
        }
        let steps = self.run.timeout_s * self.rates.control_hz;
        if steps > MAX_CONTROL_STEPS {
            let bytes = steps * std::mem::size_of::<super::ControlSample>() as f64;
            bail!(
                "`run.timeout_s` x `rates.control_hz` = {} x {} = {steps:.3e} control steps ({:.1} GiB of samples): at \
                 most {MAX_CONTROL_STEPS:.0e}",
                self.run.timeout_s,
                self.rates.control_hz,
                bytes / (1u64 << 30) as f64
            );
        }
        positive("run.no_path_timeout_s", self.run.no_path_timeout_s)?;
        positive("logging.rate_hz", self.logging.rate_hz)?;
        if self.logging.lidar_every == 0 {
            bail!("`logging.lidar_every` = 0: must be at least 1");
        }
        positive("logging.voxels_period_s", self.logging.voxels_period_s)?;
        positive("logging.voxels_radius_m", self.logging.voxels_radius_m)?;
        self.direct.validate("direct")?;
        self.cbf.validate()?;
        self.actuation.validate()?;
        self.disturbance.validate()?;
        Ok(())
    }

    /// Physics steps per control step.
    pub fn physics_steps_per_control(&self) -> Result<u64> {
        whole_ratio("rates.physics_hz", self.rates.physics_hz, self.rates.control_hz, "rates.control_hz")
    }

    /// Control steps per LiDAR scan.
    pub fn control_steps_per_scan(&self) -> Result<u64> {
        whole_ratio("rates.control_hz", self.rates.control_hz, self.lidar.rate_hz, "lidar.rate_hz")
    }

    /// `beta`, metres.
    pub fn beta_m(&self) -> f64 {
        self.safety.beta_m.unwrap_or(self.lidar.range_m)
    }

    /// The range-noise margin subtracted from `dbar`, metres.
    pub fn range_noise_margin_m(&self) -> f64 {
        self.safety.range_noise_margin_m.unwrap_or(3.0 * self.lidar.range_noise_std_m)
    }

    /// The LiDAR's resolution for the conservative distance bounds.
    pub fn sensor_resolution(&self) -> SensorResolution {
        let v = self.lidar.vertical_resolution_rad();
        let h = self.lidar.horizontal_resolution_rad();
        // A single beam or azimuth has no neighbour; its step is then the field of view itself.
        SensorResolution {
            horizontal_step_rad: if h > 0.0 { h } else { self.lidar.horizontal_fov_rad },
            vertical_step_rad: if v > 0.0 {
                v
            } else {
                (self.lidar.elevation_max_rad - self.lidar.elevation_min_rad).max(1e-3)
            },
            max_incidence_rad: self.safety.max_incidence_rad,
        }
    }

    /// The map configuration for a robot of `robot_radius_m` with `bounds`.
    pub fn map_config(&self, robot_radius_m: f64, bounds: Option<Aabb>) -> MapConfig {
        let m = &self.map;
        MapConfig {
            tuning: m.tuning,
            max_range_m: m.max_hit_range_m.unwrap_or(self.lidar.range_m),
            robot_radius_m,
            bounds: bounds.or(m.bounds),
            sensor: self.sensor_resolution(),
            ..MapConfig::default()
        }
    }

    /// The start position.
    pub fn start_m(&self) -> Point3<f64> {
        Point3::from(self.start.position_m)
    }

    /// The goal position.
    pub fn goal_m(&self) -> Point3<f64> {
        Point3::from(self.goal.position_m)
    }

    /// The initial world-frame velocity.
    pub fn start_velocity_m_s(&self) -> Vector3<f64> {
        Vector3::from(self.start.velocity_m_s)
    }

    /// A path relative to the configuration file's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() { p.to_path_buf() } else { self.base_dir.join(p) }
    }
}
