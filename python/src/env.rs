//! The step-wise navigation environment behind `hamnav.envs.NavigateEnv` (Gymnasium): the true
//! hexarotor of a scenario at its physics rate, its LiDAR, and either a wrench action (the body
//! wrench applied directly, with gravity compensation) or a reference action (the IDA-PBC
//! controller of eq. stab_ctrl_law tracks a reference the agent moves), with an optional safety
//! layer: the reference moves only within the local safe set `|g' - g|^2 <= Delta E / (1 + eps)`
//! of Definition 1, by the governor's `g' = -k_g (g - gbar)` (eq. governor), and a move whose
//! `Delta E` (eq. pbf) would be negative is halved or held (the sampled-time guard), with
//! `dbar` the current scan's conservative distance (and the scenario's map bounds as walls).

use hamnav_control::{Controller, Reference};
use hamnav_governor::{Aabb, ScanDistanceField, SensorResolution};
use hamnav_hamiltonian::{HamiltonianModel, RigidBody, VelocityState};
use hamnav_lie::Pose;
use hamnav_navigation::{ScenarioConfig, load_scenario_assets, map_bounds};
use hamnav_sim::{Lidar, Scan, Simulator, SimulatorConfig, World};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use numpy::PyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array, as_f64, err};
use crate::model::AnyModel;

/// `(observation, reward, terminated, truncated, info)` of a step.
type StepResult<'py> = (Bound<'py, PyArrayDyn<f64>>, f64, bool, bool, Bound<'py, PyDict>);

/// What the agent's action is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ActionMode {
    /// `a` in [-1, 1]^6 scaled to the body wrench `[f (N), tau (N m)]`, plus gravity compensation.
    Wrench,
    /// `a` in [-1, 1]^3 scaled to the requested reference displacement, m.
    Reference,
}

/// The environment's state and plant (one per `NavigateEnv`).
#[pyclass(module = "hamnav._core", name = "NavigationEnvCore", unsendable)]
pub struct EnvCore {
    config: ScenarioConfig,
    world: World,
    bounds: Aabb,
    robot_radius_m: f64,
    mass_kg: f64,
    gravity_m_s2: f64,
    x0: VelocityState,
    r0: Matrix3<f64>,
    sim: Simulator<RigidBody>,
    lidar: Lidar,
    scan: Scan,
    field: Option<ScanDistanceField>,
    resolution: SensorResolution,
    obs_directions: Vec<Vector3<f64>>,
    body_from_sensor: Pose,
    controller: Controller<AnyModel>,
    reference_m: Vector3<f64>,
    mode: ActionMode,
    safety: bool,
    physics_per_control: u64,
    control_per_scan: u64,
    control_per_action: u64,
    control_dt_s: f64,
    max_step_m: f64,
    max_force_n: f64,
    max_torque_nm: f64,
    goal_tolerance_m: f64,
    timeout_s: f64,
    k: u64,
    prev_goal_distance_m: f64,
    done: bool,
}

fn yaw(yaw_rad: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).into_inner()
}

impl EnvCore {
    fn take_scan(&mut self) -> PyResult<()> {
        let pose = self.sim.pose();
        self.lidar.scan_into(&self.world, &pose, self.sim.time_s(), &mut self.scan);
        let field = ScanDistanceField::new(
            &self.scan.origin(),
            &self.scan.points,
            &self.resolution,
            self.config.lidar.range_m,
        )
        .map_err(err)?;
        self.field = Some(field);
        Ok(())
    }

    /// `dbar(g, O)` before the robot radius: the scan's conservative distance, the map bounds
    /// as walls, less the range-noise margin.
    fn sensed_m(&self, g: &Vector3<f64>) -> PyResult<f64> {
        let beta = self.config.beta_m();
        let p = Point3::from(*g);
        let mut d = match &self.field {
            Some(f) => f.distance(&p, beta).map_err(err)?.distance_m,
            None => 0.0,
        };
        for i in 0..3 {
            d = d.min(g[i] - self.bounds.min_m[i]).min(self.bounds.max_m[i] - g[i]);
        }
        Ok((d.min(beta) - self.config.range_noise_margin_m()).max(0.0))
    }

    fn margin_distance_m(&self, sensed_m: f64) -> f64 {
        (sensed_m - self.robot_radius_m).max(0.0)
    }

    /// The controller output at reference position `g` (yaw of the start).
    fn control_at(&mut self, g: &Vector3<f64>) -> PyResult<hamnav_control::ControllerOutput> {
        let d = self.margin_distance_m(self.sensed_m(g)?);
        let reference = Reference::new(*g, self.r0).map_err(err)?;
        let x = *self.sim.state();
        self.controller.compute(&x, &reference, d).map_err(err)
    }

    fn observation(&self) -> Vec<f64> {
        let x = self.sim.state();
        let p = self.sim.position_m();
        let mut obs = Vec::with_capacity(21 + self.obs_directions.len());
        obs.extend_from_slice(&x.q.as_slice()[..12]);
        obs.extend_from_slice(x.zeta.as_slice());
        let to_goal = self.config.goal_m().coords - p;
        obs.extend_from_slice(to_goal.as_slice());
        let world_from_sensor = self.sim.pose().compose(&self.body_from_sensor);
        let origin = Point3::from(world_from_sensor.translation);
        let range = self.config.lidar.range_m;
        for d in &self.obs_directions {
            let dir = world_from_sensor.rotation * d;
            obs.push(self.world.cast_ray(&origin, &dir, range).unwrap_or(range).min(range));
        }
        obs
    }
}

#[pymethods]
impl EnvCore {
    /// See `hamnav.envs.NavigateEnv` for the arguments.
    #[new]
    #[pyo3(signature = (scenario, model=None, action="reference", safety=true, action_period_s=0.1, lidar_beams=4, lidar_azimuths=32, max_step_m=0.5, max_force_n=0.5, max_torque_nm=0.005, goal_tolerance_m=0.5, timeout_s=None))]
    fn new(
        py: Python<'_>,
        scenario: &Bound<'_, PyAny>,
        model: Option<&Bound<'_, PyAny>>,
        action: &str,
        safety: bool,
        action_period_s: f64,
        lidar_beams: usize,
        lidar_azimuths: usize,
        max_step_m: f64,
        max_force_n: f64,
        max_torque_nm: f64,
        goal_tolerance_m: f64,
        timeout_s: Option<f64>,
    ) -> PyResult<Self> {
        let config = crate::nav::scenario(scenario, None)?;
        let mode = match action {
            "wrench" => ActionMode::Wrench,
            "reference" => ActionMode::Reference,
            other => {
                return Err(PyValueError::new_err(format!(
                    "`action` = {other:?}: expected \"wrench\" or \"reference\""
                )));
            }
        };
        if mode == ActionMode::Wrench && safety {
            return Err(PyValueError::new_err(
                "the safety layer moves the controller's reference: use action=\"reference\", or safety=False with action=\"wrench\"",
            ));
        }
        for (name, v) in [
            ("action_period_s", action_period_s),
            ("max_step_m", max_step_m),
            ("max_force_n", max_force_n),
            ("max_torque_nm", max_torque_nm),
            ("goal_tolerance_m", goal_tolerance_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(PyValueError::new_err(format!("`{name}` = {v}: must be finite and > 0")));
            }
        }
        if lidar_beams == 0 || lidar_azimuths == 0 {
            return Err(PyValueError::new_err("`lidar_beams` and `lidar_azimuths` must be >= 1"));
        }
        let (robot, control, world) =
            load_scenario_assets(&config).map_err(|e| crate::convert::anyhow_err(&e))?;
        let (controller_model, _) = match model {
            None => (AnyModel::Rigid(robot.rigid_body().clone()), String::new()),
            Some(m) => crate::nav::controller_model(m, &config)?,
        };
        // The environment drives the robot by its wrench or its reference through IDA-PBC: a
        // fully actuated robot.
        let hamnav_navigation::LawConfig::FullyActuated(control) = control else {
            return Err(PyValueError::new_err(format!(
                "the environment needs a fully actuated robot (IDA-PBC); {} is under-actuated",
                config.resolve(&config.robot).display()
            )));
        };
        let controller = Controller::new(controller_model, control).map_err(err)?;
        let (bounds, _) = map_bounds(&config, &world);
        let r0 = yaw(config.start.yaw_rad);
        let start = config.start_m();
        let v_body = r0.transpose() * config.start_velocity_m_s();
        let x0 = VelocityState::from_pose(&start.coords, &r0, &v_body, &Vector3::zeros());
        let sim_config = SimulatorConfig {
            physics_rate_hz: config.rates.physics_hz,
            integrator: hamnav_hamiltonian::Integrator::LieRk4,
        };
        let sim = Simulator::new(robot.rigid_body().clone(), &sim_config, &x0).map_err(err)?;
        let lidar = Lidar::new(config.lidar.clone()).map_err(err)?;
        let control_hz = config.rates.control_hz;
        let control_per_action = (action_period_s * control_hz).round().max(1.0) as u64;
        // The observation's rays: `lidar_beams` over the scenario LiDAR's elevations, a full turn.
        let l = &config.lidar;
        let mut obs_directions = Vec::with_capacity(lidar_beams * lidar_azimuths);
        for i in 0..lidar_beams {
            let el = if lidar_beams > 1 {
                l.elevation_min_rad
                    + (l.elevation_max_rad - l.elevation_min_rad) * i as f64 / (lidar_beams - 1) as f64
            } else {
                0.5 * (l.elevation_min_rad + l.elevation_max_rad)
            };
            let (se, ce) = el.sin_cos();
            for j in 0..lidar_azimuths {
                let (sa, ca) = (std::f64::consts::TAU * j as f64 / lidar_azimuths as f64).sin_cos();
                obs_directions.push(Vector3::new(ce * ca, ce * sa, se));
            }
        }
        let _ = py;
        let mut core = Self {
            resolution: config.sensor_resolution(),
            body_from_sensor: config.lidar.mount.body_from_sensor(),
            physics_per_control: config
                .physics_steps_per_control()
                .map_err(|e| crate::convert::anyhow_err(&e))?,
            control_per_scan: config.control_steps_per_scan().map_err(|e| crate::convert::anyhow_err(&e))?,
            timeout_s: timeout_s.unwrap_or(config.run.timeout_s),
            robot_radius_m: robot.collision_radius_m(),
            mass_kg: robot.mass_kg(),
            gravity_m_s2: robot.rigid_body().gravity_m_s2(),
            reference_m: start.coords,
            prev_goal_distance_m: (config.goal_m() - start).norm(),
            config,
            world,
            bounds,
            x0,
            r0,
            sim,
            lidar,
            scan: Scan::default(),
            field: None,
            obs_directions,
            controller,
            mode,
            safety,
            control_per_action,
            control_dt_s: 1.0 / control_hz,
            max_step_m,
            max_force_n,
            max_torque_nm,
            goal_tolerance_m,
            k: 0,
            done: false,
        };
        core.take_scan()?;
        Ok(core)
    }

    /// The observation's length: 12 (q) + 6 (zeta) + 3 (goal - p) + the rays.
    #[getter]
    fn observation_size(&self) -> usize {
        21 + self.obs_directions.len()
    }

    /// The action's length: 6 (wrench) or 3 (reference).
    #[getter]
    fn action_size(&self) -> usize {
        match self.mode {
            ActionMode::Wrench => 6,
            ActionMode::Reference => 3,
        }
    }

    /// The LiDAR's maximum range, m (the ranges of rays with no return).
    #[getter]
    fn range_m(&self) -> f64 {
        self.config.lidar.range_m
    }

    /// The goal, m.
    #[getter]
    fn goal_m(&self) -> [f64; 3] {
        self.config.goal_m().into()
    }

    /// The simulated seconds of one step.
    #[getter]
    fn step_s(&self) -> f64 {
        self.control_per_action as f64 * self.control_dt_s
    }

    /// Restarts at the scenario's start; `seed` reseeds the LiDAR's noise (default: the
    /// scenario's). Returns the observation.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let mut lidar_config = self.config.lidar.clone();
        if let Some(s) = seed {
            lidar_config.seed = s;
        }
        self.lidar = Lidar::new(lidar_config).map_err(err)?;
        self.sim = Simulator::new(
            self.sim.model().clone(),
            &SimulatorConfig {
                physics_rate_hz: self.config.rates.physics_hz,
                integrator: hamnav_hamiltonian::Integrator::LieRk4,
            },
            &self.x0,
        )
        .map_err(err)?;
        self.reference_m = self.x0.position();
        self.k = 0;
        self.done = false;
        self.prev_goal_distance_m = (self.config.goal_m().coords - self.x0.position()).norm();
        self.take_scan()?;
        let obs = self.observation();
        let n = obs.len();
        array(py, obs, &[n])
    }

    /// One step of `step_s` seconds with `action` (clipped to [-1, 1]). Returns
    /// `(observation, reward, terminated, truncated, info)`.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        if self.done {
            return Err(PyValueError::new_err("the episode has ended: call reset()"));
        }
        let a = as_f64(action)?;
        let a: Vec<f64> =
            a.as_slice()?.iter().map(|v| if v.is_nan() { 0.0 } else { v.clamp(-1.0, 1.0) }).collect();
        if a.len() != self.action_size() {
            return Err(PyValueError::new_err(format!(
                "`action` has {} entries, expected {}",
                a.len(),
                self.action_size()
            )));
        }
        let goal = self.config.goal_m().coords;
        let requested = self.reference_m + Vector3::new(a[0], a[1], a[2]) * self.max_step_m;
        let (mut collided, mut diverged) = (false, false);
        let (mut min_delta_e, mut held, mut min_true) = (f64::INFINITY, 0u64, f64::INFINITY);
        for _ in 0..self.control_per_action {
            if self.k > 0 && self.k.is_multiple_of(self.control_per_scan) {
                self.take_scan()?;
            }
            let u: Vec<f64> = match self.mode {
                ActionMode::Wrench => {
                    let r = self.sim.rotation();
                    let f = Vector3::new(a[0], a[1], a[2]) * self.max_force_n
                        + r.transpose() * Vector3::new(0.0, 0.0, self.mass_kg * self.gravity_m_s2);
                    let tau = Vector3::new(a[3], a[4], a[5]) * self.max_torque_nm;
                    vec![f.x, f.y, f.z, tau.x, tau.y, tau.z]
                }
                ActionMode::Reference => {
                    let g = self.reference_m;
                    let out = if self.safety {
                        let now = self.control_at(&g)?;
                        let k_g = self.config.governor.k_g;
                        let radius =
                            (now.margin.safety_margin_m2.max(0.0) / (1.0 + self.config.governor.eps)).sqrt();
                        let to_req = requested - g;
                        let gbar = if to_req.norm() > radius {
                            g + to_req * (radius / to_req.norm())
                        } else {
                            requested
                        };
                        let mut step = (gbar - g) * (k_g * self.control_dt_s).min(1.0);
                        let mut chosen = None;
                        for _ in 0..5 {
                            let candidate = g + step;
                            let out = self.control_at(&candidate)?;
                            if out.margin.safety_margin_m2 >= 0.0 {
                                chosen = Some((candidate, out));
                                break;
                            }
                            step *= 0.5;
                        }
                        match chosen {
                            Some((c, out)) => {
                                self.reference_m = c;
                                out
                            }
                            None => {
                                held += 1;
                                now
                            }
                        }
                    } else {
                        self.reference_m = requested;
                        self.control_at(&requested)?
                    };
                    min_delta_e = min_delta_e.min(out.margin.safety_margin_m2);
                    out.u().to_vec()
                }
            };
            self.sim.set_input(&u).map_err(err)?;
            for _ in 0..self.physics_per_control {
                self.sim.step();
                let p = self.sim.position_m();
                if !p.iter().all(|c| c.is_finite()) {
                    diverged = true;
                    break;
                }
                let d = self.world.distance(&Point3::from(p));
                min_true = min_true.min(d);
                if d <= self.robot_radius_m {
                    collided = true;
                    break;
                }
            }
            self.k += 1;
            if collided || diverged {
                break;
            }
        }
        let p = self.sim.position_m();
        let to_goal = if diverged { f64::INFINITY } else { (goal - p).norm() };
        let reached = to_goal <= self.goal_tolerance_m;
        let mut reward = if diverged { 0.0 } else { self.prev_goal_distance_m - to_goal };
        if collided || diverged {
            reward -= 10.0;
        } else if reached {
            reward += 10.0;
        }
        self.prev_goal_distance_m = to_goal;
        let terminated = collided || diverged || reached;
        let truncated = !terminated && self.sim.time_s() >= self.timeout_s - 1e-9;
        self.done = terminated || truncated;
        let status = if collided {
            "collision"
        } else if diverged {
            "diverged"
        } else if reached {
            "reached"
        } else if truncated {
            "timeout"
        } else {
            "running"
        };
        let info = PyDict::new(py);
        info.set_item("t_s", self.sim.time_s())?;
        info.set_item("status", status)?;
        info.set_item("goal_distance_m", to_goal)?;
        info.set_item("min_clearance_m", min_true - self.robot_radius_m)?;
        info.set_item("reference_m", array(py, self.reference_m.as_slice().to_vec(), &[3])?)?;
        // Delta E exists only when the controller runs (reference actions).
        if self.mode == ActionMode::Reference {
            info.set_item("min_delta_e_m2", min_delta_e)?;
        }
        info.set_item("held_steps", held)?;
        let mut obs = if diverged { vec![0.0; self.observation_size()] } else { self.observation() };
        for v in &mut obs {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        let n = obs.len();
        Ok((array(py, obs, &[n])?, reward, terminated, truncated, info))
    }

    /// The robot's position, m.
    #[getter]
    fn position_m(&self) -> [f64; 3] {
        self.sim.position_m().into()
    }

    /// The true signed distance from the robot's centre to the nearest obstacle, m.
    #[getter]
    fn true_distance_m(&self) -> f64 {
        self.world.distance(&Point3::from(self.sim.position_m()))
    }

    /// The robot's collision radius r, m.
    #[getter]
    fn robot_radius_m(&self) -> f64 {
        self.robot_radius_m
    }

    /// The number of control inputs of the controller's model.
    #[getter]
    fn model_input_dim(&self) -> usize {
        self.controller.model().input_dim()
    }
}
