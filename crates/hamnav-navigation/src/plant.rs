//! The plant the navigation loop flies ([`Plant`]): the robot's true state, the input held
//! over each physics step, the LiDAR, and the true distance `d(p, O)` of the truth check
//! (`d(p, O) > r` at every physics step) and the premise monitors. The navigator never reads
//! the true distance: it knows the world only through the scans.
//!
//! [`SimulatedPlant`] is hamnav's: the true rigid body of the scenario's URDF in
//! `hamnav_sim::Simulator`, a simulated LiDAR ray-casting a `World`. Another project drives the
//! loop with its own simulator (or a robot with a motion-capture truth) through
//! [`run_plant`](crate::run_plant).

use anyhow::Result;
use hamnav_hamiltonian::{RigidBody, VelocityState};
use hamnav_sim::{Lidar, Scan, Simulator, World};
use nalgebra::Point3;

/// What the navigation loop needs of the robot it flies. The loop calls, per control step,
/// [`set_input`](Plant::set_input) once and [`step`](Plant::step) once per physics step
/// (`[rates] physics_hz / control_hz` of them), and [`scan_into`](Plant::scan_into) at the
/// LiDAR's rate.
pub trait Plant {
    /// Time since the start, s.
    fn time_s(&self) -> f64;

    /// The robot's true state (`world_from_body` pose and body-frame twist).
    fn state(&self) -> &VelocityState;

    /// Physics steps taken since the start.
    fn physics_steps(&self) -> u64;

    /// Applies the input `u` (one entry per model input), held until the next call.
    fn set_input(&mut self, u: &[f64]) -> Result<()>;

    /// Advances the plant by one physics step (`1 / [rates] physics_hz`).
    fn step(&mut self) -> Result<()>;

    /// A LiDAR scan from the current pose, taken at `t_s`, into `scan` (cleared first).
    fn scan_into(&mut self, t_s: f64, scan: &mut Scan);

    /// The true distance `d(p, O)` from `p` to the nearest obstacle, m (negative inside one):
    /// the truth check and the premise monitors, never the navigator.
    fn true_distance_m(&self, p: &Point3<f64>) -> f64;

    /// The simulated world, when there is one: the default map bounds, the log's geometry and
    /// the world's generation shortfalls in the summary (default: none).
    fn world(&self) -> Option<&World> {
        None
    }

    /// Replaces the robot's rigid body (a payload picked up mid-flight, `[disturbance.payload]`).
    /// The default refuses: a plant that cannot change its body cannot fly that scenario.
    fn replace_body(&mut self, body: RigidBody) -> Result<()> {
        let _ = body;
        anyhow::bail!(
            "this plant cannot change its rigid body: `[disturbance.payload]` needs a plant that can"
        )
    }
}

/// hamnav's plant: the true rigid body in the simulator (geometric RKMK4 at the physics rate)
/// and a simulated LiDAR ray-casting `world`, which also gives the true distance.
pub struct SimulatedPlant<'w> {
    sim: Simulator,
    lidar: Lidar,
    world: &'w World,
}

impl<'w> SimulatedPlant<'w> {
    /// The simulator `sim` (at the start state) and `lidar` in `world`.
    pub fn new(sim: Simulator, lidar: Lidar, world: &'w World) -> Self {
        Self { sim, lidar, world }
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }
}

impl Plant for SimulatedPlant<'_> {
    fn time_s(&self) -> f64 {
        self.sim.time_s()
    }

    fn state(&self) -> &VelocityState {
        self.sim.state()
    }

    fn physics_steps(&self) -> u64 {
        self.sim.step_count()
    }

    fn set_input(&mut self, u: &[f64]) -> Result<()> {
        Ok(self.sim.set_input(u)?)
    }

    fn step(&mut self) -> Result<()> {
        self.sim.step();
        Ok(())
    }

    fn scan_into(&mut self, t_s: f64, scan: &mut Scan) {
        self.lidar.scan_into(self.world, &self.sim.pose(), t_s, scan);
    }

    fn true_distance_m(&self, p: &Point3<f64>) -> f64 {
        self.world.distance(p)
    }

    fn world(&self) -> Option<&World> {
        Some(self.world)
    }

    fn replace_body(&mut self, body: RigidBody) -> Result<()> {
        Ok(self.sim.replace_model(body)?)
    }
}

#[cfg(test)]
mod tests {
    use hamnav_hamiltonian::Integrator;
    use hamnav_sim::{Hexarotor, SimulatorConfig};
    use nalgebra::{Matrix3, Vector3};

    use super::*;
    use crate::{NoRecorder, RunOptions, ScenarioConfig, run_plant};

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
            Simulator::new(Hexarotor::paper().rigid_body().clone(), &config, &x0).expect("a valid simulator"),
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
        let body = Hexarotor::paper().rigid_body().clone();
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
