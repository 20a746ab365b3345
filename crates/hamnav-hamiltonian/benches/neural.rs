//! The learned model's one-sample path (criterion), as the controller and the navigation loop
//! call it at 120 Hz and more: `evaluate` (M^-1, B, U, dU/dq), `kinetic_gradient` and
//! `m_inv_rate`, at the default training size (`configs/train.toml`) and the paper's
//! (`configs/train-paper.toml`), random initial weights. None of them allocates
//! (`tests/allocation.rs`).
#![allow(missing_docs)]

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use hamnav_hamiltonian::{HamiltonianModel, NeuralHamiltonian, TrainConfig};
use hamnav_lie::nalgebra::{Vector3, Vector6};
use hamnav_lie::{Vector12, coords_from_pose, so3_exp};

fn config(file: &str) -> TrainConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(file);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bench(c: &mut Criterion) {
    let q = coords_from_pose(&Vector3::new(0.1, 0.2, 0.3), &so3_exp(&Vector3::new(0.3, -0.2, 0.5)));
    let p = Vector6::new(0.01, -0.02, 0.005, 1e-5, -2e-5, 3e-5);
    let q_dot = Vector12::from_fn(|k, _| 0.1 * (k as f64).cos());
    for (name, file) in [("default", "train.toml"), ("paper", "train-paper.toml")] {
        let config = config(file);
        let model = NeuralHamiltonian::new(&config.model, config.seed).expect("a valid model");
        let mut terms = model.new_terms();
        c.bench_function(&format!("neural_{name}_evaluate"), |b| {
            b.iter(|| model.evaluate(black_box(&q), &mut terms))
        });
        c.bench_function(&format!("neural_{name}_kinetic_gradient"), |b| {
            b.iter(|| model.kinetic_gradient(black_box(&q), black_box(&p)))
        });
        c.bench_function(&format!("neural_{name}_m_inv_rate"), |b| {
            b.iter(|| model.m_inv_rate(black_box(&q), black_box(&q_dot)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
