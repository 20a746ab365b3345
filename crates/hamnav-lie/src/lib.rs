#![doc = include_str!("../README.md")]
#![cfg_attr(not(test), warn(clippy::unwrap_used))]

mod coords;
mod se3;
mod so3;

pub use coords::{Matrix12x6, Vector12, coords_dot, coords_from_pose, p_cross, pose_from_coords, q_cross};
pub use se3::{Pose, se3_exp, se3_hat, se3_log, se3_vee};
pub use so3::{
    hat, is_rotation, orthonormality_error, project_to_so3, rotation_error, rotation_from_uniform, so3_exp,
    so3_left_jacobian, so3_left_jacobian_inv, so3_log, so3_right_jacobian, so3_right_jacobian_inv, vee,
};

#[cfg(feature = "rand")]
pub use so3::random_rotation;

/// Re-exported so that users of this crate name the same nalgebra types.
pub use nalgebra;
