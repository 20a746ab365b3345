//! Runs a scenario (sections 4 and 5, Theorem 1): loads the robot, the gains and the world,
//! refuses a start that Theorem 1 does not cover (`d(p0, O) <= r` or `Delta E(x0) <= 0`), builds
//! the plant, the navigator and its safety method, and runs the [`Navigator`] loop.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result};
use hamnav_control::{
    ControlConfig, Controller, HeldInput, MarginRule, Reference, RobustMargin, UnderactuatedConfig,
    UnderactuatedController,
};
use hamnav_governor::{Aabb, Governor, OccupancyMap, Planner};
use hamnav_hamiltonian::{HamiltonianModel, Integrator, VelocityState};
use hamnav_sim::{Lidar, Multirotor, Scan, Shortfall, Simulator, SimulatorConfig, World};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use super::actuation::Actuation;
use super::config::{MarginChoice, ScenarioConfig};
use super::disturbance::Disturbances;
use super::flow::End;
use super::law::{Law, TrackingLaw, law_name, level_heading};
use super::method::{Carrot, CbfMethod, DirectMethod, GovernorMethod, MethodChoice, SafetyMethod};
use super::navigator::{Before, Measured, Navigator, Parts, RunFacts, result};
use super::plant::{Plant, SimulatedPlant};
use super::record::{BoundsSource, NavigationResult, NavigationStatus, Stage, StageTimes, thread_cpu_s};
use super::recorder::{NoRecorder, Recorder};
use super::sensing::{Sensing, SensingSetup};

/// Options of a run that are not part of the scenario.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// The model's name in the summary.
    pub model_label: String,
    /// The safety method.
    pub method: MethodChoice,
    /// A stop flag (Ctrl-C): when set, the run ends with `interrupted` and its outputs.
    pub stop: Option<&'static AtomicBool>,
    /// The training run (folder or `checkpoint.json`) of a learned model, for the caller's
    /// records (the app hashes it into the run folder's `provenance.json`; none for the true
    /// model).
    pub checkpoint: Option<std::path::PathBuf>,
}

fn yaw_rotation(yaw_rad: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).into_inner()
}

/// The map and planning bounds: the scenario's `map.bounds`, or, when unset, the world's
/// declared bounds (the arena, as a geofence would give it) grown by `map.bounds_margin_m` and
/// floored at `map.ground_z_m` (or the bounds' bottom). Nothing else of the true world reaches
/// the navigator: not its ground, not its obstacles.
pub fn map_bounds(config: &ScenarioConfig, world: &World) -> (Aabb, BoundsSource) {
    if let Some(b) = config.map.bounds {
        return (b, BoundsSource::Scenario);
    }
    let b = world.bounds();
    let m = Vector3::repeat(config.map.bounds_margin_m);
    let mut min = b.min_m - m;
    // Below the ground the LiDAR sees nothing: unknown voxels there would let A* tunnel under
    // walls, so planning stays above it.
    min.z = min.z.max(config.map.ground_z_m.unwrap_or(b.min_m.z));
    (Aabb::new(min, b.max_m + m), BoundsSource::WorldBounds)
}

/// The gains of a scenario's tracking law, by the robot's actuation.
#[derive(Clone, Debug, PartialEq)]
pub enum LawConfig {
    /// A fully actuated robot: the paper's IDA-PBC gains (`configs/control.toml`).
    FullyActuated(ControlConfig),
    /// An under-actuated robot (the quadrotor): the energy-based law's gains and certificate
    /// bounds (`configs/control-quadrotor.toml`, `docs/quadrotor.md`).
    Underactuated(UnderactuatedConfig),
}

/// Loads the robot, the tracking law's gains (the `control` file read in the format of the
/// robot's law; the built-in defaults when unset) and the world of a scenario.
pub fn load_scenario_assets(config: &ScenarioConfig) -> Result<(Multirotor, LawConfig, World)> {
    let (robot, control) = load_robot_and_law(config)?;
    Ok((robot, control, load_world(config)?))
}

/// The scenario's world (`[world]`).
fn load_world(config: &ScenarioConfig) -> Result<World> {
    World::from_config(&config.world, &config.base_dir)
        .with_context(|| format!("{}: [world]", config.source.display()))
}

/// The scenario's robot and the gains of its tracking law.
fn load_robot_and_law(config: &ScenarioConfig) -> Result<(Multirotor, LawConfig)> {
    let src = config.source.display();
    let robot_path = config.resolve(&config.robot);
    let robot = Multirotor::from_urdf_file(&robot_path)
        .with_context(|| format!("{src}: `robot` = {:?}", config.robot.display().to_string()))?;
    let fully_actuated = robot.is_fully_actuated();
    let control = match (&config.control, fully_actuated) {
        (Some(p), true) => LawConfig::FullyActuated(
            ControlConfig::from_toml_file(&config.resolve(p))
                .with_context(|| format!("{src}: `control` = {:?}", p.display().to_string()))?,
        ),
        (Some(p), false) => LawConfig::Underactuated(
            UnderactuatedConfig::from_toml_file(&config.resolve(p)).with_context(|| {
                format!(
                    "{src}: `control` = {:?} (the robot {} is not fully actuated, so this file holds the gains of the under-actuated law, configs/control-quadrotor.toml)",
                    p.display().to_string(),
                    robot_path.display()
                )
            })?,
        ),
        (None, true) => LawConfig::FullyActuated(ControlConfig::default()),
        (None, false) => LawConfig::Underactuated(UnderactuatedConfig::default()),
    };
    Ok((robot, control))
}

/// Runs a scenario with the controller on `model` (the learned or the true model; the plant is
/// always the true hexarotor of the scenario's URDF), recording nothing. Errors are for bad
/// input (files, values, start or goal outside the map bounds); every outcome, including an
/// unsafe start and a controller failure, is a [`NavigationStatus`].
pub fn run_scenario<M: HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: &RunOptions,
) -> Result<NavigationResult> {
    run_scenario_with(config, model, options, &mut NoRecorder)
}

/// [`run_scenario`], reporting to `recorder` while it runs (a log, a progress display). A
/// recorder's error (e.g. a log that cannot be written) ends the run with that error.
///
/// The steps: check the scenario against the model and the robot, lay out the run (robot
/// radius, map bounds), refuse a start inside the robot radius, build the plant, the tracking
/// law and the safety method, take the first scan, refuse a start with `Delta E(x0) <= 0`, and
/// run the `Navigator`.
pub fn run_scenario_with<M: HamiltonianModel>(
    config: &ScenarioConfig,
    model: M,
    options: &RunOptions,
    recorder: &mut dyn Recorder,
) -> Result<NavigationResult> {
    let (robot, control, world) = checked_assets(config, &model, options)?;
    let plant =
        SimulatedPlant::new(simulator_at_start(config, &robot)?, Lidar::new(config.lidar.clone())?, &world);
    run_checked(config, (&robot, control), model, Box::new(plant), options, recorder)
}

/// Runs a scenario on `plant`, another project's robot or simulator, with the controller on
/// `model`: the loop of [`run_scenario_with`] with the plant's true state, scans and true
/// distance in place of hamnav's simulator. The scenario's `robot` (the URDF: the collision
/// radius, the actuators) and its gains, rates, LiDAR settings, start and goal still hold; its
/// `[world]` is not read (the plant's [`Plant::world`] is used where a world is needed, and the
/// map bounds must be given in `[map] bounds` when the plant has none). The plant must start
/// at the scenario's start position.
pub fn run_plant<'a, M: HamiltonianModel, P: Plant + 'a>(
    config: &ScenarioConfig,
    model: M,
    plant: P,
    options: &RunOptions,
    recorder: &'a mut dyn Recorder,
) -> Result<NavigationResult> {
    let (robot, control) = checked_robot(config, &model, options)?;
    let src = config.source.display();
    if plant.world().is_none() && config.map.bounds.is_none() {
        anyhow::bail!("{src}: `map.bounds` is unset, and the plant has no world to take them from");
    }
    let (p0, start) = (Point3::from(plant.state().position()), config.start_m());
    if (p0 - start).norm() > START_TOLERANCE_M {
        anyhow::bail!(
            "{src}: `start.position_m` = [{}, {}, {}], but the plant starts at [{:.3}, {:.3}, {:.3}]",
            start.x,
            start.y,
            start.z,
            p0.x,
            p0.y,
            p0.z
        );
    }
    run_checked(config, (&robot, control), model, Box::new(plant), options, recorder)
}

/// How far a plant given to [`run_plant`] may start from the scenario's start, m.
const START_TOLERANCE_M: f64 = 0.01;

/// The steps of a run after the checks: lay out the run (robot radius, map bounds), refuse a
/// start inside the robot radius, build the actuation, the tracking law and the safety method,
/// take the first scan, refuse a start with `Delta E(x0) <= 0`, and run the `Navigator`.
fn run_checked<'a, M: HamiltonianModel>(
    config: &ScenarioConfig,
    (robot, control): (&Multirotor, LawConfig),
    model: M,
    mut plant: Box<dyn Plant + 'a>,
    options: &RunOptions,
    recorder: &'a mut dyn Recorder,
) -> Result<NavigationResult> {
    let layout = Layout::new(config, robot, plant.as_ref())?;
    let shortfalls = plant.world().map_or_else(Vec::new, |w| w.shortfalls().to_vec());
    let facts = layout.facts(config, &shortfalls, options, law_name(robot.is_fully_actuated()));
    let premise_point = if options.method == MethodChoice::Governor { "governor" } else { "robot" };
    let before = Before { d0_m: layout.d0, premise_point, min_delta_e: f64::NAN, scans: 0 };
    if let Some(message) = unsafe_start_message(&layout) {
        let end = End { status: NavigationStatus::UnsafeStart, message };
        return Ok(result(&facts, end, Measured::Before(before)));
    }
    let r0 = yaw_rotation(config.start.yaw_rad);
    let (actuation, disturbances) = actuators_and_disturbances(config, robot)?;
    let (map, planner) = map_and_planner(config, &layout)?;
    let mut controller = tracking_law(config, control, model, robot, &r0)?;
    let method = safety_method(config, options.method, layout.start, r0)?;
    let mut times = StageTimes::default();
    let (loop_start, cpu_start_s) = (Instant::now(), thread_cpu_s());
    let (scan, sensing) = first_scan(config, robot, plant.as_mut(), map, recorder, &mut times)?;
    let dbar0 = times.measure(Stage::Distance, || sensing.sensed(&layout.start))?;
    if let Some((status, message, min_delta_e)) =
        refused_margin(&mut controller, plant.state(), method.reference(), dbar0, layout.r)
    {
        recorder.finish(0.0, &sensing.map)?;
        let before = Before { min_delta_e, scans: 1, ..before };
        return Ok(result(&facts, End { status, message }, Measured::Before(before)));
    }
    Navigator::new(Parts {
        config,
        robot_radius_m: layout.r,
        robot_radius_source: layout.r_source.clone(),
        bounds: layout.bounds,
        bounds_source: layout.bounds_source,
        model_label: options.model_label.clone(),
        plant,
        actuation,
        disturbances,
        scan,
        sensing,
        planner,
        controller,
        method,
        method_name: options.method.name(),
        stop: options.stop,
        recorder,
        times,
        loop_start,
        cpu_start_s,
        d0_m: layout.d0,
        dbar0_m: dbar0,
    })?
    .run()
}

/// The scenario checked, then its robot, gains and world: before anything is set up or written,
/// the controller's model must have the plant's inputs, and what is built on the wrench (`B =
/// I`) of a fully actuated robot needs one.
fn checked_assets<M: HamiltonianModel>(
    config: &ScenarioConfig,
    model: &M,
    options: &RunOptions,
) -> Result<(Multirotor, LawConfig, World)> {
    let (robot, control) = checked_robot(config, model, options)?;
    Ok((robot, control, load_world(config)?))
}

/// The scenario checked, then its robot and gains (as [`checked_assets`], without the world).
fn checked_robot<M: HamiltonianModel>(
    config: &ScenarioConfig,
    model: &M,
    options: &RunOptions,
) -> Result<(Multirotor, LawConfig)> {
    config.validate().with_context(|| format!("{}: invalid scenario", config.source.display()))?;
    let src = config.source.display().to_string();
    let (robot, control) = load_robot_and_law(config)?;
    crate::inputs::check_inputs(&[
        crate::inputs::InputSide {
            what: format!("the {} model", options.model_label),
            inputs: model.input_dim(),
            meaning: "columns of its B".into(),
        },
        crate::inputs::InputSide::robot(&robot, config.resolve(&config.robot)),
    ])
    .with_context(|| format!("{src}: the model cannot drive this robot"))?;
    if !robot.is_fully_actuated() {
        let robot_file = config.resolve(&config.robot);
        let wrench_only = [
            (
                config.actuation.rotor_limits,
                "[actuation] rotor_limits = true",
                "the allocation of a wrench to rotor thrusts",
            ),
            (config.disturbance.wind.is_some(), "[disturbance.wind]", "the wind, added to the wrench"),
            (
                !matches!(config.safety.margin, MarginChoice::Nominal),
                "[safety] margin = { robust = ... }",
                "the robust margin, derived for the IDA-PBC law",
            ),
        ];
        if let Some((_, field, what)) = wrench_only.iter().find(|(on, _, _)| *on) {
            anyhow::bail!(
                "{src}: `{field}` needs a fully actuated robot ({what}); the robot {} is under-actuated",
                robot_file.display()
            );
        }
    }
    Ok((robot, control))
}

/// Where a run happens: the robot's radius, the map bounds, the start and goal (checked inside
/// the bounds) and the true distance at the start.
struct Layout {
    r: f64,
    r_source: String,
    bounds: Aabb,
    bounds_source: BoundsSource,
    start: Point3<f64>,
    /// The true distance at the start, m (the simulator's knowledge, checked up front).
    d0: f64,
}

impl Layout {
    fn new(config: &ScenarioConfig, robot: &Multirotor, plant: &dyn Plant) -> Result<Self> {
        let (bounds, bounds_source) = match (config.map.bounds, plant.world()) {
            (Some(b), _) => (b, BoundsSource::Scenario),
            (None, Some(world)) => map_bounds(config, world),
            (None, None) => anyhow::bail!("{}: `map.bounds` is unset", config.source.display()),
        };
        let (start, goal) = (config.start_m(), config.goal_m());
        for (field, p) in [("start.position_m", &start), ("goal.position_m", &goal)] {
            if !bounds.contains(p) {
                anyhow::bail!(
                    "{}: `{field}` = [{}, {}, {}] lies outside the map bounds [{:?} .. {:?}]",
                    config.source.display(),
                    p.x,
                    p.y,
                    p.z,
                    bounds.min_m.coords.as_slice(),
                    bounds.max_m.coords.as_slice()
                );
            }
        }
        Ok(Self {
            r: robot.collision_radius_m(),
            r_source: robot.collision_radius_source().to_string(),
            bounds,
            bounds_source,
            start,
            d0: plant.true_distance_m(&start),
        })
    }

    /// What the summary of a run in this layout says whether or not the loop runs.
    fn facts<'a>(
        &'a self,
        config: &'a ScenarioConfig,
        world_shortfalls: &'a [Shortfall],
        options: &'a RunOptions,
        controller: &'a str,
    ) -> RunFacts<'a> {
        RunFacts {
            config,
            world_shortfalls,
            method: options.method.name(),
            model: &options.model_label,
            controller,
            robot_radius_m: self.r,
            robot_radius_source: &self.r_source,
            bounds: self.bounds,
            bounds_source: self.bounds_source,
        }
    }
}

/// Why a start within the robot radius of an obstacle (or inside one) is refused, if it is.
fn unsafe_start_message(layout: &Layout) -> Option<String> {
    let (d0, r, start) = (layout.d0, layout.r, layout.start);
    if d0 > r {
        return None;
    }
    Some(if d0 <= 0.0 {
        format!(
            "refused: the start [{}, {}, {}] is inside an obstacle (signed distance {d0:.3} m)",
            start.x, start.y, start.z
        )
    } else {
        format!(
            "refused: the start [{}, {}, {}] is {d0:.3} m from an obstacle, within the robot radius {r:.3} m",
            start.x, start.y, start.z
        )
    })
}

/// The true robot in the simulator at the start (at rest or with the start's velocity, level,
/// facing the start's heading).
fn simulator_at_start(config: &ScenarioConfig, robot: &Multirotor) -> Result<Simulator> {
    let r0 = yaw_rotation(config.start.yaw_rad);
    let v_body = r0.transpose() * config.start_velocity_m_s();
    let x0 = VelocityState::from_pose(&config.start_m().coords, &r0, &v_body, &Vector3::zeros());
    let sim_config =
        SimulatorConfig { physics_rate_hz: config.rates.physics_hz, integrator: Integrator::LieRk4 };
    Ok(Simulator::new(robot.rigid_body().clone(), &sim_config, &x0)?)
}

/// The robot's actuators and the disturbances of the scenario.
fn actuators_and_disturbances(
    config: &ScenarioConfig,
    robot: &Multirotor,
) -> Result<(Actuation, Disturbances)> {
    let src = config.source.display();
    let actuation =
        Actuation::new(&config.actuation, robot).with_context(|| format!("{src}: [actuation]"))?;
    let dt_s = 1.0 / config.rates.physics_hz;
    let disturbances = Disturbances::new(&config.disturbance, robot.rigid_body(), dt_s)
        .with_context(|| format!("{src}: [disturbance]"))?;
    Ok((actuation, disturbances))
}

/// The navigator's occupancy map (within the layout's bounds, inflated by the robot radius)
/// and its planner.
fn map_and_planner(config: &ScenarioConfig, layout: &Layout) -> Result<(OccupancyMap, Planner)> {
    let src = config.source.display();
    let map = OccupancyMap::new(config.map_config(layout.r, Some(layout.bounds)))
        .with_context(|| format!("{src}: [map]"))?;
    let planner = Planner::new(config.planner).with_context(|| format!("{src}: [planner]"))?;
    Ok((map, planner))
}

/// The tracking law on `model`: IDA-PBC with the scenario's margin rule for a fully actuated
/// robot, the energy-based law (holding the start's heading `r0`) for an under-actuated one.
fn tracking_law<M: HamiltonianModel>(
    config: &ScenarioConfig,
    control: LawConfig,
    model: M,
    robot: &Multirotor,
    r0: &Matrix3<f64>,
) -> Result<TrackingLaw<M>> {
    let src = config.source.display();
    let law = match control {
        LawConfig::FullyActuated(control) => {
            let margin = match config.safety.margin {
                MarginChoice::Nominal => MarginRule::Nominal,
                MarginChoice::Robust { force_bound_n } => {
                    let body = robot.rigid_body();
                    MarginRule::Robust(
                        RobustMargin::new(
                            force_bound_n,
                            body.mass_kg(),
                            body.inertia_kg_m2(),
                            &control.gains,
                        )
                        .with_context(|| format!("{src}: [safety] margin"))?,
                    )
                }
            };
            Law::FullyActuated(Controller::new(model, control)?.with_margin(margin))
        }
        LawConfig::Underactuated(control) => Law::Underactuated {
            law: UnderactuatedController::new(model, control)
                .with_context(|| format!("{src}: `control` (the under-actuated law's gains)"))?,
            heading: level_heading(r0),
        },
    };
    // The bound on what the hold can add is the true robot's (the URDF's body), over one
    // control period.
    let plant = HeldInput::for_body(robot.rigid_body()).with_context(|| format!("{src}: `robot`"))?;
    Ok(TrackingLaw::new(law, plant, 1.0 / config.rates.control_hz))
}

/// The safety method `choice`, with its reference at the start (`start`, `r0`).
fn safety_method<M: HamiltonianModel>(
    config: &ScenarioConfig,
    choice: MethodChoice,
    start: Point3<f64>,
    r0: Matrix3<f64>,
) -> Result<Box<dyn SafetyMethod<M>>> {
    Ok(match choice {
        MethodChoice::Governor => {
            let governor = Governor::new(config.governor, start, r0)
                .with_context(|| format!("{}: [governor]", config.source.display()))?;
            Box::new(GovernorMethod::new(governor, &config.safety)?)
        }
        MethodChoice::Direct => Box::new(DirectMethod::new(Carrot::new(
            config.direct.clone(),
            config.governor,
            start,
            r0,
            f64::INFINITY,
        )?)),
        MethodChoice::CbfQp => Box::new(CbfMethod::new(
            Carrot::new(config.direct.clone(), config.governor, start, r0, config.direct.cbf_max_lead_m)?,
            config.cbf.clone(),
        )),
    })
}

/// The start of the recording (the world and the robot, when the recorder logs) and the first
/// scan, from the start, with the sensing it starts (the scan inserted into `map`).
fn first_scan(
    config: &ScenarioConfig,
    robot: &Multirotor,
    plant: &mut dyn Plant,
    map: OccupancyMap,
    recorder: &mut dyn Recorder,
    times: &mut StageTimes,
) -> Result<(Scan, Sensing)> {
    let logging = recorder.logs();
    if logging && let Some(world) = plant.world() {
        times.measure(Stage::Logging, || recorder.start(world, robot))?;
    }
    let mut scan = Scan::with_capacity(config.lidar.rays_per_scan());
    times.measure(Stage::Lidar, || plant.scan_into(0.0, &mut scan));
    let sensing = times.measure(Stage::Mapping, || Sensing::new(sensing_setup(config), map, &scan))?;
    if logging {
        times.measure(Stage::Logging, || recorder.scan(0.0, &scan.points))?;
    }
    Ok((scan, sensing))
}

/// Theorem 1 needs `Delta E(x0) > 0`: the status, message and `Delta E` of a start that does
/// not have it (or where the controller fails), given `dbar0` at the start and the robot
/// radius `r`.
fn refused_margin<M: HamiltonianModel>(
    controller: &mut TrackingLaw<M>,
    x0: &VelocityState,
    reference: &Reference,
    dbar0: f64,
    r: f64,
) -> Option<(NavigationStatus, String, f64)> {
    match controller.compute(x0, reference, Sensing::margin_distance(dbar0, r)) {
        Err(e) => Some((
            NavigationStatus::ControllerError,
            format!("the controller failed at the start (t = 0 s): {e}"),
            f64::NAN,
        )),
        Ok(out0) if out0.safety_margin_m2 <= 0.0 => Some((
            NavigationStatus::UnsafeStart,
            format!(
                "refused: Delta E(x0) = {:.4} m^2 <= 0 (sensed dbar(g0) = {dbar0:.3} m, less the robot radius {r:.3} m, \
                 squared: {:.4} m^2; the {} law's certified radius squared: {:.4} m^2): Theorem 1 needs Delta E(x0) > 0",
                out0.safety_margin_m2,
                Sensing::margin_distance(dbar0, r).powi(2),
                controller.name(),
                out0.energy_m2
            ),
            out0.safety_margin_m2,
        )),
        Ok(_) => None,
    }
}

/// The sensing's settings from the scenario.
fn sensing_setup(config: &ScenarioConfig) -> SensingSetup {
    SensingSetup {
        source: config.safety.distance,
        resolution: config.sensor_resolution(),
        beta_m: config.beta_m(),
        noise_margin_m: config.range_noise_margin_m(),
        range_m: config.lidar.range_m,
        free_ball: (Point3::from(config.start.position_m), config.start.free_radius_m),
    }
}

#[cfg(test)]
mod plant_tests {
    use super::*;

    /// A plant in open space above the ground, with a LiDAR that sees nothing.
    struct Open(Simulator);

    impl Plant for Open {
        fn time_s(&self) -> f64 {
            self.0.time_s()
        }
        fn state(&self) -> &VelocityState {
            self.0.state()
        }
        fn physics_steps(&self) -> u64 {
            self.0.step_count()
        }
        fn set_input(&mut self, u: &[f64]) -> Result<()> {
            Ok(self.0.set_input(u)?)
        }
        fn step(&mut self) -> Result<()> {
            self.0.step();
            Ok(())
        }
        fn scan_into(&mut self, t_s: f64, scan: &mut Scan) {
            scan.time_s = t_s;
            scan.points.clear();
            scan.no_return_directions.clear();
        }
        fn true_distance_m(&self, p: &Point3<f64>) -> f64 {
            p.z
        }
    }

    fn open_at(p: Vector3<f64>) -> Open {
        let x0 = VelocityState::from_pose(&p, &Matrix3::identity(), &Vector3::zeros(), &Vector3::zeros());
        let config = SimulatorConfig { physics_rate_hz: 480.0, integrator: Integrator::LieRk4 };
        Open(
            Simulator::new(Multirotor::paper().rigid_body().clone(), &config, &x0)
                .expect("a valid simulator"),
        )
    }

    fn scenario(map_bounds: &str) -> ScenarioConfig {
        let dir = std::env::temp_dir().join(format!("hamnav-plant-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a temporary folder");
        std::fs::write(dir.join("hexarotor.urdf"), hamnav_sim::PAPER_HEXAROTOR_URDF).expect("the URDF");
        let text = format!(
            "name = \"t\"\nrobot = \"hexarotor.urdf\"\n[start]\nposition_m = [0.0, 0.0, 1.0]\n[goal]\n\
             position_m = [3.0, 0.0, 1.0]\n{map_bounds}\n[world]\nkind = \"custom\"\n\
             bounds = {{ min_m = [-2.0, -3.0, 0.0], max_m = [7.0, 3.0, 3.0] }}\n"
        );
        ScenarioConfig::from_toml_str(&text, &dir.join("t.toml")).expect("a valid scenario")
    }

    #[test]
    fn run_plant_refuses_a_plant_away_from_the_start_and_missing_bounds() {
        let body = Multirotor::paper().rigid_body().clone();
        let options = RunOptions { model_label: "true".into(), ..Default::default() };
        let bounds = "[map]\nbounds = { min_m = [-2.0, -3.0, 0.0], max_m = [7.0, 3.0, 3.0] }";
        let away = run_plant(
            &scenario(bounds),
            body.clone(),
            open_at(Vector3::new(1.0, 0.0, 1.0)),
            &options,
            &mut NoRecorder,
        );
        let message = format!("{:#}", away.expect_err("a plant away from the start is refused"));
        assert!(
            message.contains("`start.position_m` = [0, 0, 1]") && message.contains("[1.000, 0.000, 1.000]"),
            "{message}"
        );
        let unbounded =
            run_plant(&scenario(""), body, open_at(Vector3::new(0.0, 0.0, 1.0)), &options, &mut NoRecorder);
        let message = format!("{:#}", unbounded.expect_err("no bounds is refused"));
        assert!(message.contains("`map.bounds` is unset"), "{message}");
    }
}

#[cfg(test)]
mod sensing_tests {
    use super::*;
    use crate::sensing::{DistanceSource, Sensing, SensingSetup};
    use hamnav_governor::Aabb;
    use hamnav_lie::Pose;
    use hamnav_sim::{ForestConfig, Lidar, World};
    use nalgebra::{Matrix3, Vector2, Vector3};
    use rand::{Rng, SeedableRng};

    /// The barrier's samples are a lower bound of `dbar` (before the noise margin) wherever
    /// `dbar` is below the reach, the truncation and the scan's range cap: the `cbf-qp`
    /// baseline never sees more room than the governor's bound gives, for every source.
    #[test]
    fn barrier_samples_bound_the_sensed_distance_from_below() {
        let forest = ForestConfig {
            size_m: Vector2::new(12.0, 8.0),
            density_per_m2: 0.12,
            clear_zones: vec![],
            ..ForestConfig::default()
        };
        let world = World::forest(&forest).unwrap();
        let dir = std::env::temp_dir().join(format!("hamnav-sensing-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("hexarotor.urdf"), hamnav_sim::PAPER_HEXAROTOR_URDF).unwrap();
        let text = "name = \"t\"\nrobot = \"hexarotor.urdf\"\n[start]\nposition_m = [0.5, 4.0, 1.5]\n[goal]\n\
                    position_m = [11.0, 4.0, 1.5]\n[world]\nkind = \"custom\"\n\
                    bounds = { min_m = [-1.0, -1.0, 0.0], max_m = [13.0, 9.0, 4.0] }\n";
        let config = ScenarioConfig::from_toml_str(text, &dir.join("t.toml")).unwrap();
        let bounds = Aabb::new(Point3::new(-1.0, -1.0, 0.0), Point3::new(13.0, 9.0, 4.0));
        let mut lidar = Lidar::new(config.lidar.clone()).unwrap();
        let pose = |x: f64, y: f64| Pose::new(Matrix3::identity(), Vector3::new(x, y, 1.5));
        let reach_m: f64 = 2.0;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut checked = 0;
        for source in
            [DistanceSource::KnownFree, DistanceSource::ScanAndMap, DistanceSource::Scan, DistanceSource::Map]
        {
            let setup = SensingSetup {
                source,
                resolution: config.sensor_resolution(),
                beta_m: config.beta_m(),
                noise_margin_m: 0.0,
                range_m: config.lidar.range_m,
                free_ball: (Point3::new(0.5, 4.0, 1.5), 1.0),
            };
            let map = OccupancyMap::new(config.map_config(0.1, Some(bounds))).unwrap();
            let first = lidar.scan(&world, &pose(0.5, 4.0), 0.0);
            let mut sensing = Sensing::new(setup, map, &first).unwrap();
            for k in 1..6 {
                let scan = lidar.scan(&world, &pose(0.5 + 2.0 * k as f64, 4.0), 0.1 * k as f64);
                sensing.insert(&scan).unwrap();
            }
            // The current scan is the last one, taken from x = 10.5 m.
            let (mut centers, mut samples) = (Vec::new(), Vec::new());
            let origin = lidar.scan(&world, &pose(10.5, 4.0), 0.6).origin();
            for _ in 0..300 {
                let p = Point3::new(
                    rng.random_range(0.0..12.0),
                    rng.random_range(0.5..7.5),
                    rng.random_range(0.3..3.0),
                );
                let dbar = sensing.sensed(&p).unwrap();
                let cap = reach_m.min(config.beta_m()).min(config.lidar.range_m - (p - origin).norm());
                if dbar >= cap {
                    continue;
                }
                sensing.barrier_samples(&p, reach_m, &mut centers, &mut samples).unwrap();
                let least = samples.iter().map(|(o, d)| (p - o).norm() - d).fold(f64::INFINITY, f64::min);
                assert!(least <= dbar + 1e-9, "{source:?} at {p}: barrier {least} > dbar {dbar}");
                checked += 1;
            }
        }
        assert!(checked > 200, "only {checked} points below the caps");
    }
}
