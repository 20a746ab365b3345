//! `hamnav import-data`: a CSV flight log exported from generated data comes back as the same
//! windows, split into train and test files; bad inputs fail naming the file.

mod common;

use common::temp_dir;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use hamnav::generate::{GenerateConfig, generate};
use hamnav_hamiltonian::Dataset;
use hamnav_sim::Multirotor;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Generated flights written as a per-sample CSV log (the format a user would export).
fn generated_log(dir: &Path) -> (PathBuf, Dataset) {
    let mut config = GenerateConfig::from_file(&root().join("configs/generate-data.toml")).unwrap();
    config.flights = 3;
    config.train_windows_per_flight = 4;
    config.test_windows_per_flight = 2;
    let robot = Multirotor::from_urdf_file(root().join("configs/hexarotor.urdf")).unwrap();
    let g = generate(&config, &robot, |_| {}).unwrap();
    let mut all = g.train.windows.clone();
    all.extend(g.test.windows.iter().cloned());
    let mut ds = Dataset { windows: all };
    ds.sort();
    let mut csv = String::from(
        "flight,t,px,py,pz,r11,r12,r13,r21,r22,r23,r31,r32,r33,vx,vy,vz,wx,wy,wz,u0,u1,u2,u3,u4,u5\n",
    );
    for f in ds.flight_ids() {
        let traj = ds.flight_trajectory(f, 1e-12).unwrap();
        for (i, t) in traj.t_s.iter().enumerate() {
            let u = &traj.controls[(i / traj.steps).min(traj.controls.len() - 1)];
            let row: Vec<String> = std::iter::once(f as f64)
                .chain(std::iter::once(*t))
                .chain(traj.q[i].iter().copied())
                .chain(traj.zeta[i].iter().copied())
                .chain(u.iter().copied())
                .map(|x| format!("{x}"))
                .collect();
            writeln!(csv, "{}", row.join(",")).unwrap();
        }
    }
    let path = dir.join("flights.csv");
    std::fs::write(&path, csv).unwrap();
    (path, ds)
}

#[test]
fn csv_log_round_trips_through_import_data() {
    let dir = temp_dir("roundtrip");
    let (csv, ds) = generated_log(&dir);
    let out = dir.join("out");
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .args(["import-data", "--input"])
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .args(["--robot", "hexarotor", "--test-flights", "1", "--input-dim", "6"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8(output.stdout).unwrap();
    assert!(stdout.contains("3 flights: 18 windows of N = 5 steps, 6 inputs"), "{stdout}");
    let (train, meta) = Dataset::read_with(out.join("flights-train.mcap"), &Default::default()).unwrap();
    let test = Dataset::read(out.join("flights-test.mcap")).unwrap();
    assert_eq!(
        (train.len(), test.len(), meta.robot.as_str(), meta.split.as_str()),
        (12, 6, "hexarotor", "train")
    );
    // The same windows as generated (times, rotations and controls exactly; positions up to
    // the rounding of re-adding the window offsets).
    let got: Vec<_> = train.windows.iter().chain(&test.windows).collect();
    for (a, b) in got.iter().zip(&ds.windows) {
        assert_eq!((a.flight, a.index), (b.flight, b.index));
        assert_eq!((&a.t_s, &a.u), (&b.t_s, &b.u));
        for k in 0..a.q.len() {
            assert!((a.q[k] - b.q[k]).amax() < 1e-15);
            assert_eq!(a.zeta[k], b.zeta[k]);
        }
    }
    // Imported again without a test split: the earlier import's test split is gone, not left
    // beside the new training split for `train` to evaluate on.
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .args(["import-data", "--input"])
        .arg(&csv)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8(output.stdout).unwrap();
    assert!(stdout.contains("removed") && stdout.contains("flights-test.mcap"), "{stdout}");
    assert!(!out.join("flights-test.mcap").exists());
    assert_eq!(Dataset::read(out.join("flights-train.mcap")).unwrap().len(), 18);
    let leftovers: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
}

#[test]
fn bad_inputs_and_options_fail_with_the_file_named() {
    let dir = temp_dir("bad");
    let (csv, _) = generated_log(&dir);
    let text = std::fs::read_to_string(&csv).unwrap();
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, text.replacen(",u5\n", ",u6\n", 1)).unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_hamnav")).arg("import-data").args(args).output().unwrap();
        assert!(!o.status.success());
        String::from_utf8(o.stderr).unwrap()
    };
    let e = run(&["--input", bad.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--input-dim", "6"]);
    assert!(
        e.contains("bad.csv") && e.contains("the windows have 5 control inputs (u), but 6 are expected"),
        "{e}"
    );
    let e = run(&["--input", csv.to_str().unwrap(), "--out", dir.to_str().unwrap(), "--test-flights", "3"]);
    assert!(e.contains("--test-flights 3: the input has only 3 flights"), "{e}");
    // Tolerances past their sane bounds are refused, naming the option, value and range.
    for (option, value) in
        [("--rotation-tolerance", "0.5"), ("--control-tolerance", "NaN"), ("--control-tolerance", "2")]
    {
        let e = run(&["--input", csv.to_str().unwrap(), "--out", dir.to_str().unwrap(), option, value]);
        assert!(e.contains(&format!("{option} = ")) && e.contains("must be finite and in ["), "{e}");
    }
    let e = run(&["--input", dir.join("none.csv").to_str().unwrap()]);
    assert!(e.contains("none.csv: cannot read"), "{e}");
}

/// A real PX4 SITL log (the hamnav-hamiltonian fixture) through `import-data` and a short
/// `train` with no truth: the report is printed, the metadata names the input, and
/// metrics.json holds the rollout errors and says that no truth was given.
#[test]
fn px4_ulog_imports_and_trains_without_a_truth() {
    let dir = temp_dir("ulog");
    let log = root().join("crates/hamnav-hamiltonian/tests/data/px4_events_filtered.ulg");
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .args(["import-data", "--input"])
        .arg(&log)
        .args(["--name", "px4", "--out"])
        .arg(&dir)
        .args(["--rate-hz", "50", "--windowing", "fixed", "--steps", "5"])
        .args(["--time-range", "16:25", "--test-time-range", "25:28.2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("actuator_motors channels [0, 1, 2, 3]"), "{stdout}");
    assert!(stdout.contains("vehicle_local_position") && stdout.contains("dropped: "), "{stdout}");
    let (train, meta) = Dataset::read_with(dir.join("px4-train.mcap"), &Default::default()).unwrap();
    assert_eq!(train.input_dim(), 4);
    assert_eq!(meta.extra.get("source_format").map(String::as_str), Some("px4-ulog"));
    assert!(
        meta.extra.get("input").is_some_and(|s| s.contains("normalised motor thrust")),
        "{:?}",
        meta.extra
    );
    assert!(train.windows.iter().all(|w| w.t_s[0] >= 16.0 && w.t_s[w.t_s.len() - 1] <= 25.0));
    let test = Dataset::read(dir.join("px4-test.mcap")).unwrap();
    assert!(test.windows.iter().all(|w| w.t_s[0] >= 25.0));
    let run = dir.join("run");
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .args(["train", "--quiet", "--config"])
        .arg(root().join("configs/train-px4.toml"))
        .arg("--data")
        .arg(dir.join("px4-train.mcap"))
        .arg("--out")
        .arg(&run)
        .args(["--set", "training.iterations=20"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("no truth given"), "{stdout}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["truth_given"], serde_json::Value::Bool(false));
    assert_eq!(m["iterations"], 20);
    for key in ["rollout_pos_err_m", "rollout_att_err_deg", "constant_velocity_pos_err_m"] {
        assert!(m[key].as_f64().is_some_and(|x| x.is_finite() && x >= 0.0), "{key}: {}", m[key]);
    }
    assert!(run.join("rollouts.png").exists() && run.join("loss.png").exists());
}

/// A ROS 2 bag (MCAP, CDR) written here the way `ros2 bag record -s mcap` writes one, odometry
/// in NED/FRD frames at 50 Hz and MAVROS RC outputs at 200 Hz, imports with its report, and the
/// dataset's metadata names the source, the input and the frames.
#[test]
fn a_ros2_bag_imports_with_its_report_and_frames() {
    use hamnav_hamiltonian::{ODOMETRY, RC_OUT, Ros2Header, Ros2Message, encode_message};
    use nalgebra::{UnitQuaternion, Vector3};
    let dir = temp_dir("ros2");
    let bag = dir.join("flight.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&bag).unwrap());
        let mut w = mcap::WriteOptions::new().profile("ros2").create(file).unwrap();
        let meta = std::collections::BTreeMap::new();
        let s = w.add_schema(ODOMETRY, "ros2msg", b"").unwrap();
        let odom = w.add_channel(s, "/mavros/local_position/odom", "cdr", &meta).unwrap();
        let s = w.add_schema(RC_OUT, "ros2msg", b"").unwrap();
        let rc = w.add_channel(s, "/mavros/rc/out", "cdr", &meta).unwrap();
        let t0: u64 = 1_700_000_000_000_000_000;
        let header = |ns: u64, frame: &str| Ros2Header { stamp_ns: i128::from(ns), frame_id: frame.into() };
        for k in 0..800u64 {
            let ns = t0 + k * 5_000_000;
            let t = (k as f64) * 0.005;
            let (ch, m, schema) = if k % 4 == 0 {
                // Flying north (NED x) at 1 m/s, 2 m up, level and heading north.
                let q = UnitQuaternion::identity();
                let m = Ros2Message::Odometry {
                    header: header(ns, "odom_ned"),
                    child_frame_id: "base_link_frd".into(),
                    position: Vector3::new(t, 0.0, -2.0),
                    orientation_wxyz: [q.w, q.i, q.j, q.k],
                    linear: Vector3::new(1.0, 0.0, 0.0),
                    angular: Vector3::zeros(),
                };
                (odom, m, ODOMETRY)
            } else {
                let pwm = (0..4).map(|i| 1500.0 + ((k + i) % 7) as f64).collect();
                (rc, Ros2Message::Input { header: Some(header(ns, "")), channels: pwm }, RC_OUT)
            };
            let data = encode_message(schema, &m).unwrap();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k as u32,
                    log_time: ns,
                    publish_time: ns,
                },
                &data,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    let output = Command::new(env!("CARGO_BIN_EXE_hamnav"))
        .args(["import-data", "--input"])
        .arg(&bag)
        .args(["--name", "ros2", "--out"])
        .arg(&dir)
        .args(["--ros2-input", "/mavros/rc/out", "--windowing", "fixed", "--steps", "5"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(
        stdout.contains("ROS 2 bag (MCAP, CDR)") && stdout.contains("/mavros/rc/out channels [0, 1, 2, 3]"),
        "{stdout}"
    );
    assert!(stdout.contains("`odom_ned` (NED)") && stdout.contains("`base_link_frd` (FRD)"), "{stdout}");
    let (train, meta) = Dataset::read_with(dir.join("ros2-train.mcap"), &Default::default()).unwrap();
    assert_eq!(train.input_dim(), 4);
    assert_eq!(meta.extra.get("source_format").map(String::as_str), Some("ros2-mcap-cdr"));
    assert!(meta.extra.get("input").is_some_and(|s| s.contains("PWM")), "{:?}", meta.extra);
    // Flying forward at 1 m/s, the body's forward axis north: ENU +y (yaw 90 deg).
    let w = &train.windows[0];
    assert!((w.zeta[0][0] - 1.0).abs() < 1e-9, "forward speed {:?}", w.zeta[0]);
    let (_, r) = hamnav_lie::pose_from_coords(&w.q[0]);
    assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-9, "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}
