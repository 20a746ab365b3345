//! The closed navigation loop of sections 4 and 5 (Fig. 1a) as parts: a [`Navigator`] whose
//! state is one struct and whose stages are named methods, run by `step()`:
//! `sense` (the LiDAR at its rate) -> `map` (occupancy map, scan distance field) -> `plan` (A*
//! from the reference position) -> `margin` (`dbar` and the controller at the reference in
//! force: `Delta E` of eq. pbf) -> `reference` (the safety method moves the reference) ->
//! `record` (the sample, the MCAP log) -> `physics` (the true hexarotor at the physics rate with
//! the input held, each step checked against the true world).
//!
//! The safety method is behind [`SafetyMethod`], so every method shares the same sensing,
//! planning, physics, safety check and outputs. The navigator knows the world only through the
//! LiDAR's points: the plant ([`Plant`]: hamnav's simulator or another project's) owns the
//! world, and its true distance serves the truth check `d(p, O) > r` at every physics step, the
//! premise monitors and the diagnostics of a negative-`Delta E` step.
//!
//! # The safety margin with a robot of radius r
//!
//! The paper's robot is a point. With `dbar(g, O)` the conservative sensed distance from the
//! reference (the minimum of the current scan's and the accumulated map's lower bounds,
//! truncated at `beta`, less a range-noise margin), the loop uses `dbar_r = max(dbar - r, 0)`:
//! `Delta E = dbar_r^2 - 2 H_d / k_p`. Proposition 1 then keeps
//! `|p(t) - g| <= sqrt(2 H_d / k_p) <= dbar_r`, so `d(p, O) >= d(g, O) - |p - g| >= r`: the
//! robot's collision sphere stays clear.
//!
//! # Sampled time
//!
//! The input is held over each control period, so the certified quantity (`2 H_d / k_p`, or
//! the robust or cascade radius squared) can rise a little over it: the tracking law charges
//! each output's margin the bound `B` of `docs/held-input.md` on that rise
//! (`Delta E - B`), so a margin `>= 0` covers the whole period; the hold premise monitor
//! checks each period's rise against the `B` charged for it. Otherwise the margin changes
//! only when a new scan changes `dbar`. The logged `Delta E` is the margin of the reference in
//! force at each control step, before the method moves it.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Result;
use hamnav_governor::{Aabb, PlanStatus, Planner, path_clear, path_length_m};
use hamnav_hamiltonian::{HamiltonianModel, VelocityState};
use hamnav_sim::{Scan, Shortfall};
use nalgebra::Point3;

use super::actuation::{Actuation, ActuationSummary};
use super::config::ScenarioConfig;
use super::disturbance::{DisturbanceSummary, Disturbances};
use super::flow::{End, Flow};
use super::input::Input;
use super::law::{LawOutput, TrackingLaw};
use super::method::{ReferenceStep, SafetyMethod, StepContext};
use super::plant::Plant;
use super::premises::{PremiseSummary, Premises};
use super::record::{
    BoundsSource, ControlSample, MAX_NEGATIVE_EVENTS, NavigationResult, NavigationStatus, NegativeDeltaE,
    Stage, StageTimes, StepStatus, Summary, thread_cpu_s,
};
use super::recorder::{Progress, Recorder};
use super::sensing::Sensing;

/// Steps per period of each rate of the loop.
pub(crate) struct Cadence {
    /// Physics steps per control step.
    pub(crate) physics_per_control: u64,
    /// Control steps per LiDAR scan.
    pub(crate) control_per_scan: u64,
    /// Control steps per periodic replan.
    pub(crate) control_per_plan: u64,
    /// The control period, s.
    pub(crate) dt_s: f64,
    /// The last control step before `timeout`.
    pub(crate) max_steps: u64,
    /// Control steps per local-voxel message of the log.
    pub(crate) control_per_voxels: u64,
    /// Control steps per logged control sample.
    pub(crate) control_per_log: u64,
}

impl Cadence {
    pub(crate) fn new(config: &ScenarioConfig) -> Result<Self> {
        let hz = config.rates.control_hz;
        Ok(Self {
            physics_per_control: config.physics_steps_per_control()?,
            control_per_scan: config.control_steps_per_scan()?,
            control_per_plan: ((hz / config.rates.planning_hz).round() as u64).max(1),
            dt_s: 1.0 / hz,
            max_steps: (config.run.timeout_s * hz).ceil() as u64,
            control_per_voxels: ((config.logging.voxels_period_s * hz).round() as u64).max(1),
            control_per_log: ((hz / config.logging.rate_hz).round() as u64).max(1),
        })
    }
}

/// The path and the planner's bookkeeping.
pub(crate) struct Planning {
    planner: Planner,
    path: Vec<Point3<f64>>,
    plans: Vec<(f64, Vec<Point3<f64>>)>,
    runs: u64,
    failures: u64,
    no_path_since: Option<f64>,
    last_status: PlanStatus,
    replan_now: bool,
}

impl Planning {
    pub(crate) fn new(planner: Planner) -> Self {
        Self {
            planner,
            path: Vec::new(),
            plans: Vec::new(),
            runs: 0,
            failures: 0,
            no_path_since: None,
            last_status: PlanStatus::Found,
            replan_now: true,
        }
    }
}

/// What the run has seen so far (the minima and counters of `summary.json`).
pub(crate) struct RunStats {
    scans: u64,
    min_true_m: f64,
    d_now_m: f64,
    flown_m: f64,
    prev_p: Point3<f64>,
    rejected: u64,
    shortened: u64,
    filtered: u64,
    time_to_goal_s: Option<f64>,
    events: Vec<NegativeDeltaE>,
    prev_dbar_m: f64,
    /// The certified quantity (`energy_m2`) of the output applied at the previous control
    /// step and the bound on its rise over the hold (`hold_bound_m2`), for the hold premise
    /// (none before the first).
    prev_applied_energy_m2: Option<(f64, f64)>,
    premises: Premises,
}

/// The margin of the reference in force at a control step.
struct Margin {
    /// The state the navigator sees (the truth, or the estimate under state noise).
    x: VelocityState,
    /// The true position and speed (for the record).
    p: Point3<f64>,
    speed_m_s: f64,
    dbar_m: f64,
    out: LawOutput,
    /// The distance premise's point: the sensed bound and the true distance there, m.
    premise_sensed_m: f64,
    premise_true_m: f64,
    /// The certified quantity's rise over the period that just ended (none when a new scan
    /// changed `dbar`, or at the first step), m^2.
    hold_rise_m2: Option<f64>,
}

/// The navigation loop's state: the plant (simulator, LiDAR), the navigator (sensing, planning,
/// controller, safety method) and the sinks (samples, MCAP log, statistics, stage times).
pub(crate) struct Navigator<'a, M: HamiltonianModel> {
    config: &'a ScenarioConfig,
    robot_radius_m: f64,
    robot_radius_source: String,
    goal: Point3<f64>,
    bounds: Aabb,
    bounds_source: BoundsSource,
    model_label: String,
    method_name: &'static str,
    stop: Option<&'static AtomicBool>,
    cadence: Cadence,
    // The plant.
    plant: Box<dyn Plant + 'a>,
    actuation: Actuation,
    disturbances: Disturbances,
    scan: Scan,
    // The navigator.
    sensing: Sensing,
    planning: Planning,
    controller: TrackingLaw<M>,
    method: Box<dyn SafetyMethod<M> + 'a>,
    // The sinks.
    samples: Vec<ControlSample>,
    scan_points: Vec<Point3<f64>>,
    recorder: &'a mut dyn Recorder,
    logging: bool,
    stats: RunStats,
    times: StageTimes,
    k: u64,
    loop_start: Instant,
    cpu_start_s: f64,
}

/// The parts a navigator is built from (see `runner.rs`).
pub(crate) struct Parts<'a, M: HamiltonianModel> {
    pub(crate) config: &'a ScenarioConfig,
    pub(crate) robot_radius_m: f64,
    pub(crate) robot_radius_source: String,
    pub(crate) bounds: Aabb,
    pub(crate) bounds_source: BoundsSource,
    pub(crate) method_name: &'static str,
    pub(crate) stop: Option<&'static AtomicBool>,
    pub(crate) model_label: String,
    pub(crate) plant: Box<dyn Plant + 'a>,
    pub(crate) actuation: Actuation,
    pub(crate) disturbances: Disturbances,
    pub(crate) scan: Scan,
    pub(crate) sensing: Sensing,
    pub(crate) planner: Planner,
    pub(crate) controller: TrackingLaw<M>,
    pub(crate) method: Box<dyn SafetyMethod<M> + 'a>,
    pub(crate) recorder: &'a mut dyn Recorder,
    pub(crate) times: StageTimes,
    pub(crate) loop_start: Instant,
    pub(crate) cpu_start_s: f64,
    /// The true distance at the start, m.
    pub(crate) d0_m: f64,
    /// `dbar` at the start, m.
    pub(crate) dbar0_m: f64,
}

impl<'a, M: HamiltonianModel> Navigator<'a, M> {
    /// A navigator after the first scan, at a start that passed the checks of Theorem 1.
    pub(crate) fn new(parts: Parts<'a, M>) -> Result<Self> {
        let config = parts.config;
        let cadence = Cadence::new(config)?;
        let scan_points = parts.scan.points.iter().step_by(4).copied().collect();
        let start = config.start_m();
        let premise_point = if parts.method.bound_at_reference() { "governor" } else { "robot" };
        Ok(Self {
            config,
            robot_radius_m: parts.robot_radius_m,
            robot_radius_source: parts.robot_radius_source,
            goal: config.goal_m(),
            bounds: parts.bounds,
            bounds_source: parts.bounds_source,
            method_name: parts.method_name,
            stop: parts.stop,
            model_label: parts.model_label,
            plant: parts.plant,
            actuation: parts.actuation,
            disturbances: parts.disturbances,
            scan: parts.scan,
            sensing: parts.sensing,
            planning: Planning::new(parts.planner),
            controller: parts.controller,
            method: parts.method,
            samples: Vec::with_capacity(cadence.max_steps.min(1 << 20) as usize),
            scan_points,
            logging: parts.recorder.logs(),
            recorder: parts.recorder,
            stats: RunStats {
                scans: 1,
                min_true_m: parts.d0_m,
                d_now_m: parts.d0_m,
                flown_m: 0.0,
                prev_p: start,
                rejected: 0,
                shortened: 0,
                filtered: 0,
                time_to_goal_s: None,
                events: Vec::new(),
                prev_dbar_m: parts.dbar0_m,
                prev_applied_energy_m2: None,
                premises: Premises::new(
                    premise_point,
                    config.beta_m(),
                    if config.safety.distance.carving().is_some() { config.start.free_radius_m } else { 0.0 },
                    parts.d0_m,
                ),
            },
            times: parts.times,
            k: 0,
            loop_start: parts.loop_start,
            cpu_start_s: parts.cpu_start_s,
            cadence,
        })
    }

    /// Runs the loop to its end and returns what it produced.
    pub(crate) fn run(mut self) -> Result<NavigationResult> {
        let end = loop {
            if let ControlFlow::Break(end) = self.step()? {
                break end;
            }
        };
        self.finish(end)
    }

    /// One control step: every stage in order. Breaks with how the run ended.
    fn step(&mut self) -> Result<Flow<()>> {
        let t_s = self.plant.time_s();
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            let message =
                format!("interrupted (Ctrl-C) at t = {t_s:.2} s; the outputs hold the run up to there");
            return Ok(ControlFlow::Break(End { status: NavigationStatus::Interrupted, message }));
        }
        let new_scan = self.k > 0 && self.k.is_multiple_of(self.cadence.control_per_scan);
        if new_scan {
            self.sense(t_s);
            self.map(t_s)?;
        }
        self.plan(t_s)?;
        let margin = match self.margin(t_s, new_scan)? {
            ControlFlow::Continue(m) => m,
            ControlFlow::Break(end) => return Ok(ControlFlow::Break(end)),
        };
        if let Some(end) = self.ending(t_s, &margin) {
            return Ok(ControlFlow::Break(end));
        }
        let (g_in_force, r_in_force) =
            (self.method.position(), self.controller.tracked_rotation(&self.method.rotation()));
        let (step, nominal, input) = match self.reference(t_s, &margin)? {
            ControlFlow::Continue(s) => s,
            ControlFlow::Break(end) => return Ok(ControlFlow::Break(end)),
        };
        let applied = match self.actuation.apply(t_s, &input) {
            Ok(w) => w,
            Err(e) => {
                let message = super::actuation::failure_message(e)?;
                return Ok(ControlFlow::Break(End { status: NavigationStatus::ActuatorError, message }));
            }
        };
        let allocation = self.actuation.last();
        if let Some(a) = allocation {
            self.stats.premises.actuation(t_s, a.force_deficit_n, a.torque_deficit_n_m);
        }
        self.stats.prev_applied_energy_m2 = Some((step.applied.energy_m2, step.applied.hold_bound_m2));
        self.record(ControlSample {
            t_s,
            position_m: margin.p,
            rotation: margin.x.rotation(),
            speed_m_s: margin.speed_m_s,
            governor_m: g_in_force,
            reference_rotation: r_in_force,
            projected_goal_m: step.projected_goal_m,
            local_safe_radius_m: step.local_safe_radius_m,
            sensed_distance_m: margin.dbar_m,
            delta_e_m2: margin.out.safety_margin_m2,
            energy_m2: margin.out.energy_m2,
            true_distance_m: self.stats.d_now_m,
            min_true_distance_next_m: f64::INFINITY,
            status: step.status,
            move_accepted: step.accepted,
            input_correction: input.distance(&nominal),
            saturated_rotors: allocation.map_or(0, |a| a.saturated_rotors as u32),
            force_deficit_n: allocation.map_or(0.0, |a| a.force_deficit_n),
            torque_deficit_n_m: allocation.map_or(0.0, |a| a.torque_deficit_n_m),
            premise_sensed_m: margin.premise_sensed_m,
            premise_true_m: margin.premise_true_m,
            hold_rise_m2: margin.hold_rise_m2,
            hold_bound_m2: step.applied.hold_bound_m2,
        })?;
        if let ControlFlow::Break(end) = self.physics(&applied)? {
            return Ok(ControlFlow::Break(end));
        }
        self.k += 1;
        if self.k.is_multiple_of(12) {
            self.recorder.progress(&Progress {
                t_s: self.plant.time_s(),
                timeout_s: self.config.run.timeout_s,
                to_goal_m: (margin.p - self.goal).norm(),
                delta_e_m2: margin.out.safety_margin_m2,
                speed_m_s: margin.speed_m_s,
            });
        }
        Ok(ControlFlow::Continue(()))
    }

    /// `sense`: a LiDAR scan from the true pose (the plant's sensor).
    fn sense(&mut self, t_s: f64) {
        let (plant, scan) = (&mut self.plant, &mut self.scan);
        self.times.measure(Stage::Lidar, || plant.scan_into(t_s, scan));
    }

    /// `map`: the scan into the map and the scan distance field; logs it; flags a replan when
    /// it blocks the current path.
    fn map(&mut self, t_s: f64) -> Result<()> {
        let (sensing, scan) = (&mut self.sensing, &self.scan);
        self.times.measure(Stage::Mapping, || sensing.insert(scan))?;
        self.stats.scans += 1;
        if self.stats.scans.is_multiple_of(10) && self.scan_points.len() < 400_000 {
            self.scan_points.extend(self.scan.points.iter().step_by(4).copied());
        }
        if self.logging && self.stats.scans.is_multiple_of(u64::from(self.config.logging.lidar_every)) {
            let (l, points) = (&mut self.recorder, &self.scan.points);
            self.times.measure(Stage::Logging, || l.scan(t_s, points))?;
        }
        let (planning, map, unknown) = (&mut self.planning, &self.sensing.map, self.config.planner.unknown);
        self.times.measure(Stage::Planning, || {
            if !planning.path.is_empty() && !path_clear(map, &planning.path, unknown) {
                planning.replan_now = true;
            }
        });
        Ok(())
    }

    /// `plan`: A* from the reference position, periodically and when the path is blocked.
    fn plan(&mut self, t_s: f64) -> Result<()> {
        let planning = &mut self.planning;
        if !(planning.replan_now || self.k.is_multiple_of(self.cadence.control_per_plan)) {
            return Ok(());
        }
        planning.replan_now = false;
        let from = self.method.position();
        let (planner, map, goal) = (&mut planning.planner, &self.sensing.map, &self.goal);
        let plan = self.times.measure(Stage::Planning, || planner.plan(map, &from, goal))?;
        planning.runs += 1;
        planning.last_status = plan.status;
        if plan.status == PlanStatus::Found {
            planning.path = plan.path;
            planning.no_path_since = None;
            if self.logging {
                let (l, path) = (&mut self.recorder, &planning.path);
                self.times.measure(Stage::Logging, || l.path(t_s, path))?;
            }
            planning.plans.push((t_s, planning.path.clone()));
        } else {
            planning.failures += 1;
            planning.no_path_since.get_or_insert(t_s);
        }
        Ok(())
    }

    /// `margin`: `dbar` at the reference in force and the controller there (`Delta E`); lists
    /// a negative margin with what the navigator and the true world knew.
    fn margin(&mut self, t_s: f64, new_scan: bool) -> Result<Flow<Margin>> {
        let g = self.method.position();
        let sensing = &self.sensing;
        let dbar = self.times.measure(Stage::Distance, || sensing.sensed(&g))?;
        let truth = *self.plant.state();
        let x = self.disturbances.estimate(&truth);
        let d = Sensing::margin_distance(dbar, self.robot_radius_m);
        let (controller, reference) = (&mut self.controller, self.method.reference());
        let computed = self.times.measure(Stage::Control, || controller.compute(&x, reference, d));
        let out = match computed {
            Ok(o) => o,
            Err(e) => {
                let message = format!(
                    "the controller failed at t = {t_s:.3} s at [{:.3}, {:.3}, {:.3}]: {e}; stopped there",
                    x.position()[0],
                    x.position()[1],
                    x.position()[2]
                );
                return Ok(ControlFlow::Break(End { status: NavigationStatus::ControllerError, message }));
            }
        };
        if out.safety_margin_m2 < 0.0 && self.stats.events.len() < MAX_NEGATIVE_EVENTS {
            let (scan_d, map_d) = self.sensing.parts(&g)?;
            self.stats.events.push(NegativeDeltaE {
                t_s,
                delta_e_m2: out.safety_margin_m2,
                governor_m: [g.x, g.y, g.z],
                sensed_distance_m: dbar,
                previous_sensed_distance_m: self.stats.prev_dbar_m,
                scan_distance_m: scan_d.distance_m,
                map_distance_m: map_d.distance_m,
                true_governor_distance_m: self.plant.true_distance_m(&g),
                new_scan,
            });
        }
        self.stats.prev_dbar_m = dbar;
        // The premises, measured with the true world (never seen by the navigator).
        let p = Point3::from(truth.position());
        let (premise_sensed_m, premise_point) = if self.method.bound_at_reference() {
            (dbar, g)
        } else {
            let sensing = &self.sensing;
            (self.times.measure(Stage::Distance, || sensing.sensed(&p))?, p)
        };
        let plant = &self.plant;
        let premise_true_m = self.times.measure(Stage::TruthCheck, || plant.true_distance_m(&premise_point));
        self.stats.premises.distance(t_s, premise_sensed_m, premise_true_m);
        // The reference in force is the one applied at the previous step; without a new scan
        // its dbar is unchanged too. The premise: the rise stayed within the bound the margin
        // was charged for it.
        let applied = self.stats.prev_applied_energy_m2.filter(|_| !new_scan);
        let hold_rise_m2 = applied.map(|(before, _)| out.energy_m2 - before);
        if let (Some(rise), Some((_, bound))) = (hold_rise_m2, applied) {
            self.stats.premises.hold(t_s, rise - bound);
        }
        Ok(ControlFlow::Continue(Margin {
            p,
            speed_m_s: truth.zeta.fixed_rows::<3>(0).norm(),
            x,
            dbar_m: dbar,
            out,
            premise_sensed_m,
            premise_true_m,
            hold_rise_m2,
        }))
    }

    /// The end checks (goal reached, timeout, no path for too long), on the state the navigator
    /// sees: an ending run records one last sample at the held reference.
    fn ending(&mut self, t_s: f64, m: &Margin) -> Option<End> {
        let to_goal = (Point3::from(m.x.position()) - self.goal).norm();
        let speed_m_s = m.x.zeta.fixed_rows::<3>(0).norm();
        let goal = &self.config.goal;
        let (status, message) = if to_goal <= goal.position_tolerance_m
            && speed_m_s <= goal.velocity_tolerance_m_s
        {
            self.stats.time_to_goal_s = Some(t_s);
            let text =
                format!("reached the goal in {t_s:.2} s ({to_goal:.3} m from it at {speed_m_s:.3} m/s)");
            (NavigationStatus::Reached, text)
        } else if self.k >= self.cadence.max_steps {
            let text = format!("timeout after {t_s:.1} s, {to_goal:.2} m from the goal");
            (NavigationStatus::Timeout, text)
        } else if let Some(since) = self.planning.no_path_since
            && t_s - since >= self.config.run.no_path_timeout_s
        {
            let text = format!(
                "no path to the goal for {:.1} s (planner: {:?}); stopped safely {to_goal:.2} m from the goal",
                t_s - since,
                self.planning.last_status
            );
            (NavigationStatus::NoPath, text)
        } else {
            return None;
        };
        let g = self.method.position();
        self.samples.push(ControlSample {
            t_s,
            position_m: m.p,
            rotation: m.x.rotation(),
            speed_m_s: m.speed_m_s,
            governor_m: g,
            reference_rotation: self.controller.tracked_rotation(&self.method.rotation()),
            projected_goal_m: g,
            local_safe_radius_m: 0.0,
            sensed_distance_m: m.dbar_m,
            delta_e_m2: m.out.safety_margin_m2,
            energy_m2: m.out.energy_m2,
            true_distance_m: self.stats.d_now_m,
            min_true_distance_next_m: f64::INFINITY,
            status: StepStatus::Ended,
            move_accepted: false,
            input_correction: 0.0,
            saturated_rotors: 0,
            force_deficit_n: 0.0,
            torque_deficit_n_m: 0.0,
            premise_sensed_m: m.premise_sensed_m,
            premise_true_m: m.premise_true_m,
            hold_rise_m2: m.hold_rise_m2,
            hold_bound_m2: m.out.hold_bound_m2,
        });
        Some(End { status, message })
    }

    /// `reference` and `filter`: the safety method moves the reference, and may filter the
    /// input the controller computed for it (timed as the governor stage, less the distance
    /// queries it makes).
    fn reference(&mut self, t_s: f64, m: &Margin) -> Result<Flow<(ReferenceStep, Input, Input)>> {
        let start = Instant::now();
        let distance_before = self.times.distance_s;
        let mut ctx = StepContext {
            t_s,
            dt_s: self.cadence.dt_s,
            x: &m.x,
            path: &self.planning.path,
            path_id: self.planning.plans.len() as u64,
            in_force: &m.out,
            controller: &mut self.controller,
            sensing: &self.sensing,
            robot_radius_m: self.robot_radius_m,
            times: &mut self.times,
            actuation: &self.actuation,
        };
        let flow = match self.method.update_reference(&mut ctx)? {
            ControlFlow::Continue(step) => {
                let nominal = step.applied.input;
                match self.method.filter_input(&mut ctx, &nominal)? {
                    ControlFlow::Continue(input) => ControlFlow::Continue((step, nominal, input)),
                    ControlFlow::Break(end) => ControlFlow::Break(end),
                }
            }
            ControlFlow::Break(end) => ControlFlow::Break(end),
        };
        self.times.governor_s += start.elapsed().as_secs_f64() - (self.times.distance_s - distance_before);
        if let ControlFlow::Continue((step, nominal, input)) = &flow {
            self.stats.rejected += u64::from(!step.accepted);
            self.stats.shortened += u64::from(step.shortened);
            self.stats.filtered += u64::from(input != nominal);
        }
        Ok(flow)
    }

    /// `record`: the control sample, and the MCAP log at its rate.
    fn record(&mut self, sample: ControlSample) -> Result<()> {
        self.samples.push(sample);
        if !self.logging {
            return Ok(());
        }
        let l = &mut self.recorder;
        if !self.k.is_multiple_of(self.cadence.control_per_log) {
            // Every saturated step is logged, so the log shows where the thrust saturated.
            if let Some(a) = self.actuation.last().filter(|a| a.is_saturated()) {
                self.times.measure(Stage::Logging, || l.actuation(sample.t_s, a))?;
            }
            return Ok(());
        }
        let r = self.robot_radius_m;
        let voxels = self.k.is_multiple_of(self.cadence.control_per_voxels);
        let (map, radius) = (&self.sensing.map, self.config.logging.voxels_radius_m);
        let allocation = self.actuation.last();
        self.times.measure(Stage::Logging, || {
            l.control(&sample, r)?;
            if let Some(a) = allocation {
                l.actuation(sample.t_s, a)?;
            }
            if voxels {
                l.voxels(sample.t_s, map, &sample.position_m, radius)?;
            }
            Ok(())
        })
    }

    /// `physics` and `check`: the true dynamics with the actuators' wrench held for one control
    /// period (plus the wind, and the payload from its time on), each physics step checked
    /// against the true world (`d(p, O) > r`).
    fn physics(&mut self, applied: &Input) -> Result<Flow<()>> {
        self.plant.set_input(applied.as_slice())?;
        let r = self.robot_radius_m;
        let mut min_next = f64::INFINITY;
        let mut end = None;
        let mut finite = true;
        for _ in 0..self.cadence.physics_per_control {
            if let Some(body) = self.disturbances.payload_due(self.plant.time_s()) {
                self.plant.replace_body(body)?;
            }
            if self.disturbances.has_wind() {
                let mut u = *applied;
                self.disturbances.add_wind(&self.plant.state().rotation(), &mut u.values[..u.len]);
                self.plant.set_input(u.as_slice())?;
            }
            let plant = &mut self.plant;
            self.times.measure(Stage::Physics, || plant.step())?;
            let (plant, bounds) = (&self.plant, &self.bounds);
            let checked = self.times.measure(Stage::TruthCheck, || {
                let x = plant.state();
                let q = Point3::from(x.position());
                match divergence(x, bounds) {
                    None => Ok((q, plant.true_distance_m(&q))),
                    Some(why) => Err(why),
                }
            });
            let (q, d) = match checked {
                Ok(qd) => qd,
                Err(why) => {
                    finite = false;
                    end = Some(End {
                        status: NavigationStatus::Diverged,
                        message: format!(
                            "the simulated state diverged at t = {:.3} s ({why}) after the input u = {:?}; stopped there",
                            self.plant.time_s(),
                            applied.as_slice()
                        ),
                    });
                    break;
                }
            };
            let s = &mut self.stats;
            s.flown_m += (q - s.prev_p).norm();
            s.prev_p = q;
            min_next = min_next.min(d);
            s.min_true_m = s.min_true_m.min(d);
            s.d_now_m = d;
            if d <= r {
                end = Some(End {
                    status: NavigationStatus::Collision,
                    message: format!(
                        "collision at t = {:.3} s: d(p, O) = {d:.4} m <= robot radius {r:.3} m at [{:.3}, {:.3}, {:.3}]",
                        self.plant.time_s(),
                        q.x,
                        q.y,
                        q.z
                    ),
                });
                break;
            }
        }
        // A state that is not finite leaves the sample's next-step distance unknown.
        if let Some(s) = self.samples.last_mut()
            && finite
        {
            s.min_true_distance_next_m = min_next;
        }
        Ok(end.map_or(ControlFlow::Continue(()), ControlFlow::Break))
    }

    /// Closes the log and assembles the result.
    fn finish(self, end: End) -> Result<NavigationResult> {
        let mut times = self.times;
        let wall = self.loop_start.elapsed().as_secs_f64();
        let occupied_voxels: Vec<Point3<f64>> = self
            .sensing
            .map
            .occupied_voxels()
            .into_iter()
            .map(|v| self.sensing.map.voxel_center(v))
            .collect();
        // The final map is stamped at the end of the flight, when it was complete.
        let (map, t_end_s) = (&self.sensing.map, self.plant.time_s());
        if self.logging {
            times.measure(Stage::Logging, || self.recorder.finish(t_end_s, map))?;
        } else {
            self.recorder.finish(t_end_s, map)?;
        }
        let shortfalls = self.plant.world().map_or_else(Vec::new, |w| w.shortfalls().to_vec());
        let facts = RunFacts {
            config: self.config,
            world_shortfalls: &shortfalls,
            method: self.method_name,
            model: &self.model_label,
            controller: self.controller.name(),
            robot_radius_m: self.robot_radius_m,
            robot_radius_source: &self.robot_radius_source,
            bounds: self.bounds,
            bounds_source: self.bounds_source,
        };
        let flown = Flown {
            stats: self.stats,
            planning: self.planning,
            samples: self.samples,
            scan_points: self.scan_points,
            occupied_voxels,
            sim_time_s: self.plant.time_s(),
            final_position_m: Point3::from(self.plant.state().position()),
            physics_steps: self.plant.physics_steps(),
            map_memory_bytes: self.sensing.map.memory_bytes(),
            governor_m: self.method.position(),
            wall_s: self.loop_start.elapsed().as_secs_f64().max(wall),
            cpu_s: thread_cpu_s() - self.cpu_start_s,
            logging: self.logging,
            times,
            actuation: self.actuation.summary(),
            disturbance: self.disturbances.summary(),
        };
        Ok(result(&facts, end, Measured::Flown(Box::new(flown))))
    }
}

/// A speed no flight of a multirotor reaches: beyond it the simulated state has diverged, m/s.
pub const DIVERGED_SPEED_M_S: f64 = 100.0;
/// A body rate beyond which the simulated state has diverged, rad/s.
pub const DIVERGED_RATE_RAD_S: f64 = 1000.0;
/// How far outside the map bounds the robot may get before its state counts as diverged, m.
pub const DIVERGED_OUTSIDE_BOUNDS_M: f64 = 100.0;

/// Why the state `x` has left what a flight can reach (not finite, faster than
/// [`DIVERGED_SPEED_M_S`], turning faster than [`DIVERGED_RATE_RAD_S`], or farther than
/// [`DIVERGED_OUTSIDE_BOUNDS_M`] outside `bounds`), if it has: such a state is a numerical
/// failure, not a flight, and its distance to the world means nothing.
pub(crate) fn divergence(x: &VelocityState, bounds: &Aabb) -> Option<String> {
    let p = x.position();
    if !(p.iter().all(|c| c.is_finite())
        && x.zeta.iter().all(|c| c.is_finite())
        && x.q.iter().all(|c| c.is_finite()))
    {
        return Some("not finite".into());
    }
    let (speed, rate) = (x.zeta.fixed_rows::<3>(0).norm(), x.zeta.fixed_rows::<3>(3).norm());
    if speed > DIVERGED_SPEED_M_S {
        return Some(format!("speed {speed:.3e} m/s > {DIVERGED_SPEED_M_S} m/s"));
    }
    if rate > DIVERGED_RATE_RAD_S {
        return Some(format!("body rate {rate:.3e} rad/s > {DIVERGED_RATE_RAD_S} rad/s"));
    }
    let outside = (0..3).map(|k| (bounds.min_m[k] - p[k]).max(p[k] - bounds.max_m[k])).fold(0.0, f64::max);
    if outside > DIVERGED_OUTSIDE_BOUNDS_M {
        return Some(format!(
            "at [{:.3e}, {:.3e}, {:.3e}], {outside:.3e} m outside the map bounds",
            p[0], p[1], p[2]
        ));
    }
    None
}

/// What a run's summary says whether or not the loop ran: the scenario and the setup.
pub(crate) struct RunFacts<'a> {
    pub(crate) config: &'a ScenarioConfig,
    /// What the simulated world's generator could not place (none without a simulated world).
    pub(crate) world_shortfalls: &'a [Shortfall],
    pub(crate) method: &'a str,
    pub(crate) model: &'a str,
    pub(crate) controller: &'a str,
    pub(crate) robot_radius_m: f64,
    pub(crate) robot_radius_source: &'a str,
    pub(crate) bounds: Aabb,
    pub(crate) bounds_source: BoundsSource,
}

/// What the loop measured, as it ends.
pub(crate) struct Flown {
    stats: RunStats,
    planning: Planning,
    samples: Vec<ControlSample>,
    scan_points: Vec<Point3<f64>>,
    occupied_voxels: Vec<Point3<f64>>,
    sim_time_s: f64,
    final_position_m: Point3<f64>,
    physics_steps: u64,
    map_memory_bytes: usize,
    governor_m: Point3<f64>,
    wall_s: f64,
    cpu_s: f64,
    logging: bool,
    times: StageTimes,
    actuation: ActuationSummary,
    disturbance: DisturbanceSummary,
}

/// A run refused before the loop: what it measured at the start.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Before {
    /// The true distance at the start, m.
    pub(crate) d0_m: f64,
    /// Where the distance premise would have been monitored ("governor" or "robot").
    pub(crate) premise_point: &'static str,
    /// `Delta E(x0)`, m^2, when the controller computed it (NaN otherwise).
    pub(crate) min_delta_e: f64,
    /// Scans taken (the first, when the start was refused only after it).
    pub(crate) scans: u64,
}

/// What a result is made of beyond its [`RunFacts`].
pub(crate) enum Measured {
    /// A run refused before the loop.
    Before(Before),
    /// The loop ran.
    Flown(Box<Flown>),
}

/// A run's result: the one place its [`Summary`] is written, each field for a run that flew
/// and for one that did not (a new field is one line here).
pub(crate) fn result(facts: &RunFacts<'_>, end: End, measured: Measured) -> NavigationResult {
    let config = facts.config;
    let (start, goal) = (config.start_m(), config.goal_m());
    // (`b` says nothing of a run that flew: its own measurements are in `f`.)
    let (f, b) = match measured {
        Measured::Flown(f) => {
            (Some(*f), Before { d0_m: f64::NAN, premise_point: "", min_delta_e: f64::NAN, scans: 0 })
        }
        Measured::Before(b) => (None, b),
    };
    let samples: &[ControlSample] = f.as_ref().map_or(&[], |f| &f.samples);
    let min_true_m = f.as_ref().map_or(b.d0_m, |f| f.stats.min_true_m);
    let sim_time = f.as_ref().map_or(0.0, |f| f.sim_time_s);
    let (min_de, min_de_t) = samples
        .iter()
        .fold((f64::INFINITY, 0.0), |acc, s| if s.delta_e_m2 < acc.0 { (s.delta_e_m2, s.t_s) } else { acc });
    let mut reference_status_steps = std::collections::BTreeMap::new();
    for s in samples {
        *reference_status_steps.entry(s.status.as_str().to_string()).or_insert(0) += 1;
    }
    let summary = Summary {
        status: end.status,
        message: end.message,
        scenario: config.name.clone(),
        method: facts.method.to_string(),
        model: facts.model.to_string(),
        controller: facts.controller.to_string(),
        time_to_goal_s: f.as_ref().and_then(|f| f.stats.time_to_goal_s),
        sim_time_s: sim_time,
        path_length_m: f.as_ref().map_or(0.0, |f| f.stats.flown_m),
        first_plan_length_m: f
            .as_ref()
            .map_or(0.0, |f| f.planning.plans.first().map_or(0.0, |(_, p)| path_length_m(p))),
        straight_line_m: (goal - start).norm(),
        min_clearance_m: min_true_m - facts.robot_radius_m,
        min_true_distance_m: min_true_m,
        robot_radius_m: facts.robot_radius_m,
        robot_radius_source: facts.robot_radius_source.to_string(),
        min_delta_e: f.as_ref().map_or(b.min_delta_e, |_| min_de),
        min_delta_e_time_s: min_de_t,
        negative_delta_e_steps: samples.iter().filter(|s| s.delta_e_m2 < 0.0).count() as u64,
        negative_delta_e_events: f.as_ref().map_or(Vec::new(), |f| f.stats.events.clone()),
        mean_speed_m_s: if samples.is_empty() {
            0.0
        } else {
            samples.iter().map(|s| s.speed_m_s).sum::<f64>() / samples.len() as f64
        },
        max_speed_m_s: crate::reduce::max_or_nan(samples.iter().map(|s| s.speed_m_s)),
        final_goal_distance_m: f
            .as_ref()
            .map_or((goal - start).norm(), |f| (f.final_position_m - goal).norm()),
        physics_steps: f.as_ref().map_or(0, |f| f.physics_steps),
        control_steps: samples.len() as u64,
        scans: f.as_ref().map_or(b.scans, |f| f.stats.scans),
        plans: f.as_ref().map_or(0, |f| f.planning.runs),
        plan_failures: f.as_ref().map_or(0, |f| f.planning.failures),
        reference_status_steps,
        world_shortfalls: facts.world_shortfalls.to_vec(),
        map_bounds_source: facts.bounds_source,
        map_bounds_m: [facts.bounds.min_m.into(), facts.bounds.max_m.into()],
        final_governor_m: f
            .as_ref()
            .map_or([start.x, start.y, start.z], |f| [f.governor_m.x, f.governor_m.y, f.governor_m.z]),
        governor_moves_rejected: f.as_ref().map_or(0, |f| f.stats.rejected),
        governor_moves_shortened: f.as_ref().map_or(0, |f| f.stats.shortened),
        filtered_steps: f.as_ref().map_or(0, |f| f.stats.filtered),
        max_input_correction: crate::reduce::max_or_nan(samples.iter().map(|s| s.input_correction)),
        occupied_voxels: f.as_ref().map_or(0, |f| f.occupied_voxels.len()),
        map_memory_bytes: f.as_ref().map_or(0, |f| f.map_memory_bytes),
        physics_hz: config.rates.physics_hz,
        control_hz: config.rates.control_hz,
        lidar_hz: config.lidar.rate_hz,
        planning_hz: config.rates.planning_hz,
        lidar_rays: config.lidar.rays_per_scan(),
        wall_s: f.as_ref().map_or(0.0, |f| f.wall_s),
        real_time_factor: f.as_ref().map_or(0.0, |f| sim_time / f.wall_s.max(1e-12)),
        real_time_factor_without_logging: f
            .as_ref()
            .map_or(0.0, |f| sim_time / (f.wall_s - f.times.logging_s).max(1e-12)),
        cpu_s: f.as_ref().map_or(0.0, |f| f.cpu_s),
        real_time_factor_cpu: f.as_ref().map_or(0.0, |f| sim_time / f.cpu_s.max(1e-12)),
        logging: f.as_ref().is_some_and(|f| f.logging),
        stage_seconds: f.as_ref().map_or_else(StageTimes::default, |f| f.times),
        outputs_s: 0.0,
        output_errors: Vec::new(),
        actuation: f.as_ref().map_or_else(
            || ActuationSummary {
                rotor_limits: config.actuation.rotor_limits,
                thrust_min_n: config.actuation.thrust_min_n,
                thrust_max_n: config.actuation.thrust_max_n,
                ..ActuationSummary::default()
            },
            |f| f.actuation.clone(),
        ),
        disturbance: f.as_ref().map_or_else(
            || DisturbanceSummary {
                any: config.disturbance.any(),
                config: config.disturbance.clone(),
                ..DisturbanceSummary::default()
            },
            |f| f.disturbance.clone(),
        ),
        // (The monitors' summary consumes them: a copy's, once per run.)
        premises: f.as_ref().map_or_else(
            || PremiseSummary { point: b.premise_point, ..PremiseSummary::default() },
            |f| f.stats.premises.clone().summary(),
        ),
    };
    let (plans, scan_points, occupied_voxels, samples) = match f {
        Some(f) => (f.planning.plans, f.scan_points, f.occupied_voxels, f.samples),
        None => (Vec::new(), Vec::new(), Vec::new(), Vec::new()),
    };
    NavigationResult {
        summary,
        samples,
        plans,
        scan_points,
        occupied_voxels,
        voxel_size_m: config.map.tuning.voxel_size_m,
        bounds: facts.bounds,
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Vector3};

    use super::*;

    fn state(p: Vector3<f64>, v: Vector3<f64>, w: Vector3<f64>) -> VelocityState {
        VelocityState::from_pose(&p, &Matrix3::identity(), &v, &w)
    }

    #[test]
    fn a_state_beyond_any_flight_has_diverged_and_a_flight_has_not() {
        let bounds = Aabb::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(10.0, 5.0, 3.0));
        let z = Vector3::zeros();
        // Flights, fast ones and ones just outside the bounds included.
        for (p, v, w) in [
            (Vector3::new(1.0, 1.0, 1.0), z, z),
            (Vector3::new(1.0, 1.0, 1.0), Vector3::new(30.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 50.0)),
            (Vector3::new(10.0 + DIVERGED_OUTSIDE_BOUNDS_M - 1.0, 0.0, -50.0), z, z),
        ] {
            assert_eq!(divergence(&state(p, v, w), &bounds), None, "{p:?} {v:?} {w:?}");
        }
        // Numerical failures: the -1e35 m "clearances" of a blown-up closed loop among them.
        for (p, v, w) in [
            (Vector3::new(f64::NAN, 0.0, 0.0), z, z),
            (Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, f64::INFINITY, 0.0), z),
            (Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.5 * DIVERGED_SPEED_M_S), z),
            (Vector3::new(0.0, 0.0, 1.0), z, Vector3::new(2.0 * DIVERGED_RATE_RAD_S, 0.0, 0.0)),
            (Vector3::new(0.0, 0.0, -1e35), z, z),
        ] {
            assert!(divergence(&state(p, v, w), &bounds).is_some(), "{p:?} {v:?} {w:?}");
        }
    }
}
