//! Parameter gradients of the training loss: back-propagation through RK4 and the adjoint
//! method, each against central finite differences of the loss, and against each other as
//! the step shrinks.

mod common;

use common::*;
use hamnav_hamiltonian::{GradientMethod, LossEvaluator, NeuralHamiltonian, Precision};
use rand::{Rng, SeedableRng};

fn loss_at(ev: &mut LossEvaluator, model: &NeuralHamiltonian, k: usize, h: f64) -> f64 {
    let mut m = model.clone();
    m.params_mut()[k] += h;
    ev.evaluate(&m, None)
}

/// Central differences of the loss for every parameter (Richardson-extrapolated).
fn finite_differences(ev: &mut LossEvaluator, model: &NeuralHamiltonian) -> Vec<f64> {
    (0..model.num_params())
        .map(|k| {
            let h = 1e-5 * (1.0 + model.params()[k].abs());
            let d1 = (loss_at(ev, model, k, h) - loss_at(ev, model, k, -h)) / (2.0 * h);
            let d2 = (loss_at(ev, model, k, h / 2.0) - loss_at(ev, model, k, -h / 2.0)) / h;
            (4.0 * d2 - d1) / 3.0
        })
        .collect()
}

fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let den: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    num / den
}

fn gradient(
    model: &NeuralHamiltonian,
    d: &hamnav_hamiltonian::Dataset,
    substeps: usize,
    method: GradientMethod,
) -> (f64, Vec<f64>) {
    let mut ev = LossEvaluator::new(model.config(), d, substeps, Some(method), Precision::F64, 2, 2).unwrap();
    let mut g = vec![0.0; model.num_params()];
    let loss = ev.evaluate(model, Some(&mut g));
    (loss, g)
}

#[test]
fn backprop_gradient_matches_finite_differences() {
    let data = simulated_dataset(2, 2, 3, 120.0, 21);
    for (model, inputs) in
        [(perturbed(&hexarotor_config(5), 1, 0.3), 6), (perturbed(&general_config(4), 2, 0.3), 4)]
    {
        let d = with_inputs(&data, inputs);
        let (_, g) = gradient(&model, &d, 2, GradientMethod::Backprop);
        let mut ev = LossEvaluator::new(model.config(), &d, 2, None, Precision::F64, 1, 100).unwrap();
        let fd = finite_differences(&mut ev, &model);
        let e = rel_err(&g, &fd);
        println!("backprop vs finite differences ({} params): relative error {e:.2e}", model.num_params());
        assert!(e < 1e-6, "relative error {e}");
        // Entry by entry, too.
        let scale = fd.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for k in 0..g.len() {
            assert!((g[k] - fd[k]).abs() < 1e-5 * scale, "param {k}: {} vs {}", g[k], fd[k]);
        }
    }
}

#[test]
fn adjoint_gradient_matches_finite_differences_and_converges_to_backprop() {
    let data = simulated_dataset(2, 2, 3, 120.0, 22);
    for (model, inputs) in
        [(perturbed(&hexarotor_config(5), 3, 0.3), 6), (perturbed(&general_config(4), 4, 0.3), 4)]
    {
        let d = with_inputs(&data, inputs);
        let mut diffs = Vec::new();
        for substeps in [1, 2, 4, 8] {
            let (l1, gb) = gradient(&model, &d, substeps, GradientMethod::Backprop);
            let (l2, ga) = gradient(&model, &d, substeps, GradientMethod::Adjoint);
            assert_eq!(l1, l2);
            diffs.push(rel_err(&ga, &gb));
        }
        println!("adjoint vs backprop relative difference at 1, 2, 4, 8 substeps: {diffs:?}");
        for w in diffs.windows(2) {
            // RK4: the difference shrinks at about the 4th power of the step.
            assert!(w[1] < w[0] / 8.0, "{diffs:?}");
        }
        assert!(diffs[3] < 1e-6, "{diffs:?}");
        let (_, ga) = gradient(&model, &d, 8, GradientMethod::Adjoint);
        let mut ev = LossEvaluator::new(model.config(), &d, 8, None, Precision::F64, 1, 100).unwrap();
        let fd = finite_differences(&mut ev, &model);
        let e = rel_err(&ga, &fd);
        println!("adjoint (8 substeps) vs finite differences: relative error {e:.2e}");
        assert!(e < 1e-6, "{e}");
    }
}

#[test]
fn gradient_does_not_depend_on_threads_and_f32_is_close() {
    let d = simulated_dataset(3, 2, 3, 120.0, 23);
    let model = perturbed(&hexarotor_config(8), 5, 0.3);
    let mut results = Vec::new();
    for threads in [1, 2] {
        let mut ev = LossEvaluator::new(
            model.config(),
            &d,
            1,
            Some(GradientMethod::Backprop),
            Precision::F64,
            threads,
            2,
        )
        .unwrap();
        let mut g = vec![0.0; model.num_params()];
        let l = ev.evaluate(&model, Some(&mut g));
        results.push((l, g));
    }
    assert_eq!(results[0], results[1]);
    let mut ev =
        LossEvaluator::new(model.config(), &d, 1, Some(GradientMethod::Backprop), Precision::F32, 2, 2)
            .unwrap();
    let mut g32 = vec![0.0; model.num_params()];
    ev.evaluate(&model, Some(&mut g32));
    let e = rel_err(&g32, &results[0].1);
    assert!(e < 1e-3, "f32 gradient relative error {e}");
}

/// `gauss_newton`'s `J^T J` and `J^T r` at `model`.
fn gauss_newton(
    model: &NeuralHamiltonian,
    d: &hamnav_hamiltonian::Dataset,
    substeps: usize,
) -> (f64, Vec<f64>, Vec<f64>) {
    let mut ev =
        LossEvaluator::new(model.config(), d, substeps, Some(GradientMethod::Backprop), Precision::F64, 2, 2)
            .unwrap();
    let p = model.num_params();
    let (mut jtj, mut jtr) = (vec![0.0; p * p], vec![0.0; p]);
    let loss = ev.gauss_newton(model, &mut jtj, &mut jtr).unwrap();
    (loss, jtj, jtr)
}

#[test]
fn gauss_newton_gradient_is_half_the_loss_gradient() {
    // J^T r from the per-window Jacobian rows (one reverse sweep per residual) against the
    // summed back-propagation: checks the residuals' derivatives (the rotation log included)
    // and the per-sample gradients of every network and of the potential's w.
    let data = simulated_dataset(2, 2, 3, 120.0, 24);
    for (model, inputs) in
        [(perturbed(&hexarotor_config(5), 6, 0.3), 6), (perturbed(&general_config(4), 7, 0.3), 4)]
    {
        let d = with_inputs(&data, inputs);
        let (loss, g) = gradient(&model, &d, 2, GradientMethod::Backprop);
        let (gn_loss, jtj, jtr) = gauss_newton(&model, &d, 2);
        assert!((gn_loss - loss).abs() <= 1e-12 * loss, "{gn_loss} vs {loss}");
        let half: Vec<f64> = g.iter().map(|x| 0.5 * x).collect();
        let e = rel_err(&jtr, &half);
        println!(
            "J^T r vs half the backprop gradient ({} params): relative error {e:.2e}",
            model.num_params()
        );
        assert!(e < 1e-10, "{e}");
        let p = model.num_params();
        for i in 0..p {
            assert!(jtj[i + i * p] >= 0.0);
            for j in 0..p {
                assert_eq!(jtj[i + j * p], jtj[j + i * p]);
            }
        }
    }
}

#[test]
fn gauss_newton_matrix_is_half_the_hessian_at_zero_residual() {
    // At a model equal to the truth the residuals vanish (up to the integrator's ~1e-8), so
    // the loss Hessian is 2 J^T J: compare J^T J v with central differences of the gradient
    // along random directions v.
    let d = simulated_dataset(2, 2, 3, 120.0, 25);
    let model = truth_model(&hexarotor_config(5));
    let (loss, jtj, _) = gauss_newton(&model, &d, 2);
    assert!(loss < 1e-12, "loss at the truth {loss}");
    let p = model.num_params();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for _ in 0..3 {
        let v: Vec<f64> = (0..p).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let h = 1e-5;
        let at = |sign: f64| {
            let mut m = model.clone();
            for (a, b) in m.params_mut().iter_mut().zip(&v) {
                *a += sign * h * b;
            }
            gradient(&m, &d, 2, GradientMethod::Backprop).1
        };
        let (gp, gm) = (at(1.0), at(-1.0));
        let fd: Vec<f64> = gp.iter().zip(&gm).map(|(a, b)| (a - b) / (4.0 * h)).collect();
        let hv: Vec<f64> = (0..p).map(|i| (0..p).map(|j| jtj[i + j * p] * v[j]).sum()).collect();
        let e = rel_err(&hv, &fd);
        println!("J^T J v vs half the Hessian-vector product: relative error {e:.2e}");
        assert!(e < 1e-5, "{e}");
    }
}
