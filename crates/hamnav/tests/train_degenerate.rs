//! `hamnav train` on valid but degenerate data: flights that hover and never move, that move
//! along one axis only, that yaw but never tilt, that never get a control at all. Training
//! and the final evaluation must finish (no hang, no panic) and write `metrics.json` with
//! finite numbers, the quantities the data cannot identify named in `non_identifiable`.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use hamnav::train::{RunOutcome, TrainRun, run_training};
use hamnav_hamiltonian::{Dataset, VelocityState};
use hamnav_lie::{coords_from_pose, so3_exp};
use nalgebra::{Vector3, Vector6};

const MG: f64 = 0.027 * 9.80665;

fn start(yaw: f64, v: Vector3<f64>, w: Vector3<f64>) -> VelocityState {
    let rot = so3_exp(&(Vector3::z() * yaw));
    VelocityState {
        q: coords_from_pose(&Vector3::new(0.1, -0.2, 1.0), &rot),
        zeta: Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z),
    }
}

/// `flights` flights of `windows` windows, flight `f` from `start(f)` under `control(f, i, x)`.
fn dataset(
    flights: u32,
    windows: u32,
    start: impl Fn(u32) -> VelocityState,
    control: impl Fn(u32, u32, &VelocityState) -> Vec<f64>,
) -> Dataset {
    let mut out = Vec::new();
    for f in 0..flights {
        out.extend(common::fly(f, start(f), windows, 6, |i, x| control(f, i, x)));
    }
    Dataset { windows: out }
}

/// Trains on `train`/`test` with a small Adam-then-Levenberg-Marquardt config (in a thread,
/// so that a hang fails the test instead of stalling it) and returns `metrics.json`.
fn train_on(name: &str, train: Dataset, test: Dataset) -> serde_json::Value {
    let dir = common::temp_dir(name);
    common::write_datasets(&dir, &train, &test);
    let config = common::config(8, 1e-2).replace(
        "iterations = 8\n",
        "iterations = 8\noptimizer = \"adam-then-lm\"\nlm = { iterations = 5, l2 = 1e-6 }\n",
    ) + "rotation_samples = 256\n";
    std::fs::write(dir.join("train.toml"), config).unwrap();
    let args = TrainRun {
        config: Some(dir.join("train.toml")),
        data: dir.join("sim-train.mcap"),
        test_data: None,
        out: dir.join("run"),
        resume: false,
        stop_after: None,
        quiet: true,
        overrides: Default::default(),
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let worker = args.clone();
    std::thread::spawn(move || {
        let r = run_training(&worker, &AtomicBool::new(false)).map_err(|e| format!("{e:#}"));
        let _ = tx.send(r);
    });
    let outcome = match rx.recv_timeout(Duration::from_secs(120)) {
        Ok(r) => r.unwrap_or_else(|e| panic!("{name}: training failed: {e}")),
        Err(_) => panic!("{name}: training did not finish in 120 s (hang)"),
    };
    let RunOutcome::Finished(m) = outcome else { panic!("{name}: not finished: {outcome:?}") };
    // 8 Adam iterations and up to 5 Levenberg-Marquardt steps (fewer once no step decreases
    // the loss).
    assert!((8..=13).contains(&m.iterations), "{name}: {} iterations", m.iterations);
    let metrics = read_metrics(&args.out);
    std::fs::remove_dir_all(&dir).unwrap();
    metrics
}

fn read_metrics(run: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run.join("metrics.json")).expect("metrics.json written");
    serde_json::from_str(&text).unwrap()
}

/// Every number in `v` is finite (JSON has no NaN or infinity: serde writes them as null, so
/// a null where a number belongs is one), but the fields named in `undefined` (an `Option`
/// the data leave undefined) and the condition numbers of `B` (infinite when singular) may be
/// null.
fn assert_finite(name: &str, v: &serde_json::Value, path: &str, undefined: &[&str]) {
    match v {
        serde_json::Value::Number(n) => {
            assert!(n.as_f64().is_some_and(f64::is_finite), "{name}: {path} = {n}")
        }
        serde_json::Value::Null => {
            // The condition number of a rank-deficient learned B is infinite by definition
            // (the data do not pin B away from them).
            let allowed = path.contains("b_cond") || undefined.iter().any(|u| path.ends_with(u));
            assert!(allowed, "{name}: {path} is null (a NaN or infinite number)");
        }
        serde_json::Value::Array(a) => {
            a.iter().enumerate().for_each(|(i, x)| assert_finite(name, x, &format!("{path}[{i}]"), undefined))
        }
        serde_json::Value::Object(o) => {
            o.iter().for_each(|(k, x)| assert_finite(name, x, &format!("{path}.{k}"), undefined))
        }
        _ => {}
    }
}

fn non_identifiable(m: &serde_json::Value) -> Vec<String> {
    m["non_identifiable"]
        .as_array()
        .map_or_else(Vec::new, |a| a.iter().map(|s| s.as_str().unwrap().to_string()).collect())
}

#[test]
fn hover_only_flights_train_and_evaluate() {
    // Level, still, thrust exactly m g: the state never changes.
    let hover = |_: u32, _: u32, _: &VelocityState| vec![0.0, 0.0, MG, 0.0, 0.0, 0.0];
    let still = |f: u32| start(0.3 * f as f64, Vector3::zeros(), Vector3::zeros());
    let m = train_on("hover", dataset(2, 4, still, hover), dataset(2, 3, still, hover));
    // A single excited input (the thrust) leaves every non-zero entry of the truth weakly
    // identified next to the torque rows x that input, and the data's controls make no angular
    // acceleration: b_rel_err_identified and the weighted J^-1 B_w error are then undefined.
    assert_finite("hover", &m, "metrics", &["b_rel_err_identified", "j_inv_b_rel_err_control_weighted"]);
    assert!(m["data_max_tilt_deg"].as_f64().unwrap() < 1e-6, "{}", m["data_max_tilt_deg"]);
    let flags = non_identifiable(&m);
    assert!(flags.iter().any(|f| f.contains("J^-1")), "{flags:?}");
    assert!(flags.iter().any(|f| f.contains("never tilt")), "{flags:?}");
    assert!(flags.iter().any(|f| f.contains("B columns")), "{flags:?}");
}

#[test]
fn flights_along_one_axis_only_train_and_evaluate() {
    // Level, no rotation, the thrust alternating around m g: up and down along z only.
    let bob = |_: u32, i: u32, _: &VelocityState| {
        vec![0.0, 0.0, MG * (1.0 + 0.05 * if i.is_multiple_of(2) { 1.0 } else { -1.0 }), 0.0, 0.0, 0.0]
    };
    let still = |f: u32| start(0.0, Vector3::new(0.0, 0.0, 0.01 * f as f64), Vector3::zeros());
    let m = train_on("one-axis", dataset(2, 4, still, bob), dataset(2, 3, still, bob));
    // A single excited input (the thrust) leaves every non-zero entry of the truth weakly
    // identified next to the torque rows x that input, and the data's controls make no angular
    // acceleration: b_rel_err_identified and the weighted J^-1 B_w error are then undefined.
    assert_finite("one-axis", &m, "metrics", &["b_rel_err_identified", "j_inv_b_rel_err_control_weighted"]);
    let flags = non_identifiable(&m);
    assert!(flags.iter().any(|f| f.contains("J^-1")), "{flags:?}");
}

#[test]
fn flights_that_yaw_but_never_tilt_train_and_evaluate() {
    // Level and spinning about z at a constant rate (no torque), thrust m g.
    let hover = |_: u32, _: u32, _: &VelocityState| vec![0.0, 0.0, MG, 0.0, 0.0, 0.0];
    let spin = |f: u32| start(f as f64, Vector3::zeros(), Vector3::new(0.0, 0.0, 0.5 + 0.5 * f as f64));
    let m = train_on("yaw", dataset(2, 4, spin, hover), dataset(2, 3, spin, hover));
    // A single excited input (the thrust) leaves every non-zero entry of the truth weakly
    // identified next to the torque rows x that input, and the data's controls make no angular
    // acceleration: b_rel_err_identified and the weighted J^-1 B_w error are then undefined.
    assert_finite("yaw", &m, "metrics", &["b_rel_err_identified", "j_inv_b_rel_err_control_weighted"]);
    let flags = non_identifiable(&m);
    assert!(flags.iter().any(|f| f.contains("never tilt")), "{flags:?}");
}

#[test]
fn flights_without_any_control_train_and_evaluate() {
    // Free fall from rest, level: u = 0 throughout.
    let none = |_: u32, _: u32, _: &VelocityState| vec![0.0; 6];
    let still = |f: u32| start(0.5 * f as f64, Vector3::zeros(), Vector3::zeros());
    let m = train_on("no-control", dataset(2, 4, still, none), dataset(2, 3, still, none));
    // No control ever moves: the control-weighted error of B is undefined.
    assert_finite(
        "no-control",
        &m,
        "metrics",
        &[
            "b_rel_err_control_weighted",
            "b_rel_err_identified",
            "j_inv_b_rel_err_control_weighted",
            "m_inv_b_linear_rel_err_control_weighted",
        ],
    );
    assert!(m["b_rel_err_control_weighted"].is_null());
    let flags = non_identifiable(&m);
    assert!(flags.iter().any(|f| f.contains("B")), "{flags:?}");
}
