//! The learned model as a `HamiltonianModel`: translation equivariance, exact input
//! derivatives (checked against central finite differences), positive definiteness of M^-1,
//! any input count, and agreement of the batched training engine with the one-sample path.

mod common;

use common::*;
use hamnav_hamiltonian::{
    Dynamics, GradientMethod, HamiltonianModel, Integrator, LossEvaluator, ModelTerms, NeuralHamiltonian,
    Precision, VelocityState,
};
use hamnav_lie::Vector12;
use hamnav_lie::nalgebra::{Matrix6, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn models() -> Vec<NeuralHamiltonian> {
    vec![
        perturbed(&hexarotor_config(6), 1, 0.3),
        perturbed(&general_config(4), 2, 0.4),
        perturbed(&general_config(6), 3, 0.4),
    ]
}

fn terms(m: &NeuralHamiltonian, q: &Vector12) -> ModelTerms {
    let mut t = m.new_terms();
    m.evaluate(q, &mut t);
    t
}

#[test]
fn shifting_every_position_leaves_every_prediction_unchanged() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for model in models() {
        let mut dynamics = Dynamics::new(&model);
        for _ in 0..10 {
            let x = random_state(&mut rng, 1.0);
            let mut shifted = x;
            for i in 0..3 {
                shifted.q[i] += 100.0 * (rng.random::<f64>() - 0.5);
            }
            let (a, b) = (terms(&model, &x.q), terms(&model, &shifted.q));
            assert_eq!(a.m_inv, b.m_inv);
            assert_eq!(a.b, b.b);
            assert_eq!(a.grad_potential, b.grad_potential);
            let u: Vec<f64> = (0..model.input_dim()).map(|_| rng.random::<f64>() - 0.5).collect();
            let (qd, zd) = dynamics.velocity_rate(&x, &u).unwrap();
            let (qd2, zd2) = dynamics.velocity_rate(&shifted, &u).unwrap();
            assert_eq!(qd, qd2);
            assert_eq!(zd, zd2);
            // A whole rollout is shifted by the same amount.
            let mut y1 = x;
            let mut y2 = shifted;
            for _ in 0..20 {
                y1 = dynamics.step_velocity(&y1, &u, 1e-3, Integrator::LieRk4).unwrap();
                y2 = dynamics.step_velocity(&y2, &u, 1e-3, Integrator::LieRk4).unwrap();
            }
            let d0 = (shifted.q - x.q).fixed_rows::<3>(0).into_owned();
            let d1 = (y2.q - y1.q).fixed_rows::<3>(0).into_owned();
            assert!((d1 - d0).amax() < 1e-9, "{}", (d1 - d0).amax());
            assert!((y2.q - y1.q).rows(3, 9).amax() < 1e-12 && (y2.zeta - y1.zeta).amax() < 1e-9);
        }
    }
}

fn fd_check(name: &str, analytic: f64, f: impl Fn(f64) -> f64, scale: f64) {
    let h = 1e-6;
    let fd = (f(h) - f(-h)) / (2.0 * h);
    let err = (fd - analytic).abs();
    assert!(err <= 1e-6 * (scale + fd.abs()), "{name}: analytic {analytic} vs finite difference {fd}");
}

#[test]
fn input_derivatives_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for model in models() {
        for _ in 0..5 {
            let x = random_state(&mut rng, 1.0);
            let q = x.q;
            let p = Vector6::from_fn(|_, _| rng.random::<f64>() - 0.5);
            let qd = Vector12::from_fn(|_, _| rng.random::<f64>() - 0.5);
            let grad_t = model.kinetic_gradient(&q, &p);
            let grad_u = terms(&model, &q).grad_potential;
            let rate = model.m_inv_rate(&q, &qd);
            let kin = |q: &Vector12| terms(&model, q).kinetic_energy(&p);
            let scale_t = kin(&q).abs() + 1.0;
            for k in 0..12 {
                let e = Vector12::from_fn(|i, _| if i == k { 1.0 } else { 0.0 });
                fd_check(&format!("dT/dq[{k}]"), grad_t[k], |h| kin(&(q + e * h)), scale_t);
                fd_check(&format!("dU/dq[{k}]"), grad_u[k], |h| terms(&model, &(q + e * h)).potential, 1.0);
            }
            let minv = |h: f64| terms(&model, &(q + qd * h)).m_inv;
            let fd: Matrix6<f64> = (minv(1e-6) - minv(-1e-6)) / 2e-6;
            let scale = terms(&model, &q).m_inv.amax();
            assert!((fd - rate).amax() < 1e-6 * scale, "dM^-1/dt: {} vs {}", rate, fd);
        }
    }
}

#[test]
fn inverse_mass_is_positive_definite_for_any_weights() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for seed in 0..20 {
        // Wild weights: still M^-1 >= s eps I.
        let model = perturbed(&general_config(4), seed, 5.0);
        for _ in 0..20 {
            let q = random_state(&mut rng, 1.0).q;
            let m = terms(&model, &q).m_inv;
            assert!((m - m.transpose()).amax() <= 1e-12 * m.amax());
            let eig = m.symmetric_eigenvalues();
            // Floors: linear 2.0 * 0.05, angular 3.0 * 0.02 (general_config).
            assert!(eig.min() >= 0.06 * (1.0 - 1e-9), "eigenvalues {eig}");
        }
    }
}

#[test]
fn any_number_of_inputs_gives_a_6_by_m_input_matrix() {
    for inputs in [1, 4, 6, 8] {
        let model = perturbed(&general_config(inputs), 4, 0.3);
        assert_eq!(model.input_dim(), inputs);
        let t = terms(&model, &random_state(&mut ChaCha8Rng::seed_from_u64(1), 1.0).q);
        assert_eq!((t.b.nrows(), t.b.ncols()), (6, inputs));
        assert!(t.b.amax() > 0.0);
    }
}

/// The loss with the one-sample `HamiltonianModel` path and classical RK4 (`Dynamics`).
fn reference_loss(model: &NeuralHamiltonian, d: &hamnav_hamiltonian::Dataset, substeps: usize) -> f64 {
    let mut dynamics = Dynamics::new(model);
    let mut loss = 0.0;
    for w in &d.windows {
        let mut x = VelocityState { q: w.q[0], zeta: w.zeta[0] };
        for k in 0..w.steps() {
            let h = (w.t_s[k + 1] - w.t_s[k]) / substeps as f64;
            for _ in 0..substeps {
                x = dynamics.step_velocity(&x, &w.u, h, Integrator::Rk4).unwrap();
            }
            let dp = (x.q - w.q[k + 1]).fixed_rows::<3>(0).norm_squared();
            let dz = (x.zeta - w.zeta[k + 1]).norm_squared();
            let (_, rp) = hamnav_lie::pose_from_coords(&x.q);
            let (_, r) = hamnav_lie::pose_from_coords(&w.q[k + 1]);
            let dr = hamnav_lie::so3_log(&(rp * r.transpose())).norm_squared();
            loss += dp + dz + dr;
        }
    }
    loss
}

#[test]
fn batched_engine_loss_matches_the_one_sample_path() {
    let data = simulated_dataset(2, 3, 4, 120.0, 9);
    for (model, inputs) in
        [(perturbed(&hexarotor_config(6), 1, 0.3), 6), (perturbed(&general_config(4), 2, 0.4), 4)]
    {
        let d = with_inputs(&data, inputs);
        for substeps in [1, 3] {
            let reference = reference_loss(&model, &d, substeps);
            for (threads, chunk) in [(1, 100), (2, 2)] {
                let mut ev = LossEvaluator::new(
                    model.config(),
                    &d,
                    substeps,
                    Some(GradientMethod::Backprop),
                    Precision::F64,
                    threads,
                    chunk,
                )
                .unwrap();
                let loss = ev.evaluate(&model, None);
                assert!((loss - reference).abs() <= 1e-10 * reference, "{loss} vs {reference}");
            }
            let mut ev =
                LossEvaluator::new(model.config(), &d, substeps, None, Precision::F32, 1, 100).unwrap();
            let loss32 = ev.evaluate(&model, None);
            assert!((loss32 - reference).abs() <= 1e-4 * reference, "f32 {loss32} vs {reference}");
        }
    }
}
