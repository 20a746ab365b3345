#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod distance;
mod error;
mod governor;
mod grid;
mod map;
mod planner;
mod synthetic;

pub use distance::{ObstacleDistance, ScanDistanceField, SensorResolution};
pub use error::GovernorError;
pub use governor::{
    Governor, GovernorConfig, GovernorStatus, GovernorStep, Lifting, ProjectedGoal, VerticalHeading,
    lifted_rotation, local_projected_goal, pitch_limited_rotation,
};
pub use grid::{Aabb, VoxelIndex, segment_voxels, voxel_center};
pub use map::{Carving, InsertStats, MapConfig, MapTuning, OccupancyMap, UnknownDistance, VoxelState};
pub use planner::{
    Plan, PlanStatus, Planner, PlannerConfig, UnknownSpace, path_clear, path_length_m, segment_clear,
    voxel_traversable,
};
pub use synthetic::{Canopy, LidarPattern, SyntheticForest, Trunk};
