//! The control law, the desired Hamiltonian and the coordinate error as math: the equilibrium,
//! exact matching `B u = w_d`, `e` as the gradient of the potential terms of `H_d` (finite
//! differences, matrix `K_R`), positive definiteness of `H_d`, the safety margin, and every error.

mod common;

use common::{ConstantInput, WarpedBody};
use hamnav_control::{
    ControlConfig, ControlError, Controller, DesiredEnergy, Gains, Reference, TrialDistribution,
    attitude_error_rad, coordinate_error, desired_energy, energy_radius_m, safety_margin_m2,
};
use hamnav_hamiltonian::{
    Dynamics, HamiltonianModel, ModelConfig, NeuralHamiltonian, RigidBody, STANDARD_GRAVITY_M_S2,
    VelocityState,
};
use hamnav_lie::nalgebra::{Dyn, Matrix3, Matrix6, OMatrix, U6, Vector3, Vector6};
use hamnav_lie::{coords_from_pose, pose_from_coords, random_rotation, rotation_error, so3_exp};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_spd(rng: &mut ChaCha8Rng, scale: f64) -> Matrix3<f64> {
    let a = Matrix3::from_fn(|_, _| rng.random::<f64>() - 0.5);
    (a * a.transpose() + Matrix3::identity() * 0.1) * scale
}

fn random_gains(rng: &mut ChaCha8Rng) -> Gains {
    Gains::new(
        0.1 + rng.random::<f64>(),
        random_spd(rng, 1e-3),
        0.05 + rng.random::<f64>(),
        random_spd(rng, 1e-4),
    )
    .unwrap()
}

#[test]
fn at_the_reference_at_rest_the_input_holds_gravity_and_h_d_is_zero() {
    let body = RigidBody::paper_hexarotor();
    let mut controller = Controller::new(&body, ControlConfig::paper_hexarotor()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..50 {
        let r = random_rotation(&mut rng);
        let p = Vector3::new(rng.random(), rng.random(), rng.random());
        let reference = Reference::new(p, r).unwrap();
        let x = VelocityState::from_pose(&p, &r, &Vector3::zeros(), &Vector3::zeros());
        let out = controller.compute(&x, &reference, 1.5).unwrap();
        // Zero up to the rounding of R^T R = I in tr(K_R (I - R*^T R)) / 2.
        assert!(out.desired_hamiltonian_j.abs() <= 8.0 * f64::EPSILON * controller.gains().k_r().trace());
        assert!((out.safety_margin_m2 - 2.25).abs() < 1e-15 && out.is_safe());
        assert!(out.coordinate_error.norm() < 1e-18 && out.attitude_error_rad < 1e-7);
        // u = [R^T m g e3; 0]: the body-frame force that holds the weight.
        let hold = r.transpose() * Vector3::new(0.0, 0.0, body.mass_kg() * STANDARD_GRAVITY_M_S2);
        let u = out.u();
        assert_eq!(u.len(), 6);
        for i in 0..3 {
            assert!((u[i] - hold[i]).abs() < 1e-15 && u[3 + i].abs() < 1e-15);
        }
    }
}

/// For an invertible `B` the input reaches the desired wrench exactly, with the true model and
/// with a configuration-dependent one, and the `(q, zeta)` and `(q, p)` entry points agree.
#[test]
fn the_input_matches_the_desired_wrench() {
    let body = RigidBody::paper_hexarotor();
    let warped = WarpedBody::new(11, 0.05);
    let models: [&dyn HamiltonianModel; 2] = [&body, &warped];
    let dist = TrialDistribution::paper_hexarotor();
    for model in models {
        let mut controller = Controller::new(model, ControlConfig::paper_hexarotor()).unwrap();
        let mut dynamics = Dynamics::new(model);
        for i in 0..200 {
            let trial = dist.sample(5, i);
            let out = controller.compute(&trial.start, &trial.reference, 2.0).unwrap();
            assert!(out.matching_residual <= 1e-12 * out.desired_wrench.norm(), "{}", out.matching_residual);
            let xm = dynamics.to_momentum(&trial.start).unwrap();
            let out_m = controller.compute_momentum(&xm, &trial.reference, 2.0).unwrap();
            for (a, b) in out.u().iter().zip(out_m.u()) {
                assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "{a} vs {b}");
            }
            assert!(
                (out.desired_hamiltonian_j - out_m.desired_hamiltonian_j).abs()
                    <= 1e-12 * out.desired_hamiltonian_j
            );
            // The (q, zeta) entry point uses the model's p = M zeta.
            assert!((out.momentum - xm.p).norm() <= 1e-12 * xm.p.norm());
            // H_d and Delta E agree with the free functions.
            let terms = dynamics.terms(&trial.start.q).clone();
            let e = desired_energy(
                controller.gains(),
                &trial.start.q,
                &out.momentum,
                &terms.m_inv,
                &trial.reference,
            );
            assert!((e.total_j() - out.desired_hamiltonian_j).abs() <= 1e-14 * e.total_j());
            let de = safety_margin_m2(2.0, e.total_j(), controller.gains().k_p());
            assert!((de - out.safety_margin_m2).abs() <= 1e-13);
            assert_eq!(out.is_safe(), energy_radius_m(out.desired_hamiltonian_j, 0.25) <= 2.0);
            assert!(
                (out.desired_hamiltonian_rate_w
                    + out.velocity.dot(&(controller.gains().damping() * out.velocity)))
                .abs()
                    <= 1e-14 * out.velocity.norm_squared()
            );
        }
    }
}

/// `e = [e_p; e_R]` is the body-frame gradient of the potential part of `H_d`:
/// `d/ds V(p + s R d, R) = e_p . d` and `d/ds V(p, R exp(s hat(d))) = e_R . d`, for random SPD
/// `K_R` (not only multiples of the identity); for `K_R = k I` it is the paper's.
#[test]
fn the_coordinate_error_is_the_gradient_of_the_potential_terms() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // (position term, attitude term), differenced separately to keep rounding small.
    let potential =
        |gains: &Gains, p: &Vector3<f64>, r: &Matrix3<f64>, reference: &Reference| -> (f64, f64) {
            let e: DesiredEnergy = desired_energy(
                gains,
                &coords_from_pose(p, r),
                &Vector6::zeros(),
                &Matrix6::identity(),
                reference,
            );
            (e.position_j, e.rotation_j)
        };
    for _ in 0..500 {
        let gains = random_gains(&mut rng);
        let reference =
            Reference::new(Vector3::new(rng.random(), rng.random(), rng.random()), random_rotation(&mut rng))
                .unwrap();
        let p = Vector3::new(rng.random(), rng.random(), rng.random()) * 3.0;
        let r = random_rotation(&mut rng);
        let q = coords_from_pose(&p, &r);
        let e = coordinate_error(&gains, &q, &reference);
        let d = Vector3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
        let s = 1e-6;
        let fd_p = (potential(&gains, &(p + r * d * s), &r, &reference).0
            - potential(&gains, &(p - r * d * s), &r, &reference).0)
            / (2.0 * s);
        let fd_r = (potential(&gains, &p, &(r * so3_exp(&(d * s))), &reference).1
            - potential(&gains, &p, &(r * so3_exp(&(-d * s))), &reference).1)
            / (2.0 * s);
        let e_p = Vector3::new(e[0], e[1], e[2]);
        let e_r = Vector3::new(e[3], e[4], e[5]);
        assert!((fd_p - e_p.dot(&d)).abs() <= 1e-7 * (1.0 + e_p.norm()), "{fd_p} vs {}", e_p.dot(&d));
        assert!((fd_r - e_r.dot(&d)).abs() <= 1e-7 * (1e-3 + e_r.norm()), "{fd_r} vs {}", e_r.dot(&d));
    }
    // K_R = k I: e_R = k (R*^T R - R^T R*)^vee / 2 of eq. (coordinate_error).
    let k = 0.7;
    let gains = Gains::new(0.25, Matrix3::identity() * k, 0.1, Matrix3::identity()).unwrap();
    for _ in 0..100 {
        let reference = Reference::new(Vector3::zeros(), random_rotation(&mut rng)).unwrap();
        let r = random_rotation(&mut rng);
        let e = coordinate_error(&gains, &coords_from_pose(&Vector3::zeros(), &r), &reference);
        let expected = rotation_error(&r, reference.rotation()) * k;
        assert!((Vector3::new(e[3], e[4], e[5]) - expected).norm() < 1e-15);
    }
    // Small angles: e_R = (tr(K_R) I - K_R) theta / 2 + O(theta^2), the effective stiffness.
    let k_r = Gains::paper_hexarotor().k_r().to_owned();
    let theta = Vector3::new(1e-6, -2e-6, 3e-6);
    let reference = Reference::new(Vector3::zeros(), Matrix3::identity()).unwrap();
    let e = coordinate_error(
        &Gains::paper_hexarotor(),
        &coords_from_pose(&Vector3::zeros(), &so3_exp(&theta)),
        &reference,
    );
    let expected = (Matrix3::identity() * k_r.trace() - k_r) * theta * 0.5;
    assert!((Vector3::new(e[3], e[4], e[5]) - expected).norm() <= 1e-6 * expected.norm());
}

/// `H_d >= k_p |p - p*|^2 / 2 >= 0`, the attitude term is at least
/// `(1 - cos theta)(tr K_R - lambda_max(K_R)) / 2`, and `H_d = 0` only at the reference at rest.
#[test]
fn the_desired_hamiltonian_is_positive_definite() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let body = RigidBody::paper_hexarotor();
    for _ in 0..1000 {
        let gains = random_gains(&mut rng);
        let reference =
            Reference::new(Vector3::new(rng.random(), rng.random(), rng.random()), random_rotation(&mut rng))
                .unwrap();
        let r = random_rotation(&mut rng);
        let p = Vector3::new(rng.random(), rng.random(), rng.random());
        let mom = Vector6::from_fn(|_, _| rng.random::<f64>() - 0.5) * 1e-2;
        let q = coords_from_pose(&p, &r);
        let e = desired_energy(&gains, &q, &mom, body.m_inv(), &reference);
        assert!(e.kinetic_j > 0.0 && e.rotation_j >= 0.0);
        assert!(
            (e.position_j - 0.5 * gains.k_p() * (p - reference.position_m()).norm_squared()).abs() < 1e-15
        );
        let theta = attitude_error_rad(&r, &reference);
        let eig = gains.k_r().symmetric_eigenvalues();
        let bound = 0.5 * (1.0 - theta.cos()) * (gains.k_r().trace() - eig.max());
        assert!(e.rotation_j >= bound * (1.0 - 1e-12) - 1e-18, "{} < {bound}", e.rotation_j);
        assert!(energy_radius_m(e.total_j(), gains.k_p()) >= (p - reference.position_m()).norm());
        // The geodesic angle agrees with the logarithm.
        let (_, rr) = pose_from_coords(&q);
        let log = hamnav_lie::so3_log(&(reference.rotation().transpose() * rr)).norm();
        assert!((theta - log).abs() < 1e-9);
    }
}

#[test]
fn ill_conditioned_and_rank_deficient_input_matrices_are_errors() {
    let x = TrialDistribution::paper_hexarotor().sample(1, 0);
    let mut b = OMatrix::<f64, U6, Dyn>::identity_generic(U6, Dyn(6));
    b[(5, 5)] = 1e-7;
    let model = ConstantInput::new(b.clone());
    let mut controller = Controller::new(&model, ControlConfig::paper_hexarotor()).unwrap();
    match controller.compute(&x.start, &x.reference, 1.0) {
        Err(ControlError::IllConditionedInput { condition_number, max_condition_number, .. }) => {
            assert!((condition_number / 1e7 - 1.0).abs() < 1e-9);
            assert_eq!(max_condition_number, 1e6);
        }
        other => panic!("expected an ill-conditioned B, got {other:?}"),
    }
    let msg = controller.compute(&x.start, &x.reference, 1.0).unwrap_err().to_string();
    assert!(msg.contains("1.000e7") && msg.contains("1.000e6"), "{msg}");
    // The threshold is configurable.
    let relaxed = ControlConfig::new(Gains::paper_hexarotor(), 1e8).unwrap();
    let mut controller = Controller::new(&model, relaxed).unwrap();
    let out = controller.compute(&x.start, &x.reference, 1.0).unwrap();
    assert!((out.input_condition_number / 1e7 - 1.0).abs() < 1e-9);
    assert!(out.matching_residual <= 1e-9 * out.desired_wrench.norm());
    // A zero column: rank 5, infinitely ill conditioned, even with the check disabled.
    b[(5, 5)] = 0.0;
    let model = ConstantInput::new(b);
    let mut controller =
        Controller::new(&model, ControlConfig::new(Gains::paper_hexarotor(), f64::INFINITY).unwrap())
            .unwrap();
    match controller.compute(&x.start, &x.reference, 1.0) {
        Err(ControlError::IllConditionedInput { condition_number, .. }) => {
            assert!(condition_number.is_infinite())
        }
        other => panic!("expected a rank-deficient B, got {other:?}"),
    }
}

#[test]
fn underactuated_models_get_the_least_squares_input_and_a_residual() {
    let mut b = OMatrix::<f64, U6, Dyn>::zeros(4);
    for j in 0..4 {
        b[(j + 2, j)] = 1.0;
        b[(0, j)] = 0.1 * j as f64;
    }
    let model = ConstantInput::new(b.clone());
    let mut controller = Controller::new(&model, ControlConfig::paper_hexarotor()).unwrap();
    let trial = TrialDistribution::paper_hexarotor().sample(2, 0);
    let out = controller.compute(&trial.start, &trial.reference, 1.0).unwrap();
    assert_eq!(out.u().len(), 4);
    let mut bu = Vector6::zeros();
    for j in 0..4 {
        bu += b.column(j) * out.u()[j];
    }
    let res = bu - out.desired_wrench;
    for j in 0..4 {
        assert!(b.column(j).dot(&res).abs() <= 1e-12 * out.desired_wrench.norm());
    }
    assert!((out.matching_residual - res.norm()).abs() <= 1e-12 && out.matching_residual > 1e-6);
}

#[test]
fn bad_models_states_and_distances_are_errors() {
    for m in [0, 7] {
        let model = ConstantInput::new(OMatrix::<f64, U6, Dyn>::zeros(m));
        match Controller::new(&model, ControlConfig::paper_hexarotor()) {
            Err(ControlError::UnsupportedInputDim { input_dim }) => assert_eq!(input_dim, m),
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("{m} inputs accepted"),
        }
    }
    let body = RigidBody::paper_hexarotor();
    let mut controller = Controller::new(&body, ControlConfig::paper_hexarotor()).unwrap();
    let trial = TrialDistribution::paper_hexarotor().sample(3, 0);
    for dbar in [-1.0, f64::NAN] {
        let err = controller.compute(&trial.start, &trial.reference, dbar).unwrap_err();
        assert!(err.to_string().contains("obstacle_distance_m"), "{err}");
    }
    assert!(
        controller
            .compute(&trial.start, &trial.reference, f64::INFINITY)
            .unwrap()
            .safety_margin_m2
            .is_infinite()
    );
    let mut bad = trial.start;
    bad.zeta[4] = f64::NAN;
    assert!(matches!(controller.compute(&bad, &trial.reference, 1.0), Err(ControlError::NonFinite { .. })));
    // M^-1 not positive definite: neither p = M zeta nor a Lyapunov H_d exists.
    let mut b = OMatrix::<f64, U6, Dyn>::identity_generic(U6, Dyn(6));
    b[(0, 0)] = 1.0;
    let mut model = ConstantInput::new(b);
    model.m_inv[(3, 3)] = -1.0;
    let mut controller = Controller::new(&model, ControlConfig::paper_hexarotor()).unwrap();
    assert_eq!(
        controller.compute(&trial.start, &trial.reference, 1.0).unwrap_err(),
        ControlError::SingularMass
    );
    let xm = hamnav_hamiltonian::MomentumState { q: trial.start.q, p: trial.start.zeta };
    assert_eq!(
        controller.compute_momentum(&xm, &trial.reference, 1.0).unwrap_err(),
        ControlError::SingularMass
    );
}

#[test]
fn references_must_be_poses() {
    let r = so3_exp(&Vector3::new(0.1, 0.2, 0.3));
    let reference = Reference::new(Vector3::new(1.0, 2.0, 3.0), r).unwrap();
    assert_eq!(Reference::from_coords(&reference.coords()).unwrap(), reference);
    let err = Reference::new(Vector3::zeros(), r * 1.01).unwrap_err();
    assert!(err.to_string().contains("reference.rotation"), "{err}");
    let reflection = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    assert!(Reference::new(Vector3::zeros(), reflection).is_err());
    let err = Reference::new(Vector3::new(f64::NAN, 0.0, 0.0), r).unwrap_err();
    assert!(err.to_string().contains("reference.position_m"), "{err}");
}

/// The controller runs on the learned model of hamnav-hamiltonian as it is (random initial
/// weights, the default `configs/train.toml` sizes): exact matching through its `B_theta(q)`
/// wherever `B_theta` is well conditioned, which the output reports.
#[test]
fn works_with_the_neural_model() {
    let config = ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]);
    let model = NeuralHamiltonian::new(&config, 1).unwrap();
    let mut controller = Controller::new(&model, ControlConfig::paper_hexarotor()).unwrap();
    let dist = TrialDistribution::paper_hexarotor();
    for i in 0..50 {
        let trial = dist.sample(4, i);
        match controller.compute(&trial.start, &trial.reference, 1.0) {
            Ok(out) => assert!(
                out.matching_residual <= 1e-13 * out.input_condition_number * out.desired_wrench.norm(),
                "cond {} residual {}",
                out.input_condition_number,
                out.matching_residual
            ),
            Err(ControlError::IllConditionedInput { condition_number, .. }) => {
                assert!(condition_number > 1e6)
            }
            Err(e) => panic!("{e}"),
        }
    }
}
