//! What the navigation loop of sections 4 and 5 reports while it runs, behind one trait: the
//! loop reaches logs and progress displays only through a [`Recorder`], so it carries no file
//! format or terminal code of its own. The MCAP log of the `foxglove` feature
//! (`FoxgloveRecorder`) and the app's progress bar implement it; [`NoRecorder`]
//! records nothing; a pair `(A, B)` of recorders records to both.
//!
//! A recorder that [`logs`](Recorder::logs) gets every call at the log's rates (the scenario's
//! `[logging]`), timed as the loop's logging stage; one that does not gets only
//! [`progress`](Recorder::progress) and [`finish`](Recorder::finish), so a run without a log
//! does no logging work.

use anyhow::Result;
use hamnav_governor::OccupancyMap;
use hamnav_sim::{Allocation, Multirotor, World};
use nalgebra::Point3;

use crate::record::ControlSample;

/// Where a run stands, for a progress display (every twelfth control step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Simulated time, s.
    pub t_s: f64,
    /// The run's timeout, s.
    pub timeout_s: f64,
    /// Distance from the robot to the goal, m.
    pub to_goal_m: f64,
    /// The safety margin `Delta E` of the reference in force, m^2.
    pub delta_e_m2: f64,
    /// The robot's speed, m/s.
    pub speed_m_s: f64,
}

/// A sink of what the loop sees. Every method has a default that does nothing.
pub trait Recorder {
    /// Whether this recorder writes a log: only then does the loop call the logging methods
    /// (`start` .. `voxels`) and account their time as the logging stage.
    fn logs(&self) -> bool {
        false
    }

    /// Once, before the first scan: the true world (ground truth, never seen by the navigator)
    /// and the robot.
    fn start(&mut self, world: &World, robot: &Multirotor) -> Result<()> {
        let _ = (world, robot);
        Ok(())
    }

    /// A LiDAR scan's returns (every `[logging] lidar_every`-th scan), world frame.
    fn scan(&mut self, t_s: f64, points: &[Point3<f64>]) -> Result<()> {
        let _ = (t_s, points);
        Ok(())
    }

    /// A new path.
    fn path(&mut self, t_s: f64, path: &[Point3<f64>]) -> Result<()> {
        let _ = (t_s, path);
        Ok(())
    }

    /// A control step (at `[logging] rate_hz`).
    fn control(&mut self, sample: &ControlSample, robot_radius_m: f64) -> Result<()> {
        let _ = (sample, robot_radius_m);
        Ok(())
    }

    /// The rotor allocation of a control step (with rotor limits on: at the log rate and at
    /// every saturated step).
    fn actuation(&mut self, t_s: f64, allocation: &Allocation) -> Result<()> {
        let _ = (t_s, allocation);
        Ok(())
    }

    /// The map around the robot at `p` (every `[logging] voxels_period_s`).
    fn voxels(&mut self, t_s: f64, map: &OccupancyMap, p: &Point3<f64>, radius_m: f64) -> Result<()> {
        let _ = (t_s, map, p, radius_m);
        Ok(())
    }

    /// Where the run stands (called whether or not the recorder logs).
    fn progress(&mut self, progress: &Progress) {
        let _ = progress;
    }

    /// The end of the run, with the final map at `t_end_s` (called whether or not the
    /// recorder logs; a log is complete after it).
    fn finish(&mut self, t_end_s: f64, map: &OccupancyMap) -> Result<()> {
        let _ = (t_end_s, map);
        Ok(())
    }
}

/// Records nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoRecorder;

impl Recorder for NoRecorder {}

impl<R: Recorder + ?Sized> Recorder for &mut R {
    fn logs(&self) -> bool {
        (**self).logs()
    }
    fn start(&mut self, world: &World, robot: &Multirotor) -> Result<()> {
        (**self).start(world, robot)
    }
    fn scan(&mut self, t_s: f64, points: &[Point3<f64>]) -> Result<()> {
        (**self).scan(t_s, points)
    }
    fn path(&mut self, t_s: f64, path: &[Point3<f64>]) -> Result<()> {
        (**self).path(t_s, path)
    }
    fn control(&mut self, sample: &ControlSample, robot_radius_m: f64) -> Result<()> {
        (**self).control(sample, robot_radius_m)
    }
    fn actuation(&mut self, t_s: f64, allocation: &Allocation) -> Result<()> {
        (**self).actuation(t_s, allocation)
    }
    fn voxels(&mut self, t_s: f64, map: &OccupancyMap, p: &Point3<f64>, radius_m: f64) -> Result<()> {
        (**self).voxels(t_s, map, p, radius_m)
    }
    fn progress(&mut self, progress: &Progress) {
        (**self).progress(progress)
    }
    fn finish(&mut self, t_end_s: f64, map: &OccupancyMap) -> Result<()> {
        (**self).finish(t_end_s, map)
    }
}

/// Both recorders: logs when either does; each logging call goes to the ones that log, in
/// order.
impl<A: Recorder, B: Recorder> Recorder for (A, B) {
    fn logs(&self) -> bool {
        self.0.logs() || self.1.logs()
    }
    fn start(&mut self, world: &World, robot: &Multirotor) -> Result<()> {
        both(self, |r| r.start(world, robot))
    }
    fn scan(&mut self, t_s: f64, points: &[Point3<f64>]) -> Result<()> {
        both(self, |r| r.scan(t_s, points))
    }
    fn path(&mut self, t_s: f64, path: &[Point3<f64>]) -> Result<()> {
        both(self, |r| r.path(t_s, path))
    }
    fn control(&mut self, sample: &ControlSample, robot_radius_m: f64) -> Result<()> {
        both(self, |r| r.control(sample, robot_radius_m))
    }
    fn actuation(&mut self, t_s: f64, allocation: &Allocation) -> Result<()> {
        both(self, |r| r.actuation(t_s, allocation))
    }
    fn voxels(&mut self, t_s: f64, map: &OccupancyMap, p: &Point3<f64>, radius_m: f64) -> Result<()> {
        both(self, |r| r.voxels(t_s, map, p, radius_m))
    }
    fn progress(&mut self, progress: &Progress) {
        self.0.progress(progress);
        self.1.progress(progress);
    }
    fn finish(&mut self, t_end_s: f64, map: &OccupancyMap) -> Result<()> {
        self.0.finish(t_end_s, map)?;
        self.1.finish(t_end_s, map)
    }
}

/// A logging call on each recorder of a pair that logs.
fn both<A: Recorder, B: Recorder>(
    pair: &mut (A, B),
    mut call: impl FnMut(&mut dyn Recorder) -> Result<()>,
) -> Result<()> {
    if pair.0.logs() {
        call(&mut pair.0)?;
    }
    if pair.1.logs() {
        call(&mut pair.1)?;
    }
    Ok(())
}
