#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod allocation;
mod flight;
mod geometric;
mod lidar;
mod pid;
mod robot;
mod simulator;
mod world;

pub use allocation::{Allocation, AllocationError, DEFAULT_WRENCH_WEIGHTS, RotorAllocator, RotorLimits};
pub use flight::{HoldSchedule, RecordedFlight, fly_holds};
pub use geometric::{GeometricController, GeometricGains};
pub use lidar::{Lidar, LidarConfig, LidarError, Scan, SensorMount};
pub use pid::{PidController, PidError, PidGains};
pub use robot::{
    CollisionRadiusSource, Multirotor, PAPER_HEXAROTOR_URDF, RobotError, Rotor, Visual, VisualGeometry,
};
/// The former name of [`Multirotor`], which models any multirotor read from URDF (the paper's
/// hexarotor, the quadrotor), kept for one release.
#[deprecated(since = "0.1.0", note = "renamed `Multirotor`: it models any multirotor read from URDF")]
pub type Hexarotor = Multirotor;
pub use simulator::{STATE_ROTATION_TOLERANCE, SimError, Simulator, SimulatorConfig};
pub use world::{
    Bounds, ClearZone, ClutteredConfig, CustomWorldConfig, ForestConfig, MeshConfig, MeshObstacle, Primitive,
    Shortfall, TriangleMesh, World, WorldConfig, WorldError, read_mesh_file, rotation_from_rpy,
};
#[doc(hidden)]
pub use world::{brute_force_cast_ray, brute_force_distance};
