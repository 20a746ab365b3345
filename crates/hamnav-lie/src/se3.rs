//! SE(3): rigid transforms `world_from_body`, the se(3) hat/vee maps and the exponential and
//! logarithm. Twists are ordered as in the paper's generalized velocity `zeta = [v, w]`:
//! translation first, rotation second.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3, Vector6};

use crate::so3::{hat, so3_exp, so3_left_jacobian, so3_left_jacobian_inv, so3_log, vee};

/// A rigid transform `x_to = rotation * x_from + translation`. Name values after the frames
/// they map, e.g. `world_from_body`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation part (a rotation matrix).
    pub rotation: Matrix3<f64>,
    /// Translation part, in metres.
    pub translation: Vector3<f64>,
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// A transform from its rotation and translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self { rotation, translation }
    }

    /// The composition `self * other` (apply `other` first).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose { rotation: rt, translation: -(rt * self.translation) }
    }

    /// Maps a point.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p.coords + self.translation)
    }

    /// The 4 x 4 homogeneous matrix.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// The se(3) hat map: `[rho, phi] -> [[hat(phi), rho], [0, 0]]`.
pub fn se3_hat(xi: &Vector6<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&hat(&xi.fixed_rows::<3>(3).into_owned()));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&xi.fixed_rows::<3>(0));
    m
}

/// The se(3) vee map, the inverse of [`se3_hat`] (reads the skew part of the rotation block).
pub fn se3_vee(m: &Matrix4<f64>) -> Vector6<f64> {
    let phi = vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
    let rho = m.fixed_view::<3, 1>(0, 3);
    Vector6::new(rho[0], rho[1], rho[2], phi.x, phi.y, phi.z)
}

/// The exponential map `se(3) -> SE(3)` of a twist `[rho, phi]`:
/// `R = exp(phi)`, `t = J_l(phi) rho`.
pub fn se3_exp(xi: &Vector6<f64>) -> Pose {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let phi = xi.fixed_rows::<3>(3).into_owned();
    Pose { rotation: so3_exp(&phi), translation: so3_left_jacobian(&phi) * rho }
}

/// The logarithm map `SE(3) -> se(3)`, the inverse of [`se3_exp`] for rotation angles below pi.
pub fn se3_log(pose: &Pose) -> Vector6<f64> {
    let phi = so3_log(&pose.rotation);
    let rho = so3_left_jacobian_inv(&phi) * pose.translation;
    Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
}
