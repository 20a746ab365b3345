//! SO(3): the hat/vee maps, the exponential and logarithm (accurate near 0 and near pi),
//! the left and right Jacobians used by geometric integrators, projection onto SO(3),
//! uniform random rotations, and the rotation error of eq. (coordinate_error),
//! `(R*^T R - R^T R*)^vee / 2`.
//!
//! The hat map is the one of section 2 of the paper: `hat(w) v = w x v`.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Below this angle (rad) the closed forms switch to Taylor series.
const SMALL_ANGLE: f64 = 1e-4;

/// The hat map `R^3 -> so(3)`: the skew-symmetric matrix with `hat(w) v = w x v`.
#[inline]
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// The vee map `so(3) -> R^3`, the inverse of [`hat`]. For a matrix that is not exactly
/// skew-symmetric it returns the vee of its skew-symmetric part.
#[inline]
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(0.5 * (m[(2, 1)] - m[(1, 2)]), 0.5 * (m[(0, 2)] - m[(2, 0)]), 0.5 * (m[(1, 0)] - m[(0, 1)]))
}

/// The exponential map `so(3) -> SO(3)` (Rodrigues' formula), with Taylor series near 0.
#[inline]
pub fn so3_exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let (a, b) = if theta < SMALL_ANGLE {
        (1.0 - theta2 / 6.0 * (1.0 - theta2 / 20.0), 0.5 - theta2 / 24.0 * (1.0 - theta2 / 30.0))
    } else {
        let (s, c) = theta.sin_cos();
        (s / theta, (1.0 - c) / theta2)
    };
    let k = hat(w);
    Matrix3::identity() + k * a + k * k * b
}

/// The logarithm map `SO(3) -> R^3` (the rotation vector, angle in `[0, pi]`).
///
/// Accurate near the identity (series for `theta / sin(theta)`) and near `pi` (the axis is
/// read from the symmetric part of `R`, where the skew-symmetric part vanishes).
pub fn so3_log(r: &Matrix3<f64>) -> Vector3<f64> {
    // v = sin(theta) * axis, c = cos(theta).
    let v = vee(r);
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let s = v.norm();
    let theta = s.atan2(c);
    if theta < SMALL_ANGLE {
        // theta / sin(theta) = 1 + theta^2/6 + 7 theta^4 / 360 + ...
        let t2 = theta * theta;
        return v * (1.0 + t2 / 6.0 + 7.0 * t2 * t2 / 360.0);
    }
    if c > -0.5 {
        // theta < 2 pi / 3: the skew part determines the axis well.
        return v * (theta / s);
    }
    // Near pi: (R + R^T)/2 = c I + (1 - c) a a^T.
    let sym = (r + r.transpose()) * 0.5;
    let b = (sym - Matrix3::identity() * c) / (1.0 - c);
    let mut k = 0;
    for i in 1..3 {
        if b[(i, i)] > b[(k, k)] {
            k = i;
        }
    }
    let mut axis: Vector3<f64> = b.column(k).into_owned() / b[(k, k)].max(0.0).sqrt();
    axis /= axis.norm();
    if axis.dot(&v) < 0.0 {
        axis = -axis;
    }
    axis * theta
}

/// The left Jacobian of SO(3): `d/dt exp(w) = hat(J_l(w) w') exp(w)`.
pub fn so3_left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let (a, b) = if theta < SMALL_ANGLE {
        (0.5 - theta2 / 24.0 * (1.0 - theta2 / 30.0), 1.0 / 6.0 - theta2 / 120.0 * (1.0 - theta2 / 42.0))
    } else {
        let (s, c) = theta.sin_cos();
        ((1.0 - c) / theta2, (theta - s) / (theta2 * theta))
    };
    let k = hat(w);
    Matrix3::identity() + k * a + k * k * b
}

/// The inverse of [`so3_left_jacobian`] (singular at `|w| = 2 pi`).
pub fn so3_left_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = w.norm_squared();
    let theta = theta2.sqrt();
    let b = if theta < SMALL_ANGLE {
        1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    } else {
        // (1 + cos) / sin = cot(theta / 2), evaluated without the cancellation of 1 + cos
        // near pi (which cost 1e-9 relative accuracy at pi - 2e-8).
        1.0 / theta2 - 1.0 / (2.0 * theta * (0.5 * theta).tan())
    };
    let k = hat(w);
    Matrix3::identity() - k * 0.5 + k * k * b
}

/// The right Jacobian of SO(3): `d/dt exp(w) = exp(w) hat(J_r(w) w')`; `J_r(w) = J_l(-w)`.
pub fn so3_right_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    so3_left_jacobian(&(-w))
}

/// The inverse of [`so3_right_jacobian`]. A body-frame angular velocity `omega` moves the
/// local coordinate `theta` of `R = R0 exp(theta)` as `theta' = J_r(theta)^-1 omega`; this is
/// the map the Runge-Kutta-Munthe-Kaas integrators use.
pub fn so3_right_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    so3_left_jacobian_inv(&(-w))
}

/// The rotation error `(R*^T R - R^T R*)^vee / 2` of eq. (coordinate_error), without the
/// gain `k_R`. It is `sin(theta) a` for the relative rotation `R*^T R = exp(theta a)`.
#[inline]
pub fn rotation_error(r: &Matrix3<f64>, r_star: &Matrix3<f64>) -> Vector3<f64> {
    // vee() of a matrix already takes half of (M - M^T).
    vee(&(r_star.transpose() * r))
}

/// The nearest rotation matrix to `m` in the Frobenius norm (the polar factor, via SVD).
///
/// Returns `None` for a matrix with a non-finite entry.
pub fn project_to_so3(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    let svd = m.svd(true, true);
    let u = svd.u?;
    let v_t = svd.v_t?;
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Some(u * d * v_t)
}

/// `max_ij |(R^T R - I)_ij|`: how far `r` is from having orthonormal columns.
#[inline]
pub fn orthonormality_error(r: &Matrix3<f64>) -> f64 {
    (r.transpose() * r - Matrix3::identity()).amax()
}

/// Whether `r` is a rotation: `R^T R = I` within `tol` (entrywise) and `det R > 0`.
#[inline]
pub fn is_rotation(r: &Matrix3<f64>, tol: f64) -> bool {
    r.iter().all(|x| x.is_finite()) && orthonormality_error(r) <= tol && r.determinant() > 0.0
}

/// A rotation drawn uniformly (Haar measure) from SO(3), with Shoemake's method. The rotation
/// depends only on the numbers drawn from `rng`, so a seeded generator gives the same rotation.
#[cfg(feature = "rand")]
pub fn random_rotation<R: rand::Rng + ?Sized>(rng: &mut R) -> Matrix3<f64> {
    rotation_from_uniform([rng.random(), rng.random(), rng.random()])
}

/// Shoemake's map from three numbers uniform in [0, 1) to a rotation uniform on SO(3): the core
/// of `random_rotation` (feature `rand`), usable with any source of random numbers.
pub fn rotation_from_uniform(u: [f64; 3]) -> Matrix3<f64> {
    let u1 = u[0];
    let u2 = u[1] * std::f64::consts::TAU;
    let u3 = u[2] * std::f64::consts::TAU;
    let a = (1.0 - u1).sqrt();
    let b = u1.sqrt();
    let q = Quaternion::new(a * u2.sin(), a * u2.cos(), b * u3.sin(), b * u3.cos());
    UnitQuaternion::from_quaternion(q).to_rotation_matrix().into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_at_exactly_pi_is_pi() {
        for axis in [Vector3::x(), Vector3::y(), Vector3::z(), Vector3::new(1.0, 2.0, -2.0) / 3.0] {
            let r = so3_exp(&(axis * std::f64::consts::PI));
            let w = so3_log(&r);
            assert!((w.norm() - std::f64::consts::PI).abs() < 1e-12);
            assert!((so3_exp(&w) - r).amax() < 1e-12);
        }
    }

    #[test]
    fn left_jacobian_inverse_is_inverse_at_small_angles() {
        let w = Vector3::new(1e-6, -2e-6, 3e-7);
        let e = so3_left_jacobian(&w) * so3_left_jacobian_inv(&w) - Matrix3::identity();
        assert!(e.amax() < 1e-15);
    }
}
