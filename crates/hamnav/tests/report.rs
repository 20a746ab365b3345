//! `hamnav report` and `hamnav evaluate-model` on small real outputs (a two-flight evaluation,
//! a few iterations of training on small simulated flights): the report's evaluation table is
//! `eval.md`'s, its training row is `metrics.json`'s, its held-out rows are what
//! `evaluate-model` scores, a missing run is reported as missing with the command that makes
//! it, and the plots it links exist.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use common::{flights, temp_dir};
use hamnav::commands::report::{Args, build};
use hamnav::eval::{EvalConfig, Timing, evaluate};
use hamnav::model_eval::{read_dataset, score_run};
use hamnav::train::{RunOutcome, run_training};
use hamnav_hamiltonian::DatasetMeta;

fn configs() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs").canonicalize().unwrap()
}

/// A two-flight evaluation (one small forest, the true model, two method rows).
fn small_eval(dir: &Path) -> std::path::PathBuf {
    let c = configs();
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
    std::fs::write(
        dir.join("eval.toml"),
        "seed = 7\nworlds = 1\nmethods = [\"governor-true\", \"direct-true\"]\n[[family]]\nname = \"forest\"\n\
         kind = \"forest\"\nscenario = \"base.toml\"\nsize_m = [12.0, 6.0]\ndensity_per_m2 = 0.08\nmin_gap_m = 1.5\n\
         timeout_s = 60.0\n",
    )
    .unwrap();
    let config = EvalConfig::from_file(&dir.join("eval.toml")).unwrap();
    let out = dir.join("eval");
    let stop = AtomicBool::new(false);
    evaluate(&config, &out, None, Some(2), Timing::On, &stop, false, &None).unwrap();
    out
}

#[test]
fn the_report_shows_what_the_commands_wrote() {
    let dir = temp_dir("report");
    let eval = small_eval(&dir);

    // A few iterations of training on small flights; held-out flights from other seeds.
    let meta = DatasetMeta::default();
    flights(2, 4, 6, 1).write(dir.join("sim-train.mcap"), &meta).unwrap();
    flights(2, 3, 6, 2).write(dir.join("sim-test.mcap"), &meta).unwrap();
    std::fs::create_dir_all(dir.join("held-out")).unwrap();
    flights(2, 4, 6, 11).write(dir.join("held-out/sim-train.mcap"), &meta).unwrap();
    flights(2, 3, 6, 12).write(dir.join("held-out/sim-test.mcap"), &meta).unwrap();
    std::fs::write(dir.join("train.toml"), common::config(4, 1e-2)).unwrap();
    let train_args = hamnav::train::TrainRun {
        overrides: Default::default(),
        config: Some(dir.join("train.toml")),
        data: dir.join("sim-train.mcap"),
        test_data: None,
        out: dir.join("train"),
        resume: false,
        stop_after: None,
        quiet: true,
    };
    let stop = AtomicBool::new(false);
    let RunOutcome::Finished(metrics) = run_training(&train_args, &stop).unwrap() else {
        panic!("training did not finish")
    };

    let args = Args {
        eval: eval.clone(),
        sweeps: dir.join("no-sweeps"),
        train: dir.join("train"),
        train_paper: dir.join("no-such-run"),
        data: dir.join("sim-train.mcap"),
        held_out: dir.join("held-out"),
        out: dir.join("docs/results.md"),
    };
    let text = build(&args).unwrap();

    // The evaluation table is eval.md's, row for row.
    let eval_md = std::fs::read_to_string(eval.join("eval.md")).unwrap();
    let table: Vec<&str> = eval_md.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(table.len(), 4, "{eval_md}");
    for line in &table {
        assert!(text.contains(line), "the report lacks eval.md's line {line:?}:\n{text}");
    }
    assert!(text.contains("2 flights: 1 worlds in 1 families x 2 method rows"), "{text}");
    assert!(text.contains("Compute: the invocation that finished it flew 2 of the 2 flights"), "{text}");
    assert!(text.contains("all forests, `governor-true`:"), "{text}");

    // The training row is metrics.json's; the missing paper run says how to make it.
    let row = format!(
        "| {} | {:.3} | {:.3e} | {:.3e} |",
        metrics.iterations, metrics.s_per_iter, metrics.final_train_loss, metrics.final_test_loss
    );
    assert!(text.contains(&row), "the report lacks {row:?}:\n{text}");
    assert!(
        text.contains("| paper protocol | `cargo xtask train --config configs/train-paper.toml"),
        "{text}"
    );
    assert!(text.contains("not run yet"), "{text}");

    // The held-out rows are what evaluate-model scores.
    let datasets = vec![
        ("test".to_string(), read_dataset(&dir.join("sim-test.mcap")).unwrap()),
        ("held-out start".to_string(), read_dataset(&dir.join("held-out/sim-train.mcap")).unwrap()),
        ("held-out tail".to_string(), read_dataset(&dir.join("held-out/sim-test.mcap")).unwrap()),
    ];
    let scores = score_run(&dir.join("train"), &datasets, None, &stop).unwrap().unwrap();
    assert_eq!(scores.iteration, metrics.iterations);
    assert!(scores.finished);
    // The test windows score as the training's own final test loss (a sum over 6 windows).
    let test = &scores.datasets[0];
    assert_eq!(test.windows, 6);
    assert!(
        (test.loss_per_window * 6.0 - metrics.final_test_loss).abs() <= 1e-12 * metrics.final_test_loss.abs(),
        "{} x 6 vs {}",
        test.loss_per_window,
        metrics.final_test_loss
    );
    assert_eq!(test.rollout_pos_err_m, metrics.errors.rollout_pos_err_m);
    for d in &scores.datasets {
        let cell = format!("| {} | {:.3e} |", d.windows, d.loss_per_window);
        assert!(text.contains(&cell), "the report lacks {cell:?}:\n{text}");
    }
    assert_ne!(scores.datasets[1].dataset_hash, scores.datasets[0].dataset_hash);

    // The linked plots exist.
    for plot in ["results/eval-time-to-goal.png", "results/eval-clearance.png", "results/training-loss.png"] {
        assert!(text.contains(plot), "{plot}");
        assert!(dir.join("docs").join(plot).is_file(), "{plot}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_report_with_no_outputs_says_what_to_run() {
    let dir = temp_dir("report-empty");
    let meta = DatasetMeta::default();
    flights(1, 2, 6, 1).write(dir.join("sim-train.mcap"), &meta).unwrap();
    flights(1, 2, 6, 2).write(dir.join("sim-test.mcap"), &meta).unwrap();
    std::fs::create_dir_all(dir.join("held-out")).unwrap();
    flights(1, 2, 6, 3).write(dir.join("held-out/sim-train.mcap"), &meta).unwrap();
    flights(1, 2, 6, 4).write(dir.join("held-out/sim-test.mcap"), &meta).unwrap();
    let args = Args {
        eval: dir.join("eval"),
        sweeps: dir.join("no-sweeps"),
        train: dir.join("train"),
        train_paper: dir.join("paper"),
        data: dir.join("sim-train.mcap"),
        held_out: dir.join("held-out"),
        out: dir.join("results.md"),
    };
    let text = build(&args).unwrap();
    assert!(text.contains("Not run yet: `cargo xtask eval`"), "{text}");
    assert_eq!(text.matches("not run yet").count(), 2, "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
