//! `hamnav generate-data` with the shipped configuration: the paper's 432 training windows and
//! the held-out test tails, byte-identical on a second run, read back and checked; the data
//! excite every input and rotation about every axis; bad configurations are named.

mod common;

use common::temp_dir;

use std::path::{Path, PathBuf};
use std::process::Command;

use hamnav::generate::{GenerateConfig, generate};
use hamnav_hamiltonian::{Dataset, ReadOptions};
use hamnav_sim::Multirotor;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run_cli(out: &Path) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .current_dir(root())
        .args(["generate-data", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout).unwrap()
}

#[test]
fn default_config_writes_432_training_windows_deterministically() {
    let (a, b) = (temp_dir("a"), temp_dir("b"));
    let stdout = run_cli(&a);
    assert!(
        stdout.contains("hexarotor-train.mcap: 432 train windows (18 flights x 24, N = 5, 6 inputs"),
        "{stdout}"
    );
    assert!(stdout.contains("hexarotor-test.mcap: 432 test windows"), "{stdout}");
    run_cli(&b);
    for name in ["hexarotor-train.mcap", "hexarotor-test.mcap"] {
        let (x, y) = (std::fs::read(a.join(name)).unwrap(), std::fs::read(b.join(name)).unwrap());
        assert!(x == y, "{name} differs between two runs with the same seed");
    }

    let (train, meta) =
        Dataset::read_with(a.join("hexarotor-train.mcap"), &ReadOptions::expecting_input_dim(6)).unwrap();
    let (test, test_meta) =
        Dataset::read_with(a.join("hexarotor-test.mcap"), &ReadOptions::default()).unwrap();
    assert_eq!((train.len(), train.steps(), train.input_dim()), (432, 5, 6));
    assert_eq!(test.len(), 18 * 24);
    assert_eq!(
        (meta.split.as_str(), test_meta.split.as_str(), meta.robot.as_str()),
        ("train", "test", "hexarotor")
    );
    assert_eq!(meta.seed, Some(2022));
    let config: GenerateConfig = toml::from_str(&meta.config).unwrap();
    assert_eq!(config, GenerateConfig::from_file(&root().join("configs/generate-data.toml")).unwrap());
    // Beside the datasets: the resolved configuration and the provenance record, with the
    // seed and each dataset's file and content hashes.
    let resolved: GenerateConfig =
        toml::from_str(&std::fs::read_to_string(a.join("hexarotor.config.toml")).unwrap()).unwrap();
    assert_eq!(resolved, config);
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("hexarotor.provenance.json")).unwrap()).unwrap();
    assert_eq!(
        (record["command"].as_str(), record["seeds"]["seed"].as_i64()),
        (Some("generate-data"), Some(2022))
    );
    let outputs = record["outputs"].as_array().unwrap();
    assert_eq!(outputs.len(), 2);
    assert_eq!(outputs[0]["dataset_hash"], hamnav_hamiltonian::dataset_hash(&[&train]));
    assert_eq!(outputs[1]["dataset_hash"], hamnav_hamiltonian::dataset_hash(&[&test]));
    assert_eq!(outputs[0]["bytes"], std::fs::metadata(a.join("hexarotor-train.mcap")).unwrap().len());

    for flight in 0..18 {
        // Training windows: the first second of the flight, 120 Hz samples, starting at 0.
        let tr = train.flight_trajectory(flight, 1e-12).unwrap();
        assert_eq!((tr.first_index, tr.controls.len(), tr.t_s.len()), (0, 24, 121));
        assert_eq!(tr.t_s[0], 0.0);
        assert_eq!(tr.t_s[120], 1.0);
        // The held-out tail continues it: contiguous, reassembles into one more second.
        let te = test.flight_trajectory(flight, 1e-12).unwrap();
        assert_eq!((te.first_index, te.controls.len()), (24, 24));
        assert_eq!((te.t_s[0], *te.t_s.last().unwrap()), (1.0, 2.0));
        assert!((te.q[0] - tr.q[120]).amax() < 1e-12);
        assert_eq!(te.zeta[0], tr.zeta[120]);
        for w in train.flight(flight).iter().chain(test.flight(flight)) {
            assert_eq!(w.q[0].fixed_rows::<3>(0).norm(), 0.0);
        }
    }
}

#[test]
fn training_data_excite_every_input_and_rotation_about_every_axis() {
    // What the training work needs to identify J^-1(q) and B(q) (6 x 6): the controls span
    // R^6 evenly and the body rotates about all three axes.
    let config = GenerateConfig::from_file(&root().join("configs/generate-data.toml")).unwrap();
    let robot = Multirotor::from_urdf_file(root().join("configs/hexarotor.urdf")).unwrap();
    let generated = generate(&config, &robot, |_| {}).unwrap();
    let train = &generated.train;
    let d = train.len();
    let u = nalgebra::DMatrix::from_fn(d, 6, |i, j| train.windows[i].u[j]);
    // Scale every input to unit RMS, then the smallest singular value relative to the largest.
    let scale: Vec<f64> = (0..6).map(|j| (u.column(j).norm_squared() / d as f64).sqrt()).collect();
    let us = nalgebra::DMatrix::from_fn(d, 6, |i, j| u[(i, j)] / scale[j]);
    let s = us.svd(false, false).singular_values;
    let cond = s.max() / s.min();
    assert!(cond < 20.0, "scaled control matrix condition number {cond}");
    // Torque inputs vary (not just the gravity feed-forward of the forces).
    for j in 3..6 {
        assert!(scale[j] > 1e-5, "torque {j} RMS {} N m", scale[j]);
    }
    for axis in 0..3 {
        let rms = (train.windows.iter().map(|w| w.zeta[0][3 + axis].powi(2)).sum::<f64>() / d as f64).sqrt();
        let peak = train.windows.iter().map(|w| w.zeta[0][3 + axis].abs()).fold(0.0, f64::max);
        assert!(rms > 0.2 && peak > 1.0, "angular velocity about axis {axis}: rms {rms}, peak {peak} rad/s");
    }
}

#[test]
fn bad_configurations_are_named() {
    let dir = temp_dir("config");
    let good = std::fs::read_to_string(root().join("configs/generate-data.toml")).unwrap();
    let cases = [
        ("sample_rate_hz = 120.0", "sample_rate_hz = 100.0", "whole multiple"),
        ("flights = 18", "flights = 0", "flights = 0"),
        ("flights = 18", "flights = 300000", "= 1.440e7 windows: at most 1e7"),
        ("max_angle_deg = 30.0", "max_angle_deg = 400.0", "initial.max_angle_deg = 400"),
        (
            "position_half_extent_m = [0.5, 0.5, 0.5]",
            "position_half_extent_m = [0.5, -0.5, 0.5]",
            "target.position_half_extent_m",
        ),
        ("kp_n_per_m = [0.108, 0.108, 0.108]", "kp_n_per_m = [0.108, 0.0, 0.108]", "kp_n_per_m[1] = 0"),
        ("flights = 18", "flights = 18\nflihgts = 3", "unknown field `flihgts`"),
        ("integrator = \"lie-rk4\"", "integrator = \"euler\"", "euler"),
    ];
    for (from, to, want) in cases {
        assert!(good.contains(from), "{from}");
        let path = dir.join("c.toml");
        std::fs::write(&path, good.replacen(from, to, 1)).unwrap();
        let e = format!("{:#}", GenerateConfig::from_file(&path).unwrap_err());
        assert!(e.contains("c.toml") && e.contains(want), "`{e}` does not contain `{want}`");
    }
    // A missing robot names the config and the robot file.
    let path = dir.join("robot.toml");
    std::fs::write(&path, good.replace("robot = \"hexarotor.urdf\"", "robot = \"nope.urdf\"")).unwrap();
    let no_stop = std::sync::atomic::AtomicBool::new(false);
    let e = hamnav::generate::generate_datasets(&path, &[], None, &dir.join("out"), &no_stop).unwrap_err();
    let e = format!("{e:#}");
    assert!(e.contains("robot.toml") && e.contains("nope.urdf"), "{e}");
}

#[test]
fn the_seed_changes_the_flights() {
    let mut config = GenerateConfig::from_file(&root().join("configs/generate-data.toml")).unwrap();
    config.flights = 2;
    config.train_windows_per_flight = 2;
    config.test_windows_per_flight = 1;
    let robot = Multirotor::from_urdf_file(root().join("configs/hexarotor.urdf")).unwrap();
    let a = generate(&config, &robot, |_| {}).unwrap();
    assert_eq!((a.train.len(), a.test.len()), (4, 2));
    // Flight 0 does not depend on the number of flights.
    config.flights = 1;
    let b = generate(&config, &robot, |_| {}).unwrap();
    assert_eq!(b.train.windows[..], a.train.windows[..2]);
    config.seed += 1;
    let c = generate(&config, &robot, |_| {}).unwrap();
    assert_ne!(c.train.windows[0], a.train.windows[0]);
}
