//! The closed navigation loop of sections 4 and 5 (Fig. 1a): the true hexarotor simulated at the
//! physics rate; the IDA-PBC controller (eq. stab_ctrl_law) on a learned or true model at the
//! control rate with a zero-order hold; the LiDAR, the occupancy map and the scan distance field
//! at the sensor rate; A* replanning from the governor's position; and, at every control step,
//! the dynamic safety margin (eq. pbf), the reference governor (eq. governor) with its local
//! projected goal (eq. lpg) and the lifting `x* = l(g, gbar)` (eq. lift_funcs).
//!
//! The navigator sees only its own state and the LiDAR's points. The world is used by the
//! simulator (ray casts) and, separately, to check `d(p, O) > r` at every physics step.
//!
//! # The safety margin with a robot of radius r
//!
//! The paper's robot is a point. With `dbar(g, O)` the conservative sensed distance from the
//! governor (the minimum of the current scan's and the accumulated map's lower bounds, truncated
//! at `beta`, less a range-noise margin), the loop uses `dbar_r = max(dbar - r, 0)`:
//! `Delta E = dbar_r^2 - 2 H_d / k_p`. Proposition 1 then keeps
//! `|p(t) - g| <= sqrt(2 H_d / k_p) <= dbar_r`, so `d(p, O) >= d(g, O) - |p - g| >= r`: the
//! robot's collision sphere stays clear.
//!
//! # Sampled time
//!
//! Theorem 1's argument is continuous in time: `Delta E` cannot become negative without crossing
//! zero, where the governor stops. The loop moves `g` and `R*` by finite steps, so it checks each
//! move: the margin at the moved reference, for the current state, must be at least
//! `safety.accept_margin_m2`; otherwise shorter steps are tried, and then the governor holds
//! (as the theorem's governor does at `Delta E = 0`). The reference in force therefore always
//! had a non-negative margin when it was applied; between control steps `H_d` only decreases
//! (Lemma 1, up to the zero-order hold's tiny error) and the margin changes only when a new
//! scan changes `dbar`. The logged `Delta E` is the margin of the reference in force at each
//! control step, before the governor moves.

use std::time::Instant;

use anyhow::{Context, Result};
use hamnav_control::{ControlConfig, Controller, ControllerOutput, Reference};
use hamnav_governor::{
    Aabb, Governor, GovernorStatus, OccupancyMap, PlanStatus, Planner, ScanDistanceField, SensorResolution,
    path_clear, path_length_m,
};
use hamnav_hamiltonian::{HamiltonianModel, Integrator, VelocityState};
use hamnav_sim::{Hexarotor, Lidar, Scan, Simulator, SimulatorConfig, World};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::Serialize;

use super::config::{DistanceSource, ScenarioConfig};
use super::outputs::LiveLog;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NavigationStatus {
    /// The robot is within the goal tolerances.
    Reached,
    /// The simulated time ran out.
    Timeout,
    /// The robot's collision sphere touched an obstacle (true world check).
    Collision,
    /// The start is inside (or within the robot radius of) an obstacle, or `Delta E(x0) <= 0`:
    /// refused before flying.
    UnsafeStart,
    /// The planner found no path to the goal for `run.no_path_timeout_s`.
    NoPath,
    /// The controller could not compute an input (e.g. a learned model's `B(q)` badly
    /// conditioned or `M^-1(q)` not positive definite at a state the flight reached): the run
    /// stops there, with its outputs.
    ControllerError,
}

impl NavigationStatus {
    /// The name used in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Reached => "reached",
            Self::Timeout => "timeout",
            Self::Collision => "collision",
            Self::UnsafeStart => "unsafe_start",
            Self::NoPath => "no_path",
            Self::ControllerError => "controller_error",
        }
    }
}

/// Compute seconds per stage of the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// LiDAR ray casting.
    pub lidar_s: f64,
    /// Occupancy-map insertion (with ray clearing and inflation) and the scan's KD-tree.
    pub mapping_s: f64,
    /// Obstacle-distance queries `dbar(g, O)`.
    pub distance_s: f64,
    /// A* replanning (and the path-blocked checks).
    pub planning_s: f64,
    /// Governor steps, lifting and the sampled-time guard's margin evaluations.
    pub governor_s: f64,
    /// Controller evaluations (eq. stab_ctrl_law, H_d, Delta E).
    pub control_s: f64,
    /// Simulated physics.
    pub physics_s: f64,
    /// The true-world clearance check at every physics step (not part of the navigator).
    pub truth_check_s: f64,
    /// The MCAP log written during the loop.
    pub logging_s: f64,
}

impl StageTimes {
    /// The sum of all stages.
    pub fn total_s(&self) -> f64 {
        self.lidar_s
            + self.mapping_s
            + self.distance_s
            + self.planning_s
            + self.governor_s
            + self.control_s
            + self.physics_s
            + self.truth_check_s
            + self.logging_s
    }
}

/// One control step of the trace.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlSample {
    /// Time, s.
    pub t_s: f64,
    /// Robot position, m.
    pub position_m: Point3<f64>,
    /// Robot rotation `world_from_body`.
    pub rotation: Matrix3<f64>,
    /// Speed `|v|`, m/s.
    pub speed_m_s: f64,
    /// Governor `g` (the reference in force), m.
    pub governor_m: Point3<f64>,
    /// Reference rotation in force `R*`.
    pub reference_rotation: Matrix3<f64>,
    /// The local projected goal of this step's governor update, m.
    pub projected_goal_m: Point3<f64>,
    /// Local safe set radius, m.
    pub local_safe_radius_m: f64,
    /// The sensed conservative distance `dbar(g, O)` (before subtracting the robot radius), m.
    pub sensed_distance_m: f64,
    /// `Delta E = (dbar - r)^2 - 2 H_d / k_p` of the reference in force, m^2.
    pub delta_e_m2: f64,
    /// `2 H_d / k_p`, m^2.
    pub energy_m2: f64,
    /// True distance `d(p, O)` at this step, m.
    pub true_distance_m: f64,
    /// The least true distance over the physics steps that follow this control step, m.
    pub min_true_distance_next_m: f64,
    /// The governor's status this step.
    pub governor_status: GovernorStatus,
    /// Whether the governor's move passed the sampled-time guard (false: it held).
    pub move_accepted: bool,
}

/// A control step whose `Delta E` came out negative: where it happened and what the navigator
/// and the true world knew there (`summary.json`, the first [`MAX_NEGATIVE_EVENTS`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NegativeDeltaE {
    /// Time, s.
    pub t_s: f64,
    /// `Delta E` of the reference in force, m^2.
    pub delta_e_m2: f64,
    /// The governor `g` (the reference in force), m.
    pub governor_m: [f64; 3],
    /// `dbar(g, O)` used this step (before the robot radius), m.
    pub sensed_distance_m: f64,
    /// `dbar(g, O)` of the previous control step (same `g` unless the governor moved), m.
    pub previous_sensed_distance_m: f64,
    /// The current scan's conservative distance at `g`, m.
    pub scan_distance_m: f64,
    /// The map's conservative distance at `g`, m.
    pub map_distance_m: f64,
    /// The true distance `d(g, O)` (not seen by the navigator), m.
    pub true_governor_distance_m: f64,
    /// Whether a scan arrived at this step.
    pub new_scan: bool,
}

/// How many negative-`Delta E` steps `summary.json` lists.
pub const MAX_NEGATIVE_EVENTS: usize = 20;

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// "reached", "timeout", "collision", "unsafe_start", "no_path" or "controller_error".
    pub status: NavigationStatus,
    /// A sentence about how the run ended.
    pub message: String,
    /// The scenario's name.
    pub scenario: String,
    /// "true" or "learned" (or what the caller named the model).
    pub model: String,
    /// When the goal was reached (null otherwise), s.
    pub time_to_goal_s: Option<f64>,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Length of the flown trajectory, m.
    pub path_length_m: f64,
    /// Length of the first planned path, m.
    pub first_plan_length_m: f64,
    /// Straight-line start-goal distance, m.
    pub straight_line_m: f64,
    /// Least true distance minus robot radius over every physics step, m.
    pub min_clearance_m: f64,
    /// Least true distance `d(p, O)` over every physics step, m.
    pub min_true_distance_m: f64,
    /// The robot's collision radius, m.
    pub robot_radius_m: f64,
    /// Least `Delta E` over every control step, m^2.
    pub min_delta_e: f64,
    /// When it was least, s.
    pub min_delta_e_time_s: f64,
    /// Control steps with `Delta E < 0`.
    pub negative_delta_e_steps: u64,
    /// The first of them, with the sensed and true distances at the governor.
    pub negative_delta_e_events: Vec<NegativeDeltaE>,
    /// Mean and largest speed, m/s.
    pub mean_speed_m_s: f64,
    /// Largest speed, m/s.
    pub max_speed_m_s: f64,
    /// Final distance to the goal, m.
    pub final_goal_distance_m: f64,
    /// Physics steps simulated (each checked against the true world).
    pub physics_steps: u64,
    /// Control steps.
    pub control_steps: u64,
    /// LiDAR scans.
    pub scans: u64,
    /// Planning queries and how many found no path.
    pub plans: u64,
    /// Planning queries without a path.
    pub plan_failures: u64,
    /// Control steps per governor status ("tracking", "path_end_in_reach", "holding_no_margin",
    /// "holding_path_out_of_reach", "holding_no_path").
    pub governor_status_steps: std::collections::BTreeMap<String, u64>,
    /// The governor's final position, m.
    pub final_governor_m: [f64; 3],
    /// Governor moves rejected by the sampled-time guard (the governor held instead).
    pub governor_moves_rejected: u64,
    /// Governor moves applied after shortening the step.
    pub governor_moves_shortened: u64,
    /// Occupied voxels in the final map.
    pub occupied_voxels: usize,
    /// Map memory, bytes.
    pub map_memory_bytes: usize,
    /// Rates used, Hz.
    pub physics_hz: f64,
    /// Control rate, Hz.
    pub control_hz: f64,
    /// LiDAR rate, Hz.
    pub lidar_hz: f64,
    /// Planning rate, Hz.
    pub planning_hz: f64,
    /// Rays per scan.
    pub lidar_rays: usize,
    /// Wall time of the loop (from the first scan to the end, outputs after the loop excluded), s.
    pub wall_s: f64,
    /// Simulated time over loop wall time, logging included.
    pub real_time_factor: f64,
    /// Simulated time over loop wall time less the logging stage.
    pub real_time_factor_without_logging: f64,
    /// CPU time of the loop's thread (from the first scan to the end), s: the loop runs on one
    /// core, and on a shared machine this does not count the time it waited for one.
    pub cpu_s: f64,
    /// Simulated time over the loop's CPU time (logging included).
    pub real_time_factor_cpu: f64,
    /// Whether the MCAP log was written during the loop.
    pub logging: bool,
    /// Compute seconds per stage.
    pub stage_seconds: StageTimes,
    /// Wall time of writing the plots and summary after the loop, s.
    pub outputs_s: f64,
}

/// Everything a run produced.
#[derive(Clone, Debug)]
pub struct NavigationResult {
    /// The summary.
    pub summary: Summary,
    /// One sample per control step.
    pub samples: Vec<ControlSample>,
    /// Every path found, with the time it was planned.
    pub plans: Vec<(f64, Vec<Point3<f64>>)>,
    /// Hits of some scans (subsampled), for plots.
    pub scan_points: Vec<Point3<f64>>,
    /// Occupied voxel centres of the final map.
    pub occupied_voxels: Vec<Point3<f64>>,
    /// Map voxel size, m.
    pub voxel_size_m: f64,
    /// The map bounds.
    pub bounds: Aabb,
}

/// Options of a run that are not part of the scenario.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Write the MCAP log here during the loop (none: no log).
    pub mcap_path: Option<std::path::PathBuf>,
    /// Show a progress bar in simulated time (only when stderr is a terminal).
    pub progress: bool,
    /// The model's name in the summary.
    pub model_label: String,
}

/// CPU time of the calling thread, seconds (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`; NaN where
/// that clock is not available).
fn thread_cpu_s() -> f64 {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        #[repr(C)]
        struct Timespec {
            tv_sec: i64,
            tv_nsec: i64,
        }
        unsafe extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
        let mut ts = Timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `ts` is a valid, writable timespec (the 64-bit Linux layout); libc is linked
        // by std.
        if unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        }
    }
    f64::NAN
}

struct Timer(Instant);

impl Timer {
    fn start() -> Self {
        Timer(Instant::now())
    }
    fn stop(self, into: &mut f64) {
        *into += self.0.elapsed().as_secs_f64();
    }
}

/// The navigator's obstacle-distance sources.
struct Sensing {
    map: OccupancyMap,
    field: ScanDistanceField,
    resolution: SensorResolution,
    source: DistanceSource,
    beta_m: f64,
    noise_margin_m: f64,
    range_m: f64,
    no_returns: Vec<Point3<f64>>,
}

impl Sensing {
    /// `dbar(g, O)` before subtracting the robot radius.
    fn sensed(&self, g: &Point3<f64>) -> Result<f64> {
        let mut d = self.beta_m;
        if self.source != DistanceSource::Map {
            d = d.min(self.field.distance(g, self.beta_m)?.distance_m);
        }
        if self.source != DistanceSource::Scan {
            d = d.min(self.map.obstacle_distance(g, self.beta_m)?.distance_m);
        }
        Ok((d - self.noise_margin_m).max(0.0))
    }

    /// The current scan's and the map's conservative distances at `g` (for diagnostics).
    fn parts(&self, g: &Point3<f64>) -> Result<(f64, f64)> {
        Ok((
            self.field.distance(g, self.beta_m)?.distance_m,
            self.map.obstacle_distance(g, self.beta_m)?.distance_m,
        ))
    }

    /// `max(dbar - r, 0)`, the distance the safety margin uses.
    fn margin_distance(sensed_m: f64, robot_radius_m: f64) -> f64 {
        (sensed_m - robot_radius_m).max(0.0)
    }

    fn insert(&mut self, scan: &Scan) -> Result<()> {
        self.no_returns.clear();
        self.no_returns.extend(scan.no_return_endpoints());
        let origin = scan.origin();
        self.map.insert_scan(&origin, &scan.points, &self.no_returns)?;
        self.field = ScanDistanceField::new(&origin, &scan.points, &self.resolution, self.range_m)?;
        Ok(())
    }
}

fn reference_of(g: &Governor) -> Result<Reference> {
    let pose = g.reference();
    Ok(Reference::new(pose.translation, pose.rotation)?)
}

fn yaw_rotation(yaw_rad: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).into_inner()
}

/// The map bounds: the scenario's, or the world's grown by `map.bounds_margin_m` (but not below
/// the ground).
pub fn map_bounds(config: &ScenarioConfig, world: &World) -> Aabb {
    if let Some(b) = config.map.bounds {
        return b;
    }
    let b = world.bounds();
    let m = Vector3::repeat(config.map.bounds_margin_m);
    let mut min = b.min_m - m;
    // Below the ground the LiDAR sees nothing: unknown voxels there would let A* tunnel under
    // walls, so planning stays above it.
    if let Some(g) = world.ground_z_m() {
        min.z = min.z.max(g);
    }
    Aabb::new(min, b.max_m + m)
}

/// Loads the robot, the controller gains and the world of a scenario.
pub fn load_scenario_assets(config: &ScenarioConfig) -> Result<(Hexarotor, ControlConfig, World)> {
    let src = config.source.display();
    let robot_path = config.resolve(&config.robot);
    let robot = Hexarotor::from_urdf_file(&robot_path)
        .with_context(|| format!("{src}: `robot` = {:?}", config.robot.display().to_string()))?;
    let control = match &config.control {
        Some(p) => ControlConfig::from_toml_file(&config.resolve(p))
            .with_context(|| format!("{src}: `control` = {:?}", p.display().to_string()))?,
        None => ControlConfig::default(),
    };
    let world =
        World::from_config(&config.world, &config.base_dir).with_context(|| format!("{src}: [world]"))?;
    Ok((robot, control, world))
}

fn empty_result(
    config: &ScenarioConfig,
    options: &RunOptions,
    status: NavigationStatus,
    message: String,
    robot_radius_m: f64,
    bounds: Aabb,
    true_distance_m: f64,
) -> NavigationResult {
    let start = config.start_m();
    let goal = config.goal_m();
    NavigationResult {
        summary: Summary {
            status,
            message,
            scenario: config.name.clone(),
            model: options.model_label.clone(),
            time_to_goal_s: None,
            sim_time_s: 0.0,
            path_length_m: 0.0,
            first_plan_length_m: 0.0,
            straight_line_m: (goal - start).norm(),
            min_clearance_m: true_distance_m - robot_radius_m,
            min_true_distance_m: true_distance_m,
            robot_radius_m,
            min_delta_e: f64::NAN,
            min_delta_e_time_s: 0.0,
            negative_delta_e_steps: 0,
            negative_delta_e_events: Vec::new(),
            mean_speed_m_s: 0.0,
            max_speed_m_s: 0.0,
            final_goal_distance_m: (goal - start).norm(),
            physics_steps: 0,
            control_steps: 0,
            scans: 0,
            plans: 0,
            plan_failures: 0,
            governor_status_steps: Default::default(),
            final_governor_m: [config.start_m().x, config.start_m().y, config.start_m().z],
            governor_moves_rejected: 0,
            governor_moves_shortened: 0,
            occupied_voxels: 0,
            map_memory_bytes: 0,
            physics_hz: config.rates.physics_hz,
            control_hz: config.rates.control_hz,
            lidar_hz: config.lidar.rate_hz,
            planning_hz: config.rates.planning_hz,
            lidar_rays: config.lidar.rays_per_scan(),
            wall_s: 0.0,
            real_time_factor: 0.0,
            real_time_factor_without_logging: 0.0,
            cpu_s: 0.0,
            real_time_factor_cpu: 0.0,
            logging: false,
            stage_seconds: StageTimes::default(),
            outputs_s: 0.0,
        },
        samples: Vec::new(),
        plans: Vec::new(),
        scan_points: Vec::new(),
        occupied_voxels: Vec::new(),
        voxel_size_m: config.map.voxel_size_m,
        bounds,
    }
}

/// Runs a scenario with the controller on `model` (the learned or the true model; the plant is
/// always the true hexarotor of the scenario's URDF). Errors are for bad input (files, values,
/// start or goal outside the map bounds) or a controller failure; every outcome, including an
/// unsafe start, is a [`NavigationStatus`].
pub fn run_scenario<M: HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: &RunOptions,
) -> Result<NavigationResult> {
    config.validate().with_context(|| format!("{}: invalid scenario", config.source.display()))?;
    let src = config.source.display().to_string();
    let (robot, control, world) = load_scenario_assets(config)?;
    let r = robot.collision_radius_m();
    let bounds = map_bounds(config, &world);
    let start = config.start_m();
    let goal = config.goal_m();
    for (field, p) in [("start.position_m", &start), ("goal.position_m", &goal)] {
        if !bounds.contains(p) {
            anyhow::bail!(
                "{src}: `{field}` = [{}, {}, {}] lies outside the map bounds [{:?} .. {:?}]",
                p.x,
                p.y,
                p.z,
                bounds.min_m.coords.as_slice(),
                bounds.max_m.coords.as_slice()
            );
        }
    }
    // The start must be safe in the true world (the simulator's knowledge, checked up front).
    let d0 = world.distance(&start);
    if d0 <= r {
        let message = if d0 <= 0.0 {
            format!(
                "refused: the start [{}, {}, {}] is inside an obstacle (signed distance {d0:.3} m)",
                start.x, start.y, start.z
            )
        } else {
            format!(
                "refused: the start [{}, {}, {}] is {d0:.3} m from an obstacle, within the robot radius {r:.3} m",
                start.x, start.y, start.z
            )
        };
        return Ok(empty_result(config, options, NavigationStatus::UnsafeStart, message, r, bounds, d0));
    }

    let r0 = yaw_rotation(config.start.yaw_rad);
    let v_body = r0.transpose() * config.start_velocity_m_s();
    let x0 = VelocityState::from_pose(&start.coords, &r0, &v_body, &Vector3::zeros());
    let sim_config =
        SimulatorConfig { physics_rate_hz: config.rates.physics_hz, integrator: Integrator::LieRk4 };
    let mut sim = Simulator::new(robot.rigid_body().clone(), &sim_config, &x0)?;
    let mut lidar = Lidar::new(config.lidar.clone())?;
    let resolution = config.sensor_resolution();
    let map =
        OccupancyMap::new(config.map_config(r, Some(bounds))).with_context(|| format!("{src}: [map]"))?;
    let mut planner = Planner::new(config.planner).with_context(|| format!("{src}: [planner]"))?;
    let mut controller = Controller::new(model, control)?;
    let k_p = controller.gains().k_p();
    let mut governor =
        Governor::new(config.governor, start, r0).with_context(|| format!("{src}: [governor]"))?;

    let n_phys = config.physics_steps_per_control()?;
    let n_scan = config.control_steps_per_scan()?;
    let plan_every = ((config.rates.control_hz / config.rates.planning_hz).round() as u64).max(1);
    let dt_c = 1.0 / config.rates.control_hz;
    let max_steps = (config.run.timeout_s * config.rates.control_hz).ceil() as u64;
    let voxels_every = ((config.logging.voxels_period_s * config.rates.control_hz).round() as u64).max(1);
    let log_every = ((config.rates.control_hz / config.logging.rate_hz).round() as u64).max(1);

    let mut times = StageTimes::default();
    let loop_start = Instant::now();
    let cpu_start = thread_cpu_s();
    let mut log = match &options.mcap_path {
        Some(p) => {
            let t = Timer::start();
            let l = LiveLog::create(p)?;
            t.stop(&mut times.logging_s);
            Some(l)
        }
        None => None,
    };

    // The first scan, map and plan.
    let mut scan = Scan::with_capacity(config.lidar.rays_per_scan());
    let t = Timer::start();
    lidar.scan_into(&world, &sim.pose(), 0.0, &mut scan);
    t.stop(&mut times.lidar_s);
    let t = Timer::start();
    let field = ScanDistanceField::new(&scan.origin(), &scan.points, &resolution, config.lidar.range_m)?;
    let mut sensing = Sensing {
        map,
        field,
        resolution,
        source: config.safety.distance,
        beta_m: config.beta_m(),
        noise_margin_m: config.range_noise_margin_m(),
        range_m: config.lidar.range_m,
        no_returns: Vec::with_capacity(scan.no_return_directions.len()),
    };
    sensing.insert(&scan)?;
    t.stop(&mut times.mapping_s);
    let mut scans = 1u64;
    let mut scan_points: Vec<Point3<f64>> = scan.points.iter().step_by(4).copied().collect();
    if let Some(l) = log.as_mut() {
        let t = Timer::start();
        l.scan(0.0, &scan.points)?;
        t.stop(&mut times.logging_s);
    }

    let t = Timer::start();
    let dbar0 = sensing.sensed(&start)?;
    t.stop(&mut times.distance_s);
    let reference0 = reference_of(&governor)?;
    let out0 = match controller.compute(sim.state(), &reference0, Sensing::margin_distance(dbar0, r)) {
        Ok(o) => o,
        Err(e) => {
            if let Some(l) = log {
                l.finish(&sensing.map)?;
            }
            let message = format!("the controller failed at the start (t = 0 s): {e}");
            let mut res =
                empty_result(config, options, NavigationStatus::ControllerError, message, r, bounds, d0);
            res.summary.scans = 1;
            return Ok(res);
        }
    };
    if out0.safety_margin_m2 <= 0.0 {
        let message = format!(
            "refused: Delta E(x0) = {:.4} m^2 <= 0 (sensed dbar(g0) = {dbar0:.3} m, less the robot radius {r:.3} m, \
             squared: {:.4} m^2; 2 H_d / k_p = {:.4} m^2): Theorem 1 needs Delta E(x0) > 0",
            out0.safety_margin_m2,
            Sensing::margin_distance(dbar0, r).powi(2),
            2.0 * out0.desired_hamiltonian_j / k_p
        );
        if let Some(l) = log {
            l.finish(&sensing.map)?;
        }
        let mut res = empty_result(config, options, NavigationStatus::UnsafeStart, message, r, bounds, d0);
        res.summary.min_delta_e = out0.safety_margin_m2;
        res.summary.scans = 1;
        return Ok(res);
    }

    let bar = progress_bar(options.progress, config.run.timeout_s);
    let mut path: Vec<Point3<f64>> = Vec::new();
    let mut plans: Vec<(f64, Vec<Point3<f64>>)> = Vec::new();
    let mut plans_run = 0u64;
    let mut plan_failures = 0u64;
    let mut no_path_since: Option<f64> = None;
    let mut last_plan_status = PlanStatus::Found;
    let mut samples: Vec<ControlSample> = Vec::with_capacity(max_steps.min(1 << 20) as usize);
    let mut reference = reference0;
    let status;
    let message;
    let mut time_to_goal = None;
    let mut min_true = d0;
    let mut flown = 0.0;
    let mut prev_p = start;
    let mut rejected = 0u64;
    let mut shortened = 0u64;
    let mut replan_now = true;
    let mut d_now = d0;
    let mut k: u64 = 0;
    let mut events: Vec<NegativeDeltaE> = Vec::new();
    let mut prev_dbar = dbar0;

    'steps: loop {
        let t_s = sim.time_s();
        // Sensing at the LiDAR rate (the first scan was taken before the loop).
        let new_scan = k > 0 && k.is_multiple_of(n_scan);
        if new_scan {
            let t = Timer::start();
            lidar.scan_into(&world, &sim.pose(), t_s, &mut scan);
            t.stop(&mut times.lidar_s);
            let t = Timer::start();
            sensing.insert(&scan)?;
            t.stop(&mut times.mapping_s);
            scans += 1;
            if scans.is_multiple_of(10) && scan_points.len() < 400_000 {
                scan_points.extend(scan.points.iter().step_by(4).copied());
            }
            if let Some(l) = log.as_mut()
                && scans.is_multiple_of(u64::from(config.logging.lidar_every))
            {
                let t = Timer::start();
                l.scan(t_s, &scan.points)?;
                t.stop(&mut times.logging_s);
            }
            let t = Timer::start();
            if !path.is_empty() && !path_clear(&sensing.map, &path, config.planner.unknown) {
                replan_now = true;
            }
            t.stop(&mut times.planning_s);
        }
        // Replanning from the governor's position.
        if replan_now || k.is_multiple_of(plan_every) {
            replan_now = false;
            let t = Timer::start();
            let plan = planner.plan(&sensing.map, &governor.position(), &goal)?;
            t.stop(&mut times.planning_s);
            plans_run += 1;
            last_plan_status = plan.status;
            if plan.status == PlanStatus::Found {
                path = plan.path;
                no_path_since = None;
                if let Some(l) = log.as_mut() {
                    let t = Timer::start();
                    l.path(t_s, &path)?;
                    t.stop(&mut times.logging_s);
                }
                plans.push((t_s, path.clone()));
            } else {
                plan_failures += 1;
                no_path_since.get_or_insert(t_s);
            }
        }

        // The safety margin of the reference in force.
        let g = governor.position();
        let t = Timer::start();
        let dbar = sensing.sensed(&g)?;
        t.stop(&mut times.distance_s);
        let t = Timer::start();
        let x = *sim.state();
        let computed = controller.compute(&x, &reference, Sensing::margin_distance(dbar, r));
        t.stop(&mut times.control_s);
        let out = match computed {
            Ok(o) => o,
            Err(e) => {
                status = NavigationStatus::ControllerError;
                message = format!(
                    "the controller failed at t = {t_s:.3} s at [{:.3}, {:.3}, {:.3}]: {e}; stopped there",
                    x.position()[0],
                    x.position()[1],
                    x.position()[2]
                );
                break 'steps;
            }
        };
        let p = Point3::from(x.position());
        let speed = x.zeta.fixed_rows::<3>(0).norm();
        if out.safety_margin_m2 < 0.0 && events.len() < MAX_NEGATIVE_EVENTS {
            let (scan_d, map_d) = sensing.parts(&g)?;
            events.push(NegativeDeltaE {
                t_s,
                delta_e_m2: out.safety_margin_m2,
                governor_m: [g.x, g.y, g.z],
                sensed_distance_m: dbar,
                previous_sensed_distance_m: prev_dbar,
                scan_distance_m: scan_d,
                map_distance_m: map_d,
                true_governor_distance_m: world.distance(&g),
                new_scan,
            });
        }
        prev_dbar = dbar;

        // Termination checks: the run ends with one last sample at the held reference.
        let to_goal = (p - goal).norm();
        let ending = if to_goal <= config.goal.position_tolerance_m
            && speed <= config.goal.velocity_tolerance_m_s
        {
            time_to_goal = Some(t_s);
            let text = format!("reached the goal in {t_s:.2} s ({to_goal:.3} m from it at {speed:.3} m/s)");
            Some((NavigationStatus::Reached, text, GovernorStatus::PathEndInReach, true))
        } else if k >= max_steps {
            let text = format!("timeout after {t_s:.1} s, {to_goal:.2} m from the goal");
            Some((NavigationStatus::Timeout, text, GovernorStatus::HoldingNoPath, false))
        } else if let Some(since) = no_path_since
            && t_s - since >= config.run.no_path_timeout_s
        {
            let text = format!(
                "no path to the goal for {:.1} s (planner: {:?}); stopped safely {to_goal:.2} m from the goal",
                t_s - since,
                last_plan_status
            );
            Some((NavigationStatus::NoPath, text, GovernorStatus::HoldingNoPath, false))
        } else {
            None
        };
        if let Some((end_status, text, governor_status, accepted)) = ending {
            status = end_status;
            message = text;
            samples.push(sample(
                t_s,
                &x,
                speed,
                &governor,
                &g,
                0.0,
                dbar,
                &out,
                k_p,
                d_now,
                governor_status,
                accepted,
            ));
            break;
        }

        // The governor, lifting, and the sampled-time guard.
        let t = Timer::start();
        let backup = governor.clone();
        let mut gstep = governor.step(&path, out.safety_margin_m2, dt_c)?;
        let mut applied = out;
        let mut accepted = true;
        if !gstep.status.is_holding() {
            let mut dt_try = dt_c;
            let mut tries = 0;
            loop {
                let candidate = reference_of(&governor)?;
                let td = Timer::start();
                let dbar_c = sensing.sensed(&governor.position())?;
                td.stop(&mut times.distance_s);
                let out_c = match controller.compute(&x, &candidate, Sensing::margin_distance(dbar_c, r)) {
                    Ok(o) => o,
                    Err(e) => {
                        status = NavigationStatus::ControllerError;
                        message = format!(
                            "the controller failed at t = {t_s:.3} s (governor candidate): {e}; stopped there"
                        );
                        break 'steps;
                    }
                };
                if out_c.safety_margin_m2 >= config.safety.accept_margin_m2 {
                    applied = out_c;
                    reference = candidate;
                    if tries > 0 {
                        shortened += 1;
                    }
                    break;
                }
                governor = backup.clone();
                if tries >= config.safety.step_halvings {
                    rejected += 1;
                    accepted = false;
                    break;
                }
                tries += 1;
                dt_try *= 0.5;
                gstep = governor.step(&path, out.safety_margin_m2, dt_try)?;
            }
        }
        t.stop(&mut times.governor_s);
        samples.push(sample(
            t_s,
            &x,
            speed,
            &backup,
            &gstep.projected_goal,
            gstep.local_safe_radius_m,
            dbar,
            &out,
            k_p,
            d_now,
            gstep.status,
            accepted,
        ));
        if let Some(l) = log.as_mut()
            && k.is_multiple_of(log_every)
        {
            let t = Timer::start();
            let s = samples.last().copied();
            if let Some(s) = s {
                l.control(&s, k_p, r)?;
            }
            if k.is_multiple_of(voxels_every) {
                l.voxels(t_s, &sensing.map, &p, config.logging.voxels_radius_m)?;
            }
            t.stop(&mut times.logging_s);
        }

        // Physics with the input held, each step checked against the true world.
        sim.set_input(applied.u())?;
        let mut min_next = f64::INFINITY;
        for _ in 0..n_phys {
            let t = Timer::start();
            sim.step();
            t.stop(&mut times.physics_s);
            let t = Timer::start();
            let q = Point3::from(sim.position_m());
            if !q.iter().all(|c| c.is_finite()) {
                status = NavigationStatus::ControllerError;
                message = format!(
                    "the simulated state is not finite at t = {:.3} s after the input u = {:?}; stopped there",
                    sim.time_s(),
                    applied.u()
                );
                break 'steps;
            }
            let d = world.distance(&q);
            t.stop(&mut times.truth_check_s);
            flown += (q - prev_p).norm();
            prev_p = q;
            min_next = min_next.min(d);
            min_true = min_true.min(d);
            d_now = d;
            if d <= r {
                status = NavigationStatus::Collision;
                message = format!(
                    "collision at t = {:.3} s: d(p, O) = {d:.4} m <= robot radius {r:.3} m at [{:.3}, {:.3}, {:.3}]",
                    sim.time_s(),
                    q.x,
                    q.y,
                    q.z
                );
                if let Some(s) = samples.last_mut() {
                    s.min_true_distance_next_m = min_next;
                }
                break 'steps;
            }
        }
        if let Some(s) = samples.last_mut() {
            s.min_true_distance_next_m = min_next;
        }
        k += 1;
        if k.is_multiple_of(12) {
            bar.set_position((sim.time_s() * 10.0) as u64);
            bar.set_message(format!(
                "{to_goal:6.1} m to goal  dE {:8.4} m^2  {:4.2} m/s",
                out.safety_margin_m2, speed
            ));
        }
    }
    bar.finish_and_clear();
    let wall = loop_start.elapsed().as_secs_f64();

    let mut occupied_voxels = Vec::new();
    for v in sensing.map.occupied_voxels() {
        occupied_voxels.push(sensing.map.voxel_center(v));
    }
    if let Some(l) = log {
        let t = Instant::now();
        l.finish(&sensing.map)?;
        times.logging_s += t.elapsed().as_secs_f64();
    }
    let wall_total = loop_start.elapsed().as_secs_f64().max(wall);
    let sim_time = sim.time_s();
    let (min_de, min_de_t) = samples
        .iter()
        .fold((f64::INFINITY, 0.0), |acc, s| if s.delta_e_m2 < acc.0 { (s.delta_e_m2, s.t_s) } else { acc });
    let negative = samples.iter().filter(|s| s.delta_e_m2 < 0.0).count() as u64;
    let mean_speed = if samples.is_empty() {
        0.0
    } else {
        samples.iter().map(|s| s.speed_m_s).sum::<f64>() / samples.len() as f64
    };
    let max_speed = samples.iter().map(|s| s.speed_m_s).fold(0.0, f64::max);
    let final_goal = (Point3::from(sim.position_m()) - goal).norm();
    let summary = Summary {
        status,
        message,
        scenario: config.name.clone(),
        model: options.model_label.clone(),
        time_to_goal_s: time_to_goal,
        sim_time_s: sim_time,
        path_length_m: flown,
        first_plan_length_m: plans.first().map_or(0.0, |(_, p)| path_length_m(p)),
        straight_line_m: (goal - start).norm(),
        min_clearance_m: min_true - r,
        min_true_distance_m: min_true,
        robot_radius_m: r,
        min_delta_e: min_de,
        min_delta_e_time_s: min_de_t,
        negative_delta_e_steps: negative,
        negative_delta_e_events: events,
        mean_speed_m_s: mean_speed,
        max_speed_m_s: max_speed,
        final_goal_distance_m: final_goal,
        physics_steps: sim.step_count(),
        control_steps: samples.len() as u64,
        scans,
        plans: plans_run,
        plan_failures,
        governor_status_steps: {
            let mut m = std::collections::BTreeMap::new();
            for smp in &samples {
                *m.entry(status_name(smp.governor_status).to_string()).or_insert(0) += 1;
            }
            m
        },
        final_governor_m: {
            let g = governor.position();
            [g.x, g.y, g.z]
        },
        governor_moves_rejected: rejected,
        governor_moves_shortened: shortened,
        occupied_voxels: occupied_voxels.len(),
        map_memory_bytes: sensing.map.memory_bytes(),
        physics_hz: config.rates.physics_hz,
        control_hz: config.rates.control_hz,
        lidar_hz: config.lidar.rate_hz,
        planning_hz: config.rates.planning_hz,
        lidar_rays: config.lidar.rays_per_scan(),
        wall_s: wall_total,
        real_time_factor: sim_time / wall_total.max(1e-12),
        real_time_factor_without_logging: sim_time / (wall_total - times.logging_s).max(1e-12),
        cpu_s: thread_cpu_s() - cpu_start,
        real_time_factor_cpu: sim_time / (thread_cpu_s() - cpu_start).max(1e-12),
        logging: options.mcap_path.is_some(),
        stage_seconds: times,
        outputs_s: 0.0,
    };
    Ok(NavigationResult {
        summary,
        samples,
        plans,
        scan_points,
        occupied_voxels,
        voxel_size_m: config.map.voxel_size_m,
        bounds,
    })
}

fn status_name(s: GovernorStatus) -> &'static str {
    match s {
        GovernorStatus::Tracking => "tracking",
        GovernorStatus::PathEndInReach => "path_end_in_reach",
        GovernorStatus::HoldingNoMargin => "holding_no_margin",
        GovernorStatus::HoldingPathOutOfReach => "holding_path_out_of_reach",
        GovernorStatus::HoldingNoPath => "holding_no_path",
    }
}

#[allow(clippy::too_many_arguments)]
fn sample(
    t_s: f64,
    x: &VelocityState,
    speed: f64,
    governor: &Governor,
    gbar: &Point3<f64>,
    ls_radius: f64,
    dbar: f64,
    out: &ControllerOutput,
    k_p: f64,
    d_true: f64,
    status: GovernorStatus,
    accepted: bool,
) -> ControlSample {
    ControlSample {
        t_s,
        position_m: Point3::from(x.position()),
        rotation: x.rotation(),
        speed_m_s: speed,
        governor_m: governor.position(),
        reference_rotation: governor.rotation(),
        projected_goal_m: *gbar,
        local_safe_radius_m: ls_radius,
        sensed_distance_m: dbar,
        delta_e_m2: out.safety_margin_m2,
        energy_m2: 2.0 * out.desired_hamiltonian_j / k_p,
        true_distance_m: d_true,
        min_true_distance_next_m: f64::INFINITY,
        governor_status: status,
        move_accepted: accepted,
    }
}

fn progress_bar(show: bool, timeout_s: f64) -> indicatif::ProgressBar {
    let visible = show && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = if visible {
        indicatif::ProgressBar::new((timeout_s * 10.0).ceil() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "navigate {bar:30} sim {pos:>5}/{len} ds  {msg}  [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}
