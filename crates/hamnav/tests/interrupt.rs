//! Ctrl-C (SIGINT) in the long-running commands: `generate-data`, `train` during its final
//! evaluation, `bench train`, `experiment learned-control` and `eval` stop promptly with status
//! 130 and a message saying so, and leave no half-written output behind.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use hamnav::train::{RunOutcome, TrainRun, run_training};

const BIN: &str = env!("CARGO_BIN_EXE_hamnav");

/// How long a command may take to answer Ctrl-C (generous: the machine may be loaded).
const PROMPT: Duration = Duration::from_secs(10);

fn spawn(args: &[&std::ffi::OsStr]) -> Child {
    Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap()
}

/// Sends SIGINT to `child` after `after` (or once `ready` holds), and returns its status code,
/// stderr and how long it took to exit after the signal.
fn interrupt(child: Child, after: Duration, ready: impl Fn() -> bool) -> (Option<i32>, String, Duration) {
    let start = Instant::now();
    while start.elapsed() < after || !ready() {
        assert!(start.elapsed() < Duration::from_secs(120), "never ready");
        std::thread::sleep(Duration::from_millis(10));
    }
    let sent = Instant::now();
    let status = Command::new("kill").arg("-INT").arg(child.id().to_string()).status().unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), sent.elapsed())
}

fn files_in(dir: &Path) -> Vec<String> {
    match std::fs::read_dir(dir) {
        Ok(entries) => {
            let mut v: Vec<String> =
                entries.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
            v.sort();
            v
        }
        Err(_) => Vec::new(),
    }
}

fn repo(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel)
}

#[test]
fn generate_data_stops_on_ctrl_c_and_writes_nothing() {
    let dir = common::temp_dir("int-generate");
    // Many short flights: far longer than the test waits.
    let config = std::fs::read_to_string(repo("configs/generate-data.toml"))
        .unwrap()
        .replace("flights = 18", "flights = 200000")
        .replace("train_windows_per_flight = 24", "train_windows_per_flight = 1")
        .replace("test_windows_per_flight = 24", "test_windows_per_flight = 1")
        .replace("robot = \"hexarotor.urdf\"", &format!("robot = {:?}", repo("configs/hexarotor.urdf")));
    std::fs::write(dir.join("gen.toml"), config).unwrap();
    let out = dir.join("data");
    let child = spawn(&[
        "generate-data".as_ref(),
        "--config".as_ref(),
        dir.join("gen.toml").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    let (code, stderr, took) = interrupt(child, Duration::from_millis(800), || true);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("interrupted") && stderr.contains("nothing written"), "{stderr}");
    assert!(took < PROMPT, "answered after {took:?}");
    assert!(files_in(&out).is_empty(), "{:?}", files_in(&out));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_stops_on_ctrl_c_during_the_final_evaluation_and_resumes() {
    let dir = common::temp_dir("int-train-eval");
    common::write_datasets(&dir, &common::flights(2, 4, 6, 1), &common::flights(2, 3, 6, 2));
    // A final evaluation long enough to be interrupted: millions of orientations.
    let config = common::config(6, 1e-2);
    std::fs::write(dir.join("slow.toml"), config.clone() + "rotation_samples = 4000000\n").unwrap();
    std::fs::write(dir.join("fast.toml"), config + "rotation_samples = 256\n").unwrap();
    let run = dir.join("run");
    let data = dir.join("sim-train.mcap");
    let child = spawn(&[
        "train".as_ref(),
        "--config".as_ref(),
        dir.join("slow.toml").as_os_str(),
        "--data".as_ref(),
        data.as_os_str(),
        "--out".as_ref(),
        run.as_os_str(),
        "--quiet".as_ref(),
    ]);
    // Ready once the final checkpoint (iteration 6) is committed: the evaluation runs.
    let final_checkpoint = || hamnav_hamiltonian::load_checkpoint(&run).is_ok_and(|c| c.meta.iteration == 6);
    let (code, stderr, took) = interrupt(child, Duration::ZERO, final_checkpoint);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("stopped during the final evaluation"), "{stderr}");
    assert!(took < PROMPT, "answered after {took:?}");
    assert!(!run.join("metrics.json").exists());
    let names = files_in(&run);
    assert!(names.iter().all(|n| !n.contains("tmp") && !n.ends_with(".png")), "{names:?}");
    // Resuming redoes the evaluation (here with fewer orientations).
    let args = TrainRun {
        config: Some(dir.join("fast.toml")),
        data,
        test_data: None,
        out: run.clone(),
        resume: true,
        stop_after: None,
        quiet: true,
        overrides: Default::default(),
    };
    let RunOutcome::Finished(m) = run_training(&args, &AtomicBool::new(false)).unwrap() else {
        panic!("not finished")
    };
    assert_eq!(m.iterations, 6);
    assert!(run.join("metrics.json").exists() && run.join("rollouts.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bench_train_stops_on_ctrl_c() {
    let dir = common::temp_dir("int-bench");
    common::write_datasets(&dir, &common::flights(2, 4, 6, 1), &common::flights(2, 3, 6, 2));
    std::fs::write(dir.join("train.toml"), common::config(6, 1e-2)).unwrap();
    let child = spawn(&[
        "bench".as_ref(),
        "train".as_ref(),
        "--data".as_ref(),
        dir.join("sim-train.mcap").as_os_str(),
        "--config".as_ref(),
        dir.join("train.toml").as_os_str(),
        "--min-time-s".as_ref(),
        "1000".as_ref(),
    ]);
    let (code, stderr, took) = interrupt(child, Duration::from_millis(1500), || true);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(stderr.contains("bench train: interrupted"), "{stderr}");
    assert!(took < PROMPT, "answered after {took:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn experiment_learned_control_stops_on_ctrl_c_and_writes_no_report() {
    let dir = common::temp_dir("int-experiment");
    common::write_datasets(&dir, &common::flights(2, 4, 6, 1), &common::flights(2, 3, 6, 2));
    std::fs::write(dir.join("train.toml"), common::config(4, 1e-2) + "rotation_samples = 64\n").unwrap();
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
    assert!(matches!(run_training(&args, &AtomicBool::new(false)).unwrap(), RunOutcome::Finished(_)));
    // The barely trained B is badly conditioned: accept it (this test is about Ctrl-C).
    let control = std::fs::read_to_string(repo("configs/control.toml"))
        .unwrap()
        .replace("max_condition_number = 1e6", "max_condition_number = 1e15");
    std::fs::write(dir.join("control.toml"), control).unwrap();
    let report = dir.join("report.json");
    let child = spawn(&[
        "experiment".as_ref(),
        "learned-control".as_ref(),
        "--checkpoint".as_ref(),
        dir.join("run").as_os_str(),
        "--robot".as_ref(),
        repo("configs/hexarotor.urdf").as_os_str(),
        "--control".as_ref(),
        dir.join("control.toml").as_os_str(),
        "--trials".as_ref(),
        "1000000".as_ref(),
        "--out".as_ref(),
        report.as_os_str(),
    ]);
    let (code, stderr, took) = interrupt(child, Duration::from_millis(1500), || true);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(
        stderr.contains("learned-control: interrupted") && stderr.contains("no report written"),
        "{stderr}"
    );
    assert!(took < PROMPT, "answered after {took:?}");
    assert!(!report.exists());
    assert!(files_in(&dir).iter().all(|n| !n.contains("tmp")), "{:?}", files_in(&dir));
    // Run to the end (two short trials; whether they converge does not matter here): the
    // report, the resolved options and the provenance record, with the checkpoint's hashes.
    let out = Command::new(BIN)
        .args(["experiment", "learned-control", "--trials", "2", "--duration-s", "0.05", "--checkpoint"])
        .arg(dir.join("run"))
        .arg("--robot")
        .arg(repo("configs/hexarotor.urdf"))
        .arg("--control")
        .arg(dir.join("control.toml"))
        .arg("--out")
        .arg(&report)
        .output()
        .unwrap();
    assert!(report.exists(), "{}", String::from_utf8_lossy(&out.stderr));
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.provenance.json")).unwrap()).unwrap();
    assert_eq!(record["command"], "experiment learned-control");
    assert_eq!(record["seeds"]["seed"], 4);
    let roles: Vec<&str> =
        record["inputs"].as_array().unwrap().iter().map(|i| i["role"].as_str().unwrap()).collect();
    assert_eq!(roles, ["checkpoint", "model", "robot", "control"]);
    assert!(record["inputs"][0]["dataset_hash"].as_str().is_some_and(|h| h.len() == 64));
    let options: toml::Value =
        toml::from_str(&std::fs::read_to_string(dir.join("report.config.toml")).unwrap()).unwrap();
    assert_eq!(options["trials"].as_integer(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn eval_stops_on_ctrl_c_keeping_the_rows_flown() {
    let dir = common::temp_dir("int-eval");
    let c = repo("configs").canonicalize().unwrap();
    std::fs::write(
        dir.join("base.toml"),
        format!(
            "name = \"base\"\nrobot = \"{}\"\ncontrol = \"{}\"\n[world]\nkind = \"forest\"\n[start]\n\
             position_m = [4.0, 20.0, 1.5]\n[goal]\nposition_m = [76.0, 20.0, 1.5]\n[lidar]\nbeams = 8\n\
             azimuths = 120\nelevation_min_rad = -0.35\nelevation_max_rad = 0.35\nrate_hz = 10.0\nrange_m = 15.0\n\
             [map]\nvoxel_size_m = 0.2\ninflation_margin_m = 0.3\nmax_hit_range_m = 8.0\n",
            c.join("hexarotor.urdf").display(),
            c.join("control.toml").display()
        ),
    )
    .unwrap();
    // Far more flights than the test waits for.
    std::fs::write(
        dir.join("eval.toml"),
        "seed = 7\nworlds = 5000\nmethods = [\"direct-true\"]\n[[family]]\nname = \"forest\"\nkind = \"forest\"\n\
         scenario = \"base.toml\"\nsize_m = [12.0, 6.0]\ndensity_per_m2 = 0.08\nmin_gap_m = 1.5\ntimeout_s = 60.0\n",
    )
    .unwrap();
    let out = dir.join("eval");
    let child = spawn(&[
        "eval".as_ref(),
        "--config".as_ref(),
        dir.join("eval.toml").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--quiet".as_ref(),
    ]);
    let partial = out.join("eval.partial.csv");
    let rows = || std::fs::read_to_string(&partial).map_or(0, |t| t.lines().count());
    let (code, stderr, took) = interrupt(child, Duration::from_millis(200), || rows() >= 2);
    assert_eq!(code, Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted") && stderr.contains("run the same command again to resume"),
        "{stderr}"
    );
    assert!(took < PROMPT, "answered after {took:?}");
    assert!(rows() >= 2, "the flown rows are kept");
    assert!(!out.join("eval.csv").exists() && !out.join("eval.md").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
