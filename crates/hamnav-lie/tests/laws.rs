//! Law suites for the SO(3)/SE(3) math. Every suite counts the examples it checked and
//! asserts that it ran on at least 3.

use std::f64::consts::PI;

use hamnav_lie::nalgebra::{Matrix3, Vector3, Vector6};
use hamnav_lie::{
    Pose, coords_dot, coords_from_pose, hat, is_rotation, orthonormality_error, p_cross, pose_from_coords,
    project_to_so3, q_cross, random_rotation, rotation_error, se3_exp, se3_hat, se3_log, se3_vee, so3_exp,
    so3_left_jacobian, so3_left_jacobian_inv, so3_log, so3_right_jacobian, so3_right_jacobian_inv, vee,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::SeedableRng;

const CASES: u32 = 512;

/// Runs `law` on `CASES` examples of `strategy` and asserts that at least 3 ran.
fn check<S: Strategy>(name: &str, strategy: S, law: impl Fn(S::Value) -> Result<(), TestCaseError>)
where
    S::Value: std::fmt::Debug,
{
    let count = std::cell::Cell::new(0usize);
    // A fixed seed: CI runs the same examples every time (a failure reproduces exactly).
    let config = Config { cases: CASES, failure_persistence: None, ..Config::default() };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let result = runner.run(&strategy, |v| {
        count.set(count.get() + 1);
        law(v)
    });
    if let Err(e) = result {
        panic!("law {name} failed: {e}");
    }
    assert!(count.get() >= 3, "law {name} ran on only {} examples", count.get());
}

fn vec3(scale: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-scale..scale, -scale..scale, -scale..scale).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Rotation vectors with angle in [0, pi) and every direction, including tiny angles.
fn rotvec() -> impl Strategy<Value = Vector3<f64>> {
    prop_oneof![
        vec3(1.0)
            .prop_filter("nonzero", |v| v.norm() > 1e-9)
            .prop_flat_map(|axis| { (0.0..PI).prop_map(move |angle| axis.normalize() * angle) }),
        vec3(1e-5),
        vec3(1.0)
            .prop_filter("nonzero", |v| v.norm() > 1e-9)
            .prop_flat_map(|axis| (0.0..1e-6f64).prop_map(move |d| axis.normalize() * (PI - d))),
    ]
}

fn rotation() -> impl Strategy<Value = Matrix3<f64>> {
    any::<u64>().prop_map(|seed| random_rotation(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed)))
}

#[test]
fn vee_inverts_hat() {
    check("vee(hat(w)) = w", vec3(10.0), |w| {
        prop_assert!((vee(&hat(&w)) - w).norm() <= 1e-15 * (1.0 + w.norm()));
        let h = hat(&w);
        prop_assert!((h + h.transpose()).amax() == 0.0);
        Ok(())
    });
}

#[test]
fn hat_is_cross_product() {
    check("hat(a) b = a x b", (vec3(5.0), vec3(5.0)), |(a, b)| {
        prop_assert!((hat(&a) * b - a.cross(&b)).norm() < 1e-13);
        Ok(())
    });
}

#[test]
fn exp_is_a_rotation() {
    check("exp(w) in SO(3)", vec3(20.0), |w| {
        let r = so3_exp(&w);
        prop_assert!(orthonormality_error(&r) < 1e-14, "R^T R - I = {}", orthonormality_error(&r));
        prop_assert!((r.determinant() - 1.0).abs() < 1e-14);
        Ok(())
    });
}

#[test]
fn exp_of_log_is_identity_map() {
    check("exp(log R) = R", rotation(), |r| {
        let w = so3_log(&r);
        prop_assert!(w.norm() <= PI + 1e-12);
        prop_assert!((so3_exp(&w) - r).amax() < 1e-13);
        Ok(())
    });
}

#[test]
fn log_of_exp_is_identity_map() {
    check("log(exp w) = w", rotvec(), |w| {
        let back = so3_log(&so3_exp(&w));
        // Near pi the rotation vector is determined up to sign only at exactly pi.
        let err = (back - w).norm();
        let tol = if w.norm() > PI - 1e-5 { 1e-7 } else { 1e-13 * (1.0 + w.norm()) };
        prop_assert!(err < tol, "w = {w:?}, log(exp w) = {back:?}, err = {err:e}");
        Ok(())
    });
}

#[test]
fn log_near_pi() {
    check(
        "log near pi",
        (vec3(1.0).prop_filter("nonzero", |v| v.norm() > 1e-3), 0.0..1e-3f64),
        |(axis, d)| {
            let a = axis.normalize();
            let w = a * (PI - d);
            let r = so3_exp(&w);
            let back = so3_log(&r);
            prop_assert!((back.norm() - (PI - d)).abs() < 1e-9);
            prop_assert!((so3_exp(&back) - r).amax() < 1e-13);
            if d > 1e-6 {
                prop_assert!((back - w).norm() < 1e-8, "axis flipped: {back:?} vs {w:?}");
            }
            Ok(())
        },
    );
}

#[test]
fn se3_log_near_pi() {
    // Rotation angles within 1e-6 of pi (down to the example that once failed, pi - 1.9e-8 with
    // a 1.4 m translation): exp(log T) must give back the translation to 1e-9 relative.
    check(
        "se3 exp(log T) = T near pi",
        (vec3(3.0), vec3(1.0).prop_filter("nonzero", |v| v.norm() > 1e-3), 0.0..1e-6f64),
        |(rho, axis, d)| {
            let phi = axis.normalize() * (PI - d);
            let t = se3_exp(&Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z));
            let back = se3_exp(&se3_log(&t));
            prop_assert!((back.rotation - t.rotation).amax() < 1e-12);
            prop_assert!((back.translation - t.translation).norm() < 1e-9 * (1.0 + t.translation.norm()));
            Ok(())
        },
    );
    let t = se3_exp(&Vector6::new(-1.3940046517576663, 0.0, 0.0, 0.0, 0.0, 3.141592634937925));
    let back = se3_exp(&se3_log(&t));
    assert!((back.translation - t.translation).norm() < 1e-9 * (1.0 + t.translation.norm()));
}

#[test]
fn exp_is_a_homomorphism_on_one_parameter_subgroups() {
    check("exp((s+t)w) = exp(sw) exp(tw)", (vec3(1.0), -2.0..2.0f64, -2.0..2.0f64), |(w, s, t)| {
        let lhs = so3_exp(&(w * (s + t)));
        let rhs = so3_exp(&(w * s)) * so3_exp(&(w * t));
        prop_assert!((lhs - rhs).amax() < 1e-13);
        Ok(())
    });
}

#[test]
fn adjoint_identity() {
    check("R hat(w) R^T = hat(R w)", (rotation(), vec3(3.0)), |(r, w)| {
        prop_assert!((r * hat(&w) * r.transpose() - hat(&(r * w))).amax() < 1e-13);
        Ok(())
    });
}

#[test]
fn left_jacobian_matches_finite_differences() {
    check("d/dt exp(w + t dw) = hat(J_l dw) exp(w)", (rotvec(), vec3(1.0)), |(w, dw)| {
        prop_assume!(w.norm() < 3.0);
        let h = 1e-6;
        let d = (so3_exp(&(w + dw * h)) - so3_exp(&(w - dw * h))) / (2.0 * h);
        let r = so3_exp(&w);
        let left = vee(&(d * r.transpose()));
        let right = vee(&(r.transpose() * d));
        prop_assert!((left - so3_left_jacobian(&w) * dw).norm() < 1e-8);
        prop_assert!((right - so3_right_jacobian(&w) * dw).norm() < 1e-8);
        Ok(())
    });
}

#[test]
fn jacobian_inverses() {
    check("J J^-1 = I", rotvec(), |w| {
        prop_assume!(w.norm() < 3.0);
        let e1 = so3_left_jacobian(&w) * so3_left_jacobian_inv(&w) - Matrix3::identity();
        let e2 = so3_right_jacobian(&w) * so3_right_jacobian_inv(&w) - Matrix3::identity();
        prop_assert!(e1.amax() < 1e-12 && e2.amax() < 1e-12);
        Ok(())
    });
}

#[test]
fn projection_onto_so3() {
    check("project(R + noise) is the nearest rotation", (rotation(), vec3(1e-3), vec3(1e-3)), |(r, a, b)| {
        let noisy = r + a * b.transpose() + hat(&a) * 1e-3;
        let p = project_to_so3(&noisy).unwrap();
        prop_assert!(is_rotation(&p, 1e-14));
        prop_assert!((p - r).amax() < 1e-4);
        // A rotation projects onto itself.
        prop_assert!((project_to_so3(&r).unwrap() - r).amax() < 1e-14);
        Ok(())
    });
    assert!(project_to_so3(&Matrix3::from_element(f64::NAN)).is_none());
    // A reflection is mapped to a proper rotation.
    let refl = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    assert!(project_to_so3(&refl).unwrap().determinant() > 0.0);
}

#[test]
fn rotation_error_is_sin_theta_axis() {
    check("e_R = sin(theta) a", (rotation(), rotvec()), |(r_star, w)| {
        let r = r_star * so3_exp(&w);
        let e = rotation_error(&r, &r_star);
        let expected = if w.norm() > 0.0 { w.normalize() * w.norm().sin() } else { w };
        prop_assert!((e - expected).norm() < 1e-12);
        // Definition: (R*^T R - R^T R*)^vee / 2 with vee of a skew matrix.
        let m = r_star.transpose() * r - r.transpose() * r_star;
        let direct = Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)]) / 2.0;
        prop_assert!((e - direct).norm() < 1e-14);
        Ok(())
    });
}

#[test]
fn random_rotations_are_rotations_and_seeded() {
    check("random_rotation in SO(3)", any::<u64>(), |seed| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let r = random_rotation(&mut rng);
        prop_assert!(is_rotation(&r, 1e-14));
        let again = random_rotation(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        prop_assert_eq!(r, again);
        Ok(())
    });
    // Uniformity: the mean of a Haar-distributed rotation matrix is 0.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let n = 20_000;
    let mean = (0..n).map(|_| random_rotation(&mut rng)).sum::<Matrix3<f64>>() / n as f64;
    assert!(mean.amax() < 0.03, "mean rotation {mean}");
}

#[test]
fn se3_exp_log_and_hat_vee() {
    let twist =
        (vec3(3.0), rotvec()).prop_map(|(rho, phi)| Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z));
    check("se3 exp(log T) = T, vee(hat xi) = xi", twist, |xi| {
        prop_assert!((se3_vee(&se3_hat(&xi)) - xi).norm() < 1e-15);
        let t = se3_exp(&xi);
        prop_assert!(is_rotation(&t.rotation, 1e-13));
        let back = se3_exp(&se3_log(&t));
        prop_assert!((back.rotation - t.rotation).amax() < 1e-12);
        prop_assert!((back.translation - t.translation).norm() < 1e-9 * (1.0 + t.translation.norm()));
        if xi.fixed_rows::<3>(3).norm() < 3.0 {
            prop_assert!((se3_log(&t) - xi).norm() < 1e-10);
        }
        // The matrix exponential of the 4x4 hat equals se3_exp (series, small twists).
        let small = xi * 0.1;
        let m = se3_hat(&small);
        let mut sum = hamnav_lie::nalgebra::Matrix4::identity();
        let mut term = sum;
        for k in 1..30 {
            term = term * m / k as f64;
            sum += term;
        }
        prop_assert!((sum - se3_exp(&small).to_homogeneous()).amax() < 1e-13);
        Ok(())
    });
}

#[test]
fn pose_group_laws() {
    let pose = || (rotation(), vec3(5.0)).prop_map(|(r, t)| Pose::new(r, t));
    check("T T^-1 = I, associativity", (pose(), pose(), pose()), |(a, b, c)| {
        let e = a.compose(&a.inverse());
        prop_assert!((e.rotation - Matrix3::identity()).amax() < 1e-14 && e.translation.norm() < 1e-13);
        let l = a.compose(&b).compose(&c);
        let r = a.compose(&b.compose(&c));
        prop_assert!(
            (l.rotation - r.rotation).amax() < 1e-13 && (l.translation - r.translation).norm() < 1e-12
        );
        prop_assert!(is_rotation(&l.rotation, 1e-13));
        Ok(())
    });
}

#[test]
fn coords_roundtrip_and_q_cross_kinematics() {
    let state = (rotation(), vec3(5.0), vec3(2.0), vec3(3.0));
    check("q^x zeta = (R v, rows of R hat(w))", state, |(r, p, v, w)| {
        let q = coords_from_pose(&p, &r);
        let (p2, r2) = pose_from_coords(&q);
        prop_assert_eq!(p2, p);
        prop_assert_eq!(r2, r);
        let zeta = Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        let q_dot = q_cross(&q) * zeta;
        prop_assert!((q_dot - coords_dot(&q, &zeta)).norm() < 1e-13);
        let expected = coords_from_pose(&(r * v), &(r * hat(&w)));
        prop_assert!((q_dot - expected).norm() < 1e-13);
        // Finite time: q(h) along exp agrees with q + h q' to first order.
        let h = 1e-7;
        let qh = coords_from_pose(&(p + r * v * h), &(r * so3_exp(&(w * h))));
        prop_assert!(((qh - q) / h - q_dot).norm() < 1e-5);
        Ok(())
    });
}

#[test]
fn p_cross_matches_cross_products() {
    check(
        "p^x zeta = (p_v x w, p_v x v + p_w x w)",
        (vec3(2.0), vec3(2.0), vec3(2.0), vec3(2.0)),
        |(pv, pw, v, w)| {
            let m = Vector6::new(pv.x, pv.y, pv.z, pw.x, pw.y, pw.z);
            let zeta = Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
            let out = p_cross(&m) * zeta;
            let top = pv.cross(&w);
            let bottom = pv.cross(&v) + pw.cross(&w);
            prop_assert!(
                (out - Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z)).norm() < 1e-13
            );
            // p^x is skew-symmetric, so it does no work: zeta^T p^x zeta = 0.
            prop_assert!((zeta.dot(&out)).abs() < 1e-12);
            Ok(())
        },
    );
}
