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
    CollisionRadiusSource, Hexarotor, PAPER_HEXAROTOR_URDF, RobotError, Rotor, Visual, VisualGeometry,
};
pub use simulator::{STATE_ROTATION_TOLERANCE, SimError, Simulator, SimulatorConfig};
pub use world::{
    Bounds, ClearZone, ClutteredConfig, CustomWorldConfig, ForestConfig, MeshConfig, MeshObstacle, Primitive,
    Shortfall, TriangleMesh, World, WorldConfig, WorldError, read_mesh_file, rotation_from_rpy,
};
#[doc(hidden)]
pub use world::{brute_force_cast_ray, brute_force_distance};
