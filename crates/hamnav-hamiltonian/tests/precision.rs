//! Training precision (issue 22 item 4): the `f32` mode (f32 networks, f64 rigid-body
//! algebra, RK4 states, loss, gradient reduction, Adam and master weights) must train a model
//! as accurately as f64. A small hexarotor model (9-8-8-6 `J^-1`, 9-8-36 `B`) is trained from
//! the same seed on the same simulated flights for a few hundred full-batch Adam iterations in
//! both precisions, and its scaled `J^-1`, `B` (identified entries), gauge-free `J^-1 B` and
//! 1-s rollout errors against the true rigid body on held-out flights are compared: each must
//! be within [`FACTOR`] of f64's. The f32 run is also bit-identical on 1 and 2 threads.

mod common;

use common::simulated_dataset;
use hamnav_hamiltonian::{
    Evaluation, Precision, RigidBody, RolloutMethod, StepOutcome, TrainConfig, Trainer, evaluate_model,
};

/// How much larger than f64's an f32 error may be.
const FACTOR: f64 = 2.0;

const CONFIG: &str = r#"
seed = 3

[model]
inputs = 6

[model.linear_mass]
kind = "known-mass"
mass_kg = 0.027

[model.angular_mass]
kind = "learned"
hidden = [8, 8]
scale = 1e4
epsilon = 0.01

[model.potential]
kind = "gravity"
mass_kg = 0.027

[model.input_matrix]
kind = "learned"
hidden = [8]

[training]
iterations = 300
learning_rate = 3e-2
schedule = "cosine"
final_learning_rate = 1e-4
threads = 2
chunk_windows = 24
eval_every = 100
checkpoint_every = 1000
"#;

fn config(precision: Precision, threads: usize) -> TrainConfig {
    let mut c: TrainConfig = toml::from_str(CONFIG).unwrap();
    c.training.precision = precision;
    c.training.threads = threads;
    c
}

/// Trains to the end; returns the final parameters, the last training loss and the evaluation.
fn train(precision: Precision, threads: usize) -> (Vec<f64>, f64, Evaluation) {
    let train = simulated_dataset(6, 12, 5, 120.0, 41);
    let test = simulated_dataset(3, 12, 5, 120.0, 42);
    let mut t = Trainer::new(config(precision, threads), &train, &test).unwrap();
    while !t.finished() {
        match t.step() {
            StepOutcome::Updated { .. } => {}
            other => panic!("{precision:?}: {other:?}"),
        }
    }
    let loss = t.train_loss();
    let e = evaluate_model(t.model(), &RigidBody::paper_hexarotor(), &test, 1.0, RolloutMethod::default())
        .unwrap();
    (t.model().params().to_vec(), loss, e)
}

#[test]
fn f32_training_is_as_accurate_as_f64_and_thread_independent() {
    let (p64, l64, e64) = train(Precision::F64, 2);
    let (p32, l32, e32) = train(Precision::F32, 2);
    let (p32_1, l32_1, _) = train(Precision::F32, 1);
    assert_eq!(p32, p32_1, "f32 parameters differ between 1 and 2 threads");
    assert_eq!(l32.to_bits(), l32_1.to_bits());
    // The runs really differ (the f32 path is not the f64 one).
    assert_ne!(p32, p64);
    let rows = [
        ("train loss", l64, l32),
        ("J^-1", e64.errors.j_inv_rel_err, e32.errors.j_inv_rel_err),
        (
            "B (identified)",
            e64.errors.b_rel_err_identified.unwrap(),
            e32.errors.b_rel_err_identified.unwrap(),
        ),
        (
            "J^-1 B (control-weighted)",
            e64.errors.j_inv_b_rel_err_control_weighted.unwrap(),
            e32.errors.j_inv_b_rel_err_control_weighted.unwrap(),
        ),
        ("rollout position (m)", e64.errors.rollout_pos_err_m, e32.errors.rollout_pos_err_m),
        ("rollout attitude (deg)", e64.errors.rollout_att_err_deg, e32.errors.rollout_att_err_deg),
    ];
    for (name, a, b) in rows {
        eprintln!("{name:<28} f64 {a:.4e}  f32 {b:.4e}  ratio {:.4}", b / a);
    }
    for (name, a, b) in rows {
        assert!(a.is_finite() && b.is_finite() && b <= FACTOR * a, "{name}: f32 {b:e} vs f64 {a:e}");
    }
}

#[test]
fn a_bad_precision_is_refused_naming_the_field_and_value() {
    for (value, expect) in [("\"f16\"", "f16"), ("\"mixed\"", "mixed"), ("64", "64")] {
        let text = CONFIG.replace("threads = 2", &format!("threads = 2\nprecision = {value}"));
        let e = toml::from_str::<TrainConfig>(&text).unwrap_err().to_string();
        assert!(e.contains("precision") && e.contains(expect), "{e}");
    }
    let text = CONFIG.replace("threads = 2", "threads = 2\nprecision = \"f32\"");
    assert_eq!(toml::from_str::<TrainConfig>(&text).unwrap().training.precision, Precision::F32);
}
