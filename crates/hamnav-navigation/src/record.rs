//! What a navigation run records (the outputs of sections 4 and 5's loop): how it ended
//! ([`NavigationStatus`]), one [`ControlSample`] per control step (the state, the reference in
//! force `x* = l(g, gbar)` of eq. lift_funcs, `dbar`, `Delta E` of eq. pbf and `2 H_d / k_p`),
//! the negative-`Delta E` diagnostics, the compute seconds per stage, and `summary.json`.
//! The loop's sinks (the MCAP log, the plots, the summary) read these types; the loop writes
//! them.

use std::time::Instant;

use hamnav_governor::{Aabb, GovernorStatus};
use nalgebra::{Matrix3, Point3};
use serde::Serialize;
use serde::Serializer;

pub use super::actuation::ActuationSummary;
pub use super::disturbance::DisturbanceSummary;
use super::premises::PremiseSummary;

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
    /// The `cbf-qp` method's barrier QP had no solution: the run stops there, with its outputs.
    QpInfeasible,
    /// With rotor limits, the allocation of the controller's wrench to rotor thrusts failed
    /// (the QP solver gave no solution): the run stops there, with its outputs.
    ActuatorError,
    /// Ctrl-C: the run stopped there, with its outputs.
    Interrupted,
    /// The simulated state left what a flight can reach (not finite, or far beyond any speed,
    /// body rate or place a flight reaches; `navigator::divergence`): a numerical failure of
    /// the closed loop, reported apart from a collision, with its outputs up to there.
    Diverged,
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
            Self::QpInfeasible => "qp_infeasible",
            Self::ActuatorError => "actuator_error",
            Self::Interrupted => "interrupted",
            Self::Diverged => "diverged",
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

/// A stage of the loop, for [`StageTimes::measure`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// [`StageTimes::lidar_s`].
    Lidar,
    /// [`StageTimes::mapping_s`].
    Mapping,
    /// [`StageTimes::distance_s`].
    Distance,
    /// [`StageTimes::planning_s`].
    Planning,
    /// [`StageTimes::governor_s`].
    Governor,
    /// [`StageTimes::control_s`].
    Control,
    /// [`StageTimes::physics_s`].
    Physics,
    /// [`StageTimes::truth_check_s`].
    TruthCheck,
    /// [`StageTimes::logging_s`].
    Logging,
}

impl StageTimes {
    /// Runs `f`, adding its wall time to `stage`.
    pub fn measure<T>(&mut self, stage: Stage, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        *self.slot(stage) += start.elapsed().as_secs_f64();
        out
    }

    fn slot(&mut self, stage: Stage) -> &mut f64 {
        match stage {
            Stage::Lidar => &mut self.lidar_s,
            Stage::Mapping => &mut self.mapping_s,
            Stage::Distance => &mut self.distance_s,
            Stage::Planning => &mut self.planning_s,
            Stage::Governor => &mut self.governor_s,
            Stage::Control => &mut self.control_s,
            Stage::Physics => &mut self.physics_s,
            Stage::TruthCheck => &mut self.truth_check_s,
            Stage::Logging => &mut self.logging_s,
        }
    }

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

/// What the reference did at a control step: the governor's status, or the step guard holding
/// a move the governor made (`summary.json`'s `reference_status_steps`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum StepStatus {
    /// The reference moved towards an interior point of the path.
    Tracking,
    /// The reference moved towards the path's last point.
    PathEndInReach,
    /// `Delta E <= 0`: the governor held.
    HoldingNoMargin,
    /// No path point in the local safe set: the governor held.
    HoldingPathOutOfReach,
    /// No path: the reference held.
    HoldingNoPath,
    /// The governor moved, but the sampled-time guard found the margin at every shortened move
    /// below `safety.accept_margin_m2`: the reference held.
    HoldingStepGuard,
    /// The move passed the margin guard, but with rotor limits its input (at every shortened
    /// move) asks for more than the rotors give: the allocation's deficit beyond the actuation
    /// tolerance breaks Lemma 1's matching, voiding that margin, so the reference held.
    HoldingSaturated,
    /// The run ended at this step (goal reached, timeout or no path): the last sample, the
    /// reference held.
    Ended,
}

impl StepStatus {
    /// The name in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Tracking => "tracking",
            Self::PathEndInReach => "path_end_in_reach",
            Self::HoldingNoMargin => "holding_no_margin",
            Self::HoldingPathOutOfReach => "holding_path_out_of_reach",
            Self::HoldingNoPath => "holding_no_path",
            Self::HoldingStepGuard => "holding_step_guard",
            Self::HoldingSaturated => "holding_saturated",
            Self::Ended => "ended",
        }
    }

    /// Whether the reference held still.
    pub fn is_holding(self) -> bool {
        !matches!(self, Self::Tracking | Self::PathEndInReach)
    }
}

impl From<GovernorStatus> for StepStatus {
    fn from(s: GovernorStatus) -> Self {
        match s {
            GovernorStatus::Tracking => Self::Tracking,
            GovernorStatus::PathEndInReach => Self::PathEndInReach,
            GovernorStatus::HoldingNoMargin => Self::HoldingNoMargin,
            GovernorStatus::HoldingPathOutOfReach => Self::HoldingPathOutOfReach,
            GovernorStatus::HoldingNoPath => Self::HoldingNoPath,
        }
    }
}

impl Serialize for StepStatus {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// Where the map and planning bounds came from (`summary.json`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundsSource {
    /// The scenario's `map.bounds`.
    Scenario,
    /// Unset in the scenario: the world file's declared bounds (the arena), grown by
    /// `map.bounds_margin_m` and floored at `map.ground_z_m` (or the bounds' bottom).
    WorldBounds,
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
    /// What the reference did this step.
    pub status: StepStatus,
    /// Whether the method's move was applied (false: the step guard held it, or the run ended).
    pub move_accepted: bool,
    /// `|u - u_nom|`: how far the method's filter moved the controller's input (0 without a
    /// filter, or when the filter left it alone).
    pub input_correction: f64,
    /// Rotors at a thrust bound this step (0 without rotor limits).
    pub saturated_rotors: u32,
    /// `|f(A t) - f|`: the force the rotors could not make this step, N.
    pub force_deficit_n: f64,
    /// `|tau(A t) - tau|`: the torque the rotors could not make this step, N m.
    pub torque_deficit_n_m: f64,
    /// The sensed bound `dbar` (before the robot radius) at the distance premise's point (the
    /// governor `g` for the reference governor, the robot for the baselines), m.
    pub premise_sensed_m: f64,
    /// The true distance at that point (a measurement, never seen by the navigator), m.
    pub premise_true_m: f64,
    /// The certified quantity's rise over the control period before this step at the same
    /// reference and `dbar` (the hold premise; none at the first step and when a new scan
    /// changed `dbar`), m^2.
    pub hold_rise_m2: Option<f64>,
    /// The bound `B` on that rise over the control period after this step, for the input
    /// applied at this step (charged in `delta_e_m2`; `docs/held-input.md`), m^2.
    pub hold_bound_m2: f64,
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
    /// "reached", "timeout", "collision", "unsafe_start", "no_path", "controller_error", "diverged",
    /// "qp_infeasible", "actuator_error" or "interrupted".
    pub status: NavigationStatus,
    /// A sentence about how the run ended.
    pub message: String,
    /// The scenario's name.
    pub scenario: String,
    /// The safety method: "governor", "direct" or "cbf-qp".
    pub method: String,
    /// "true" or "learned" (or what the caller named the model).
    pub model: String,
    /// The tracking law: "ida-pbc" (the paper's, for a fully actuated robot) or
    /// "underactuated-energy" (the quadrotor's, docs/quadrotor.md).
    pub controller: String,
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
    /// The robot's collision radius, m: the bounding sphere of its collision geometry and
    /// rotor discs (`hamnav_sim::Multirotor::collision_radius_m`).
    pub robot_radius_m: f64,
    /// Which geometry of the URDF sets the collision radius, e.g. "rotor disc of link
    /// `rotor_0` (0.0625 m from the centre of mass)".
    pub robot_radius_source: String,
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
    /// Control steps per reference status ("tracking", "path_end_in_reach", "holding_no_margin",
    /// "holding_path_out_of_reach", "holding_no_path", "holding_step_guard", "ended"; see
    /// [`StepStatus`]).
    pub reference_status_steps: std::collections::BTreeMap<String, u64>,
    /// The governor's final position, m.
    pub final_governor_m: [f64; 3],
    /// Governor moves rejected by the sampled-time guard (the governor held instead).
    pub governor_moves_rejected: u64,
    /// Governor moves applied after shortening the step.
    pub governor_moves_shortened: u64,
    /// Control steps whose input the method's filter changed (the `cbf-qp` barrier QP).
    pub filtered_steps: u64,
    /// The largest `|u - u_nom|` of those changes.
    pub max_input_correction: f64,
    /// What the world generator was asked to place and could not (empty when the world was
    /// built as asked; see [`hamnav_sim::World::shortfalls`]).
    pub world_shortfalls: Vec<hamnav_sim::Shortfall>,
    /// Where the map bounds came from.
    pub map_bounds_source: BoundsSource,
    /// The map and planning bounds, m.
    pub map_bounds_m: [[f64; 3]; 2],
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
    /// Optional outputs (plots, the trace) that could not be written, with why; the run and
    /// its other outputs are complete without them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub output_errors: Vec<String>,
    /// The actuators: rotor limits, saturated steps, worst wrench deficit.
    pub actuation: ActuationSummary,
    /// The disturbances and what they did.
    pub disturbance: DisturbanceSummary,
    /// The premises of the safety certificate, monitored on every control step with the true
    /// world: the distance bound, the held input, the actuation (see [`PremiseSummary`]).
    pub premises: PremiseSummary,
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

/// CPU time of the calling thread, seconds (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`; NaN where
/// that clock is not available).
pub(crate) fn thread_cpu_s() -> f64 {
    cpu_clock_s(3)
}

/// CPU time of the whole process (every thread), seconds
/// (`clock_gettime(CLOCK_PROCESS_CPUTIME_ID)`; NaN where that clock is not available).
pub fn process_cpu_s() -> f64 {
    cpu_clock_s(2)
}

fn cpu_clock_s(clock: i32) -> f64 {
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
        let mut ts = Timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `ts` is a valid, writable timespec (the 64-bit Linux layout); libc is linked
        // by std.
        if unsafe { clock_gettime(clock, &mut ts) } == 0 {
            return ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        }
    }
    let _ = clock;
    f64::NAN
}
