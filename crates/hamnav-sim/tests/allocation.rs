//! Rotor allocation under thrust bounds (`RotorAllocator`): within the bounds the QP's thrusts
//! are the unconstrained least-squares thrusts (the exact inverse of the full-rank allocation
//! matrix) and make the wrench asked for; beyond them every thrust stays in its bounds, the
//! deficit is reported as the difference between the wrench made and the one asked for, and no
//! thrusts within the bounds make a smaller weighted error; bad bounds are errors naming the
//! field and the value.

use hamnav_sim::{Multirotor, RotorAllocator, RotorLimits};
use nalgebra::{DMatrix, DVector, Vector6};
use rand::{Rng, SeedableRng};

fn robot() -> Multirotor {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/hexarotor.urdf");
    Multirotor::from_urdf_file(p).unwrap()
}

fn hover(robot: &Multirotor) -> Vector6<f64> {
    // The body wrench that holds the level robot still: its weight, upwards, no torque.
    Vector6::new(0.0, 0.0, robot.mass_kg() * 9.80665, 0.0, 0.0, 0.0)
}

/// `|W (A t - u)|^2` with the default priorities, torques over the arm length.
fn weighted_error(robot: &Multirotor, t: &[f64], u: &Vector6<f64>) -> f64 {
    let a: DMatrix<f64> = robot.allocation_matrix();
    let e = &a * DVector::from_column_slice(t) - DVector::from_column_slice(u.as_slice());
    let l = robot.arm_length_m();
    let w = hamnav_sim::DEFAULT_WRENCH_WEIGHTS;
    (0..6).map(|i| if i < 3 { (w[i] * e[i]).powi(2) } else { (w[i] * e[i] / l).powi(2) }).sum()
}

#[test]
fn within_the_bounds_the_qp_gives_the_exact_inverse() {
    let robot = robot();
    let alloc = RotorAllocator::new(&robot, RotorLimits::default()).unwrap();
    assert_eq!(alloc.rotors(), 6);
    let a = robot.allocation_matrix();
    let a_inv = a.clone().try_inverse().unwrap();
    let u = hover(&robot) + Vector6::new(0.01, -0.02, 0.03, 1e-4, -2e-4, 5e-5);
    let exact: Vec<f64> = (&a_inv * DVector::from_column_slice(u.as_slice())).iter().copied().collect();
    assert!(exact.iter().all(|&t| t > 0.0 && t < 0.15), "{exact:?}");
    // The fast path returns A^+ u itself.
    let fast = alloc.allocate(&u).unwrap();
    assert!(!fast.solved_qp && !fast.is_saturated());
    for (t, e) in fast.thrusts_n.iter().zip(&exact) {
        assert!((t - e).abs() < 1e-14, "{t} vs {e}");
    }
    assert!(fast.force_deficit_n < 1e-14 && fast.torque_deficit_n_m < 1e-15, "{fast:?}");
    // The QP, solved anyway, lands on the same thrusts (to its tolerances).
    let qp = alloc.allocate_qp(&u).unwrap();
    assert!(qp.solved_qp && !qp.is_saturated(), "{qp:?}");
    for (t, e) in qp.thrusts_n.iter().zip(&exact) {
        assert!((t - e).abs() < 1e-7, "{t} vs {e}");
    }
    assert!(qp.force_deficit_n < 1e-6 && qp.torque_deficit_n_m < 1e-7, "{qp:?}");
}

#[test]
fn beyond_the_bounds_thrusts_stay_in_them_and_the_deficit_is_reported() {
    let robot = robot();
    let limits = RotorLimits { thrust_min_n: 0.0, thrust_max_n: 0.15 };
    let alloc = RotorAllocator::new(&robot, limits).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut saturated_cases = 0;
    for case in 0..40 {
        // Up to 4 g of force and torques up to 3e-3 N m about the hover wrench: many beyond
        // what 0..0.15 N per rotor can make.
        let mut u = hover(&robot);
        for i in 0..3 {
            u[i] += rng.random_range(-1.0..1.0);
            u[3 + i] += rng.random_range(-3e-3..3e-3);
        }
        let out = alloc.allocate(&u).unwrap();
        assert_eq!(out.thrusts_n.len(), 6);
        assert!(out.thrusts_n.iter().all(|&t| (0.0..=0.15).contains(&t)), "case {case}: {:?}", out.thrusts_n);
        // The reported wrench and deficit are those of the thrusts.
        let made = alloc.wrench_of(&out.thrusts_n);
        assert!((made - out.wrench).amax() < 1e-15);
        let d = made - u;
        assert!((d.fixed_rows::<3>(0).norm() - out.force_deficit_n).abs() < 1e-15);
        assert!((d.fixed_rows::<3>(3).norm() - out.torque_deficit_n_m).abs() < 1e-15);
        let w = alloc.weights();
        assert_eq!(w[2], 10.0);
        assert!((w[3] - 10.0 / robot.arm_length_m()).abs() < 1e-12);
        let unconstrained = alloc.unconstrained(&u);
        let outside = unconstrained.iter().any(|&t| !(0.0..=0.15).contains(&t));
        assert_eq!(out.solved_qp, outside, "case {case}");
        if !outside {
            continue;
        }
        saturated_cases += 1;
        // The unconstrained thrusts break a bound, so the wrench cannot be made exactly (A is
        // invertible): a deficit, and a rotor at a bound.
        assert!(out.force_deficit_n + out.torque_deficit_n_m > 1e-6, "case {case}: {out:?}");
        assert!(out.is_saturated(), "case {case}: {out:?}");
        // Optimal: no thrusts within the bounds do better, neither the clipped inverse nor random
        // perturbations of the solution projected back into the bounds.
        let best = weighted_error(&robot, &out.thrusts_n, &u);
        let clipped: Vec<f64> = unconstrained.iter().map(|t| t.clamp(0.0, 0.15)).collect();
        assert!(best <= weighted_error(&robot, &clipped, &u) * (1.0 + 1e-6) + 1e-14, "case {case}");
        for _ in 0..50 {
            let t: Vec<f64> =
                out.thrusts_n.iter().map(|t| (t + rng.random_range(-1e-3..1e-3)).clamp(0.0, 0.15)).collect();
            assert!(best <= weighted_error(&robot, &t, &u) * (1.0 + 1e-6) + 1e-14, "case {case}");
        }
    }
    assert!(saturated_cases >= 10, "only {saturated_cases} of 40 cases saturated");
}

#[test]
fn bad_limits_and_wrenches_are_errors_naming_them() {
    let robot = robot();
    for (limits, field) in [
        (RotorLimits { thrust_min_n: 0.0, thrust_max_n: 0.0 }, "thrust_max_n"),
        (RotorLimits { thrust_min_n: 0.2, thrust_max_n: 0.1 }, "thrust_max_n"),
        (RotorLimits { thrust_min_n: f64::NAN, thrust_max_n: 0.1 }, "thrust_min_n"),
        (RotorLimits { thrust_min_n: 0.0, thrust_max_n: f64::INFINITY }, "thrust_max_n"),
    ] {
        let msg = RotorAllocator::new(&robot, limits).unwrap_err().to_string();
        assert!(msg.contains(field), "{msg}");
    }
    let msg = RotorAllocator::with_weights(&robot, RotorLimits::default(), [1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
        .unwrap_err()
        .to_string();
    assert!(msg.contains("weight 2 = 0"), "{msg}");
    let alloc = RotorAllocator::new(&robot, RotorLimits::default()).unwrap();
    let mut u = hover(&robot);
    u[4] = f64::NAN;
    assert!(alloc.allocate(&u).is_err());
}
