//! The paper's generalized coordinates `q = [p, r1, r2, r3]` in R^12 (position, then the
//! rows of the rotation matrix `R = world_from_body`), and the operators `q^x` (12 x 6) and
//! `p^x` (6 x 6) of Hamilton's equations on SE(3), eq. (Ham_sys_pf_nlin):
//! `q' = q^x zeta` and `p' = -q^x^T dH/dq + p^x dH/dp + B u`.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6};

use crate::so3::hat;

/// A vector of R^12, the type of the generalized coordinates `q`.
pub type Vector12 = SVector<f64, 12>;
/// A 12 x 6 matrix, the type of `q^x`.
pub type Matrix12x6 = SMatrix<f64, 12, 6>;

/// `q = [p, r1, r2, r3]` from a position and a rotation `world_from_body` (rows `r_i`).
#[inline]
pub fn coords_from_pose(position: &Vector3<f64>, rotation: &Matrix3<f64>) -> Vector12 {
    let mut q = Vector12::zeros();
    q.fixed_rows_mut::<3>(0).copy_from(position);
    for i in 0..3 {
        for j in 0..3 {
            q[3 + 3 * i + j] = rotation[(i, j)];
        }
    }
    q
}

/// The position and rotation stored in `q = [p, r1, r2, r3]`.
#[inline]
pub fn pose_from_coords(q: &Vector12) -> (Vector3<f64>, Matrix3<f64>) {
    let p = Vector3::new(q[0], q[1], q[2]);
    let r = Matrix3::new(q[3], q[4], q[5], q[6], q[7], q[8], q[9], q[10], q[11]);
    (p, r)
}

/// The operator `q^x` (12 x 6) of section 2: `[[R, 0], [0, hat(r1)], [0, hat(r2)], [0, hat(r3)]]`,
/// so that `q' = q^x zeta` gives `p' = R v` and `R' = R hat(w)`.
pub fn q_cross(q: &Vector12) -> Matrix12x6 {
    let (_, r) = pose_from_coords(q);
    let mut m = Matrix12x6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    for i in 0..3 {
        let ri = Vector3::new(q[3 + 3 * i], q[4 + 3 * i], q[5 + 3 * i]);
        m.fixed_view_mut::<3, 3>(3 + 3 * i, 3).copy_from(&hat(&ri));
    }
    m
}

/// The operator `p^x` (6 x 6) of section 2 for a momentum `[p_v, p_w]`:
/// `[[0, hat(p_v)], [hat(p_v), hat(p_w)]]`.
pub fn p_cross(momentum: &Vector6<f64>) -> Matrix6<f64> {
    let hv = hat(&momentum.fixed_rows::<3>(0).into_owned());
    let hw = hat(&momentum.fixed_rows::<3>(3).into_owned());
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&hv);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&hv);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&hw);
    m
}

/// `q' = q^x zeta` computed without forming `q^x`: `p' = R v`, `r_i' = r_i x w`.
#[inline]
pub fn coords_dot(q: &Vector12, zeta: &Vector6<f64>) -> Vector12 {
    let (_, r) = pose_from_coords(q);
    let v = Vector3::new(zeta[0], zeta[1], zeta[2]);
    let w = Vector3::new(zeta[3], zeta[4], zeta[5]);
    let mut out = Vector12::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&(r * v));
    for i in 0..3 {
        let ri = Vector3::new(q[3 + 3 * i], q[4 + 3 * i], q[5 + 3 * i]);
        out.fixed_rows_mut::<3>(3 + 3 * i).copy_from(&ri.cross(&w));
    }
    out
}
