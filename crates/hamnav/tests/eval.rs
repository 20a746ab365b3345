//! `hamnav eval` on a tiny evaluation (small forests and rooms, a reduced LiDAR, the true model
//! for every method row so that nothing is trained): the CSV is the same bytes for one and two
//! threads, two shards merged give exactly what the unsharded run writes, an interrupted run
//! resumes from the rows already written, and bad configs are refused before the first flight
//! with the file, field and value named.

mod common;

use common::temp_dir;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use hamnav::eval::{EvalConfig, Timing, evaluate, merge, read_rows, wilson_95};

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").canonicalize().unwrap()
}

/// A small scenario base: the paper's gains and governor, an 8 x 120 LiDAR at 10 Hz, 15 m.
fn base_scenario(dir: &Path) -> PathBuf {
    let c = configs();
    let text = format!(
        r#"
name = "base"
robot = "{}"
control = "{}"
[world]
kind = "forest"
[start]
position_m = [4.0, 20.0, 1.5]
[goal]
position_m = [76.0, 20.0, 1.5]
{sensor}"#,
        c.join("hexarotor.urdf").display(),
        c.join("control.toml").display(),
        sensor = common::SMALL_SENSOR
    );
    let p = dir.join("base.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn eval_config(dir: &Path, extra: &str) -> EvalConfig {
    base_scenario(dir);
    let text = format!(
        r#"
seed = 7
worlds = 2
methods = ["governor-true", "direct-true"]
{extra}
[[family]]
name = "forest"
kind = "forest"
scenario = "base.toml"
size_m = [12.0, 6.0]
density_per_m2 = 0.08
min_gap_m = 1.5
timeout_s = 60.0

[[family]]
name = "room"
worlds = 1
kind = "cluttered"
scenario = "base.toml"
size_m = [9.0, 5.0, 3.0]
cross_walls = 1
boxes = 2
pillars = 1
overhangs = 0
timeout_s = 60.0
"#
    );
    let p = dir.join("eval.toml");
    std::fs::write(&p, text).unwrap();
    EvalConfig::from_file(&p).unwrap()
}

fn run(config: &EvalConfig, out: &Path, shard: Option<(usize, usize)>, threads: usize) -> String {
    let stop = AtomicBool::new(false);
    evaluate(config, out, shard, Some(threads), Timing::Off, &stop, false, &None).unwrap()
}

#[test]
fn sharded_merged_and_threaded_runs_write_the_same_bytes() {
    let dir = temp_dir("shards");
    let config = eval_config(&dir, "");
    run(&config, &dir.join("one"), None, 2);
    let one = std::fs::read(dir.join("one/eval.csv")).unwrap();
    let rows = read_rows(&dir.join("one/eval.csv"), false).unwrap();
    // (2 forests + 1 room: the family's own `worlds`) x 2 methods, every one a finished
    // flight of the loop.
    assert_eq!(rows.len(), 6);
    assert_eq!(rows.iter().filter(|r| r.family == "room").count(), 2);
    for r in &rows {
        assert!(["reached", "collision", "timeout", "no_path"].contains(&r.status.as_str()), "{r:?}");
        if r.method == "governor" {
            assert_eq!(r.status, "reached", "{r:?}");
            assert!(r.min_clearance_m > 0.0 && r.min_delta_e >= 0.0, "{r:?}");
        }
        assert!(r.wall_s.is_none() && r.control_us_per_step.is_none());
    }
    // The provenance record names the resolved config the folder holds and the worlds' seeds.
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("one/provenance.json")).unwrap()).unwrap();
    assert_eq!(
        (record["command"].as_str(), record["config_file"].as_str()),
        (Some("eval"), Some("eval.config.toml"))
    );
    assert!(!record["seeds"].as_object().unwrap().is_empty(), "{}", record["seeds"]);
    // Two shards, one thread each, merged: the same bytes as the unsharded two-thread run.
    run(&config, &dir.join("s1"), Some((1, 2)), 1);
    run(&config, &dir.join("s2"), Some((2, 2)), 1);
    assert_eq!(read_rows(&dir.join("s1/eval.csv"), false).unwrap().len(), 3);
    merge(&config, &[dir.join("s1"), dir.join("s2")], &dir.join("merged"), Timing::Off).unwrap();
    assert_eq!(std::fs::read(dir.join("merged/eval.csv")).unwrap(), one);
    assert_eq!(
        std::fs::read(dir.join("merged/eval.md")).unwrap(),
        std::fs::read(dir.join("one/eval.md")).unwrap()
    );
    // A shard missing, or given twice, is refused.
    let err = merge(&config, &[dir.join("s1")], &dir.join("bad"), Timing::Off).unwrap_err();
    assert!(format!("{err:#}").contains("3 of 6 flights"), "{err:#}");
    let err =
        merge(&config, &[dir.join("s1"), dir.join("s1"), dir.join("s2")], &dir.join("bad"), Timing::Off)
            .unwrap_err();
    assert!(format!("{err:#}").contains("in two shards"), "{err:#}");

    // Resume: a run interrupted after three flights (its partial file, with a torn last line)
    // flies only the rest and writes the same bytes.
    let resumed = dir.join("resumed");
    std::fs::create_dir_all(&resumed).unwrap();
    std::fs::copy(dir.join("one/eval.config.toml"), resumed.join("eval.config.toml")).unwrap();
    let text = String::from_utf8(one.clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let partial = format!("{}\n{}\n{}\n{}\n{}", lines[0], lines[1], lines[3], lines[6], &lines[2][..10]);
    std::fs::write(resumed.join("eval.partial.csv"), partial).unwrap();
    let said = run(&config, &resumed, None, 2);
    assert!(said.contains("(3 flown now)"), "{said}");
    assert_eq!(std::fs::read(resumed.join("eval.csv")).unwrap(), one);
    assert!(!resumed.join("eval.partial.csv").exists());

    // Another evaluation into the same folder is refused, not mixed in.
    let other = eval_config(&dir, "").clone();
    let mut other = other;
    other.seed = 8;
    let stop = AtomicBool::new(false);
    let err =
        evaluate(&other, &dir.join("one"), None, Some(1), Timing::Off, &stop, false, &None).unwrap_err();
    assert!(format!("{err:#}").contains("holds another evaluation"), "{err:#}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_evaluation_configs_name_the_file_field_and_value() {
    let dir = temp_dir("bad");
    base_scenario(&dir);
    for (text, expected) in [
        ("worlds = 0", "`worlds` = 0"),
        ("methods = [\"governor\"]", "unknown method \"governor\""),
        ("methods = [\"direct\", \"direct\"]", "lists \"direct\" twice"),
        ("worlds = 1000000000", "flights: at most"),
        (
            "worlds = 2\n[[family]]\nname = \"g\"\nworlds = 0\nkind = \"forest\"\nscenario = \"base.toml\"\n\
          size_m = [12.0, 6.0]\ndensity_per_m2 = 0.1\nmin_gap_m = 1.5\ntimeout_s = 60.0",
            "`family[0].worlds` (\"g\") = 0",
        ),
    ] {
        let body = format!(
            "seed = 1\nworlds = 2\nmethods = [\"direct-true\"]\n{text}\n[[family]]\nname = \"f\"\nkind = \"forest\"\n\
             scenario = \"base.toml\"\nsize_m = [12.0, 6.0]\ndensity_per_m2 = 0.1\nmin_gap_m = 1.5\ntimeout_s = 60.0\n"
        );
        // The override comes after the defaults it replaces: drop the duplicated key.
        let key = text.split('=').next().unwrap().trim();
        let body: String = body
            .lines()
            .enumerate()
            .filter(|(i, l)| !(*i < 3 && l.starts_with(key) && !l.contains(text)))
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let p = dir.join("bad.toml");
        std::fs::write(&p, body).unwrap();
        let err = format!("{:#}", EvalConfig::from_file(&p).unwrap_err());
        assert!(err.contains("bad.toml") && err.contains(expected), "{text}: {err}");
    }
    let p = dir.join("bad.toml");
    std::fs::write(
        &p,
        "seed = 1\nworlds = 1\nmethods = [\"direct-true\"]\n[[family]]\nname = \"f\"\nkind = \"forest\"\nscenario = \
         \"base.toml\"\nsize_m = [12.0, 6.0]\ndensity = 0.1\nmin_gap_m = 1.5\ntimeout_s = 60.0\n",
    )
    .unwrap();
    let err = format!("{:#}", EvalConfig::from_file(&p).unwrap_err());
    assert!(err.contains("bad.toml") && err.contains("density"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wilson_intervals_match_known_values() {
    // Known values (Wilson 1927; e.g. Newcombe 1998, Table I): 0/10 -> [0, 0.2775],
    // 10/10 -> [0.7225, 1], 5/10 -> [0.2366, 0.7634], 81/263 -> [0.2553, 0.3662].
    let close = |(a, b): (f64, f64), (x, y): (f64, f64)| (a - x).abs() < 5e-4 && (b - y).abs() < 5e-4;
    assert!(close(wilson_95(0, 10), (0.0, 0.2775)), "{:?}", wilson_95(0, 10));
    assert!(close(wilson_95(10, 10), (0.7225, 1.0)), "{:?}", wilson_95(10, 10));
    assert!(close(wilson_95(5, 10), (0.2366, 0.7634)), "{:?}", wilson_95(5, 10));
    assert!(close(wilson_95(81, 263), (0.2553, 0.3662)), "{:?}", wilson_95(81, 263));
}

/// `hamnav eval --sweep wind` on one small forest at two wind sizes: every row at every size,
/// the table and the plot written, and the robust margin, at its design bound, safe with
/// `Delta E >= 0` at every control step.
#[test]
fn a_tiny_wind_sweep_flies_every_row_at_every_size() {
    use hamnav::eval::{SWEEP_ROWS, SweepConfig, SweepKind, read_sweep, run_sweep};
    let dir = temp_dir("sweep");
    base_scenario(&dir);
    std::fs::write(
        dir.join("eval.toml"),
        "seed = 7\nworlds = 1\nmethods = [\"governor-true\"]\n[[family]]\nname = \"forest\"\nkind = \"forest\"\n\
         scenario = \"base.toml\"\nsize_m = [12.0, 6.0]\ndensity_per_m2 = 0.08\nmin_gap_m = 1.5\ntimeout_s = 60.0\n",
    )
    .unwrap();
    let file = dir.join("sweep.toml");
    let text = "eval = \"eval.toml\"\nworlds = 1\nrobust_force_bound_n = 0.01\nwind_n = [0.0, 0.01]\n\
                state_noise_m = [0.0]\nlidar_noise_m = [0.0]\npayload_kg = [0.0]\ndata_fractions = [1.0]\n";
    std::fs::write(&file, text).unwrap();
    let sweep = SweepConfig::from_toml_str(text, &file).unwrap();
    let out = dir.join("out");
    let msg = run_sweep(&sweep, SweepKind::Wind, &out, Some(2), true).unwrap();
    assert!(msg.contains("8 flights"), "{msg}");
    let rows = read_sweep(&out.join("sweep.csv")).unwrap();
    assert_eq!(rows.len(), 8);
    for size in [0.0, 0.01] {
        for row in SWEEP_ROWS {
            assert_eq!(rows.iter().filter(|r| r.size == size && r.flight.method == row.name).count(), 1);
        }
    }
    for r in rows.iter().filter(|r| r.flight.method == "governor-robust") {
        assert_ne!(r.flight.status, "collision", "{r:?}");
        assert!(r.flight.min_delta_e >= 0.0 && r.flight.min_clearance_m > 0.0, "{r:?}");
    }
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(
        md.contains("| wind norm (N) | method | success | collision | timeout | other |")
            && md.contains("governor-robust"),
        "{md}"
    );
    assert!(
        md.contains("Collisions up to its design bound (0.01 N): governor-robust 0 of 2 flights"),
        "{md}"
    );
    assert!(out.join("sweep.png").is_file() && out.join("sweep.svg").is_file());
    // Bad sizes name the field and the value.
    let bad = SweepConfig::from_toml_str(&text.replace("wind_n = [0.0, 0.01]", "wind_n = [-1.0]"), &file);
    let msg = format!("{:#}", bad.unwrap_err());
    assert!(msg.contains("sweep.toml") && msg.contains("wind_n") && msg.contains("-1"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `robot = "quadrotor"` (`eval --robot quadrotor`): every world's scenario flies the quadrotor
/// with its law's gains, and the quadrotor rows fly through the same loop (true model).
#[test]
fn the_quadrotor_flies_the_same_worlds() {
    let dir = temp_dir("quadrotor");
    let mut config = eval_config(&dir, "robot = \"quadrotor\"");
    config.methods = vec!["governor-true".into()];
    let family = &config.families[0];
    let s = hamnav::eval::world_scenario(&config, family, 0).unwrap();
    assert!(s.robot.ends_with("quadrotor.urdf"), "{:?}", s.robot);
    assert!(s.control.as_ref().is_some_and(|c| c.ends_with("control-quadrotor.toml")), "{:?}", s.control);
    run(&config, &dir.join("out"), None, 2);
    let rows = read_rows(&dir.join("out/eval.csv"), false).unwrap();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        assert_ne!(r.status, "collision", "{r:?}");
        assert!(["reached", "timeout", "no_path"].contains(&r.status.as_str()), "{r:?}");
    }
    // The config copy names the robot, so a hexarotor evaluation cannot resume into this folder.
    let copy = std::fs::read_to_string(dir.join("out/eval.config.toml")).unwrap();
    assert!(copy.contains("robot = \"quadrotor\""), "{copy}");
}
