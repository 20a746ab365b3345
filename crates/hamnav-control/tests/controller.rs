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
    Dynamics, HamiltonianModel, InputMatrixConfig, MassBlockConfig, ModelConfig, NeuralHamiltonian,
    PotentialConfig, RigidBody, STANDARD_GRAVITY_M_S2, VelocityState,
};
use hamnav_lie::nalgebra::{Dyn, Matrix3, Matrix6, OMatrix, U6, Vector3, Vector6};
use hamnav_lie::{
    coords_from_pose, p_cross, pose_from_coords, q_cross, random_rotation, rotation_error, so3_exp,
};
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
        assert!((out.margin.safety_margin_m2 - 2.25).abs() < 1e-15 && out.is_safe());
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
            assert!(
                out.command.matching_residual <= 1e-12 * out.command.desired_wrench.norm(),
                "{}",
                out.command.matching_residual
            );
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
            assert!((de - out.margin.safety_margin_m2).abs() <= 1e-13);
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
    assert!((out.command.input_condition_number / 1e7 - 1.0).abs() < 1e-9);
    assert!(out.command.matching_residual <= 1e-9 * out.command.desired_wrench.norm());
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
    let res = bu - out.command.desired_wrench;
    for j in 0..4 {
        assert!(b.column(j).dot(&res).abs() <= 1e-12 * out.command.desired_wrench.norm());
    }
    assert!(
        (out.command.matching_residual - res.norm()).abs() <= 1e-12 && out.command.matching_residual > 1e-6
    );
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
            .margin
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

/// A learned model of structure `config` (random weights from `seed`) whose input matrix is
/// `B_theta(q) = I + wiggle W h(q)`: the output layer of the `B` network gets the biases that
/// make `B = I` and its random weights scaled by `wiggle` over each entry's scale, so `B_theta`
/// still varies with the attitude but is well conditioned (as a trained one is).
fn neural_with_b_near_identity(config: &ModelConfig, seed: u64, wiggle: f64) -> NeuralHamiltonian {
    let InputMatrixConfig::Learned { hidden, .. } = &config.input_matrix else {
        panic!("needs a learned B");
    };
    let (weight, bias) =
        (format!("input_matrix.{}.weight", hidden.len()), format!("input_matrix.{}.bias", hidden.len()));
    let original = NeuralHamiltonian::new(config, seed).unwrap().tensors();
    // Each entry's scale: B with zero output weights and unit output biases.
    let mut tensors = original.clone();
    for (name, _, v) in tensors.iter_mut() {
        if *name == weight {
            v.fill(0.0);
        } else if *name == bias {
            v.fill(1.0);
        }
    }
    let q0 = coords_from_pose(&Vector3::zeros(), &Matrix3::identity());
    let entry = NeuralHamiltonian::from_tensors(config, &tensors).unwrap().input_matrix(&q0);
    // Output k of the network is entry (k % 6, k / 6) of B; weights are [out, in] row-major.
    for ((name, shape, v), (_, _, w0)) in tensors.iter_mut().zip(&original) {
        if *name == weight {
            let ni = shape[1];
            for k in 0..shape[0] {
                for c in 0..ni {
                    v[k * ni + c] = w0[k * ni + c] * wiggle / entry[(k % 6, k / 6)];
                }
            }
        } else if *name == bias {
            for (k, b) in v.iter_mut().enumerate() {
                *b = if k % 6 == k / 6 { 1.0 / entry[(k % 6, k / 6)] } else { 0.0 };
            }
        }
    }
    NeuralHamiltonian::from_tensors(config, &tensors).unwrap()
}

/// Eq. (stab_ctrl_law) written out from the paper with the model's terms at `x`:
/// `p = M(q) zeta` (by inverting `M^-1`), `w_d = q^x^T dU/dq - p^x M^-1 p - e - K_d M^-1 p`
/// with `e = [k_p R^T (p - p*); (K_R R*^T R - R^T R* K_R)^vee / 2]` and
/// `K_d = diag(k_v I, K_w)`, and `u = (B^T B)^-1 B^T w_d`. Returns `(w_d, u, B, p)`.
fn stab_ctrl_law(
    model: &dyn HamiltonianModel,
    gains: &Gains,
    x: &VelocityState,
    reference: &Reference,
) -> (Vector6<f64>, Vector6<f64>, Matrix6<f64>, Vector6<f64>) {
    let mut terms = model.new_terms();
    model.evaluate(&x.q, &mut terms);
    let m_inv = terms.m_inv;
    let p = m_inv.try_inverse().unwrap() * x.zeta;
    let (pos, r) = pose_from_coords(&x.q);
    let r_star = reference.rotation();
    let e_p = r.transpose() * (pos - reference.position_m()) * gains.k_p();
    let k_r = gains.k_r();
    let s = k_r * r_star.transpose() * r - r.transpose() * r_star * k_r;
    let e_r = Vector3::new(s[(2, 1)], s[(0, 2)], s[(1, 0)]) * 0.5;
    let e = Vector6::new(e_p.x, e_p.y, e_p.z, e_r.x, e_r.y, e_r.z);
    let mut k_d = Matrix6::zeros();
    for i in 0..3 {
        k_d[(i, i)] = gains.k_v();
        for j in 0..3 {
            k_d[(3 + i, 3 + j)] = gains.k_w()[(i, j)];
        }
    }
    let zeta = m_inv * p;
    let w = q_cross(&x.q).transpose() * terms.grad_potential - p_cross(&p) * zeta - e - k_d * zeta;
    let b = Matrix6::from_fn(|i, j| terms.b[(i, j)]);
    let b_dagger = (b.transpose() * b).try_inverse().unwrap() * b.transpose();
    (w, b_dagger * w, b, p)
}

/// `|a - b|` over `|b|` for the force (0) and torque (1) halves separately (their scales differ
/// by orders of magnitude).
fn block_errors(a: &Vector6<f64>, b: &Vector6<f64>) -> [f64; 2] {
    [0, 3].map(|k| (a.fixed_rows::<3>(k) - b.fixed_rows::<3>(k)).norm() / b.fixed_rows::<3>(k).norm())
}

/// The controller runs on the learned model of hamnav-hamiltonian: the default
/// `configs/train.toml` sizes (known mass and gravity, learned `J^-1(R)` and `B(R)`) and a model
/// with every part learned (`M_v^-1(R)`, `J^-1(R)`, `V(R)`, `B(R)`), each with random weights and a
/// well-conditioned `B_theta(q)` near the identity (as trained models have). The input is eq.
/// (stab_ctrl_law) computed independently from the model's `M^-1`, `B` and `dU/dq`, and
/// matching is exact.
#[test]
fn works_with_the_neural_model() {
    let paper = ModelConfig::hexarotor(0.027, vec![32, 32], 1e4, vec![32, 32]);
    let general = ModelConfig {
        inputs: 6,
        linear_mass: MassBlockConfig::Learned {
            hidden: vec![16],
            scale: 40.0,
            epsilon: 0.01,
            init_output_gain: 0.5,
        },
        angular_mass: MassBlockConfig::Learned {
            hidden: vec![16, 16],
            scale: 1e4,
            epsilon: 0.01,
            init_output_gain: 0.5,
        },
        potential: PotentialConfig::Learned { hidden: vec![16], scale: 0.3, init_output_gain: 0.5 },
        input_matrix: InputMatrixConfig::Learned {
            hidden: vec![16],
            scale: 1.0,
            init_output_gain: 0.5,
            normalized: true,
            control_rms: Some(vec![0.1, 0.1, 0.3, 1e-4, 1e-4, 1e-4]),
        },
    };
    let dist = TrialDistribution::paper_hexarotor();
    for (name, config) in [("paper", &paper), ("general", &general)] {
        let model = neural_with_b_near_identity(config, 1, 0.1);
        let mut controller = Controller::new(&model, ControlConfig::paper_hexarotor()).unwrap();
        let trials = 50;
        let mut well_conditioned = 0;
        let mut b_varies = 0.0f64;
        for i in 0..trials {
            let trial = dist.sample(4, i);
            let (w, u, b, p) = stab_ctrl_law(&model, controller.gains(), &trial.start, &trial.reference);
            b_varies = b_varies.max((b - Matrix6::identity()).amax());
            let sv = b.singular_values();
            let cond = sv.max() / sv.min();
            match controller.compute(&trial.start, &trial.reference, 1.0) {
                Ok(out) => {
                    well_conditioned += 1;
                    assert!(
                        out.command.matching_residual
                            <= 1e-13 * out.command.input_condition_number * out.command.desired_wrench.norm(),
                        "cond {} residual {}",
                        out.command.input_condition_number,
                        out.command.matching_residual
                    );
                    assert!(
                        (out.command.input_condition_number / cond - 1.0).abs() < 1e-9,
                        "{name} trial {i}"
                    );
                    let [mf, mt] = block_errors(&out.momentum, &p);
                    assert!(mf < 1e-12 && mt < 1e-12, "{name} trial {i}: momentum {mf:e} {mt:e}");
                    let [wf, wt] = block_errors(&out.command.desired_wrench, &w);
                    assert!(wf < 1e-10 && wt < 1e-10, "{name} trial {i}: w_d off by {wf:e} {wt:e}");
                    let u_out = Vector6::from_column_slice(out.u());
                    let [uf, ut] = block_errors(&u_out, &u);
                    assert!(uf < 1e-10 && ut < 1e-10, "{name} trial {i}: u off by {uf:e} {ut:e}");
                    // Exact matching, measured here: B u = w_d.
                    let [rf, rt] = block_errors(&(b * u_out), &w);
                    assert!(rf < 1e-10 && rt < 1e-10, "{name} trial {i}: B u - w_d {rf:e} {rt:e}");
                }
                Err(ControlError::IllConditionedInput { condition_number, .. }) => {
                    assert!(condition_number > 1e6)
                }
                Err(e) => panic!("{e}"),
            }
        }
        // B_theta is near the identity and well conditioned at every trial, but not constant.
        assert_eq!(well_conditioned, trials, "{name}: {well_conditioned} of {trials} well conditioned");
        assert!(b_varies > 1e-3 && b_varies < 0.5, "{name}: max |B - I| {b_varies}");
    }
}
