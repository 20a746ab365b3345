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
