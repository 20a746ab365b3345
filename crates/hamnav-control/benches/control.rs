//! Criterion benchmarks: one evaluation of the IDA-PBC controller (eq. stab_ctrl_law with
//! `H_d` and `Delta E`, from a measured `(q, zeta)`) with the true model and with the learned
//! model at the default size (`configs/train.toml`) and the paper's size
//! (`configs/train-paper.toml`), random initial weights.
#![allow(missing_docs)]

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use hamnav_control::{ControlConfig, Controller, Reference};
use hamnav_hamiltonian::{HamiltonianModel, ModelConfig, NeuralHamiltonian, RigidBody, VelocityState};
use hamnav_lie::nalgebra::Vector3;
use hamnav_lie::so3_exp;
use serde::Deserialize;

/// The `[model]` table of a training configuration.
fn model_config(file: &str) -> ModelConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").join(file);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let value: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let model = value.get("model").unwrap_or_else(|| panic!("{}: no [model]", path.display())).clone();
    ModelConfig::deserialize(model).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bench_model<M: HamiltonianModel>(c: &mut Criterion, name: &str, model: &M) {
    let mut controller = Controller::new(model, ControlConfig::paper_hexarotor()).expect("6 inputs");
    let x = VelocityState::from_pose(
        &Vector3::new(0.1, 0.2, 0.3),
        &so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
        &Vector3::new(0.5, 0.0, -0.2),
        &Vector3::new(1.0, 2.0, -0.5),
    );
    let reference = Reference::new(Vector3::new(1.0, -0.5, 0.8), so3_exp(&Vector3::new(0.0, 0.0, 1.0)))
        .expect("a rotation");
    controller.compute(&x, &reference, 3.0).expect("the controller acts at this state");
    c.bench_function(name, |b| {
        b.iter(|| controller.compute(black_box(&x), black_box(&reference), black_box(3.0)))
    });
}

fn bench(c: &mut Criterion) {
    bench_model(c, "control_true_model", &RigidBody::paper_hexarotor());
    for (name, file) in
        [("control_learned_default", "train.toml"), ("control_learned_paper", "train-paper.toml")]
    {
        let config = model_config(file);
        let model = NeuralHamiltonian::new(&config, 1).expect("a valid model");
        bench_model(c, name, &model);
        // The model's own evaluation (M^-1, B, U, dU/dq), to separate the controller's share.
        let mut terms = model.new_terms();
        let q = hamnav_lie::coords_from_pose(
            &Vector3::new(0.1, 0.2, 0.3),
            &so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
        );
        c.bench_function(&format!("{name}_model_evaluate_only"), |b| {
            b.iter(|| model.evaluate(black_box(&q), &mut terms))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
