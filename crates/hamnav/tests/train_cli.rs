//! `hamnav train` end to end on small simulated datasets: an interrupted and resumed run
//! equals an uninterrupted one bit for bit (Adam, and Adam then Levenberg-Marquardt stopped
//! inside either phase), a diverging run stops on the non-finite loss and
//! keeps its last good checkpoint, corrupt checkpoints and a dataset with the wrong control
//! dimension give clear errors naming the file, and the run folder holds the metrics, loss
//! log and plots.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use common::{flights, temp_dir};
use hamnav::train::{RunOutcome, TrainRun, run_training};
use hamnav_hamiltonian::{DatasetMeta, NeuralHamiltonian, checkpoint_files, load_checkpoint};

/// Writes datasets and a config into `dir`; returns the args of a run into `dir/run`.
fn setup(dir: &Path, iterations: u64, lr: f64, inputs: usize) -> TrainRun {
    let meta = DatasetMeta::default();
    flights(2, 4, inputs, 1).write(dir.join("sim-train.mcap"), &meta).unwrap();
    flights(2, 3, inputs, 2).write(dir.join("sim-test.mcap"), &meta).unwrap();
    std::fs::write(dir.join("train.toml"), common::config(iterations, lr)).unwrap();
    TrainRun {
        config: Some(dir.join("train.toml")),
        data: dir.join("sim-train.mcap"),
        test_data: None,
        out: dir.join("run"),
        resume: false,
        stop_after: None,
        quiet: true,
        overrides: Default::default(),
    }
}

fn no_stop() -> AtomicBool {
    AtomicBool::new(false)
}

#[test]
fn stopped_and_resumed_run_equals_an_uninterrupted_one_bit_for_bit() {
    let dir = temp_dir("resume");
    let args = setup(&dir, 7, 1e-2, 6);
    let full = TrainRun { out: dir.join("full"), ..args.clone() };
    let RunOutcome::Finished(m) = run_training(&full, &no_stop()).unwrap() else { panic!("not finished") };
    assert_eq!(m.iterations, 7);
    // Stop after 3 iterations (as Ctrl-C does), then resume twice (2 more, then the rest).
    let part = TrainRun { stop_after: Some(3), ..args.clone() };
    assert_eq!(run_training(&part, &no_stop()).unwrap(), RunOutcome::Stopped { iteration: 3 });
    // An override with nothing to override (the checkpoint's own configuration) is refused,
    // not dropped, and the run stays resumable.
    let set = hamnav::overrides::parse("training.iterations=9").unwrap();
    let overrides = vec![set];
    let ignored = TrainRun { resume: true, config: None, overrides, ..args.clone() };
    let err = format!("{:#}", run_training(&ignored, &no_stop()).unwrap_err());
    assert!(err.contains("--set") && err.contains("--config") && err.contains("checkpoint.json"), "{err}");
    let again = TrainRun { stop_after: Some(2), resume: true, config: None, ..args.clone() };
    assert_eq!(run_training(&again, &no_stop()).unwrap(), RunOutcome::Stopped { iteration: 5 });
    let rest = TrainRun { resume: true, config: None, ..args.clone() };
    assert!(matches!(run_training(&rest, &no_stop()).unwrap(), RunOutcome::Finished(_)));
    let (fa, fb) = (checkpoint_files(dir.join("full")).unwrap(), checkpoint_files(dir.join("run")).unwrap());
    for (a, b) in [
        (fa.model, fb.model),
        (fa.optimizer, fb.optimizer),
        (fa.json, fb.json),
        (dir.join("full/loss_log.csv"), dir.join("run/loss_log.csv")),
    ] {
        let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(x == y, "{} differs from {}", b.display(), a.display());
    }
    let a = load_checkpoint(dir.join("full")).unwrap();
    let b = load_checkpoint(dir.join("run")).unwrap();
    assert_eq!(a.meta.history, b.meta.history);
    assert_eq!(a.model.params(), b.model.params());
    // The run folder has everything a user looks for.
    for file in [
        "metrics.json",
        "loss.png",
        "loss.svg",
        "inverse_inertia.png",
        "input_matrix.svg",
        "rollouts.png",
        "checkpoint.json",
    ] {
        assert!(dir.join("run").join(file).exists(), "{file} missing");
    }
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run/metrics.json")).unwrap()).unwrap();
    for key in [
        "iterations",
        "final_train_loss",
        "final_test_loss",
        "j_inv_rel_err",
        "b_rel_err",
        "rollout_pos_err_m",
        "rollout_att_err_deg",
        "wall_s",
        "s_per_iter",
        "params",
    ] {
        assert!(metrics[key].is_number(), "{key}: {}", metrics[key]);
    }
    // The learned model loads for other crates.
    let model = NeuralHamiltonian::load(dir.join("run")).unwrap();
    assert_eq!(model.params(), b.model.params());
    // A second fresh run into the same folder is refused.
    let err = run_training(&args, &no_stop()).unwrap_err();
    assert!(format!("{err:#}").contains("--resume"), "{err:#}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_run_resumed_inside_the_levenberg_marquardt_phase_equals_an_uninterrupted_one() {
    // 3 Adam iterations, then up to 4 Levenberg-Marquardt steps; stopped once in the Adam
    // phase and once in the Levenberg-Marquardt phase (its damping is checkpointed).
    let dir = temp_dir("resume-lm");
    let args = setup(&dir, 3, 1e-2, 6);
    let config = std::fs::read_to_string(dir.join("train.toml")).unwrap().replace(
        "iterations = 3\n",
        "iterations = 3\noptimizer = \"adam-then-lm\"\nlm = { iterations = 4, l2 = 1e-6 }\n",
    );
    std::fs::write(dir.join("train.toml"), config).unwrap();
    let full = TrainRun { out: dir.join("full"), ..args.clone() };
    let RunOutcome::Finished(m) = run_training(&full, &no_stop()).unwrap() else { panic!("not finished") };
    assert!(m.iterations > 3 && m.iterations <= 7, "{}", m.iterations);
    let full_ckpt = load_checkpoint(dir.join("full")).unwrap();
    // Every Levenberg-Marquardt step decreases its objective (the loss plus the ridge), or
    // ends the phase.
    let lm: Vec<_> = full_ckpt.meta.history.iter().filter(|r| r.damping.is_some()).collect();
    assert!(!lm.is_empty());
    for pair in lm.windows(2) {
        let (a, b) = (pair[0].objective.unwrap(), pair[1].objective.unwrap());
        assert!(b < a && a >= pair[0].train_loss, "{pair:?}");
    }
    let part = TrainRun { stop_after: Some(2), ..args.clone() };
    assert_eq!(run_training(&part, &no_stop()).unwrap(), RunOutcome::Stopped { iteration: 2 });
    let again = TrainRun { stop_after: Some(3), resume: true, config: None, ..args.clone() };
    assert_eq!(run_training(&again, &no_stop()).unwrap(), RunOutcome::Stopped { iteration: 5 });
    assert!(load_checkpoint(dir.join("run")).unwrap().meta.lm.is_some());
    let rest = TrainRun { resume: true, config: None, ..args.clone() };
    assert!(matches!(run_training(&rest, &no_stop()).unwrap(), RunOutcome::Finished(_)));
    let (fa, fb) = (checkpoint_files(dir.join("full")).unwrap(), checkpoint_files(dir.join("run")).unwrap());
    for (a, b) in [(fa.model, fb.model), (dir.join("full/loss_log.csv"), dir.join("run/loss_log.csv"))] {
        let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(x == y, "{} differs from {}", b.display(), a.display());
    }
    let b = load_checkpoint(dir.join("run")).unwrap();
    assert_eq!(full_ckpt.meta.history, b.meta.history);
    assert_eq!(full_ckpt.meta.lm, b.meta.lm);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_diverging_run_stops_on_the_non_finite_loss_and_keeps_the_last_good_checkpoint() {
    let dir = temp_dir("nan");
    // Two good iterations (checkpointed), then the same run resumed with a learning rate
    // that blows the weights up.
    let args = setup(&dir, 60, 1e-2, 6);
    run_training(&TrainRun { stop_after: Some(2), ..args.clone() }, &no_stop()).unwrap();
    let text = std::fs::read_to_string(dir.join("train.toml"))
        .unwrap()
        .replace("learning_rate = 1e-2", "learning_rate = 1e4");
    std::fs::write(dir.join("diverge.toml"), text).unwrap();
    let args = TrainRun { resume: true, config: Some(dir.join("diverge.toml")), ..args };
    let outcome = run_training(&args, &no_stop()).unwrap();
    let RunOutcome::NonFinite { iteration, last_checkpoint } = outcome else {
        panic!("expected a non-finite stop, got {outcome:?}")
    };
    assert!(iteration >= 2);
    let last = last_checkpoint.expect("a checkpoint was written before the divergence");
    assert!(last >= 2 && last <= iteration);
    let ckpt = load_checkpoint(&args.out).unwrap();
    assert_eq!(ckpt.meta.iteration, last);
    assert!(ckpt.model.params().iter().all(|p| p.is_finite()));
    assert!(ckpt.meta.history.iter().all(|r| r.train_loss.is_finite()));
    assert!(!args.out.join("metrics.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupt_checkpoints_give_clear_errors_naming_the_file() {
    let dir = temp_dir("corrupt");
    let args = setup(&dir, 4, 1e-2, 6);
    run_training(&TrainRun { stop_after: Some(2), ..args.clone() }, &no_stop()).unwrap();
    let resume = TrainRun { resume: true, ..args.clone() };
    // A flipped byte in the weights.
    let set = checkpoint_files(&args.out).unwrap();
    let path = set.model.clone();
    let good = std::fs::read(&path).unwrap();
    let mut bad = good.clone();
    let k = bad.len() - 3;
    bad[k] ^= 0x55;
    std::fs::write(&path, &bad).unwrap();
    let err = format!("{:#}", run_training(&resume, &no_stop()).unwrap_err());
    assert!(err.contains("model.safetensors") && err.contains("corrupt"), "{err}");
    assert!(format!("{}", NeuralHamiltonian::load(&args.out).unwrap_err()).contains("model.safetensors"));
    std::fs::write(&path, &good).unwrap();
    // Truncated metadata.
    let json = args.out.join("checkpoint.json");
    let text = std::fs::read(&json).unwrap();
    std::fs::write(&json, &text[..text.len() / 2]).unwrap();
    let err = format!("{:#}", run_training(&resume, &no_stop()).unwrap_err());
    assert!(err.contains("checkpoint.json") && err.contains("corrupt"), "{err}");
    // Missing optimizer state.
    std::fs::write(&json, &text).unwrap();
    std::fs::remove_file(&set.optimizer).unwrap();
    let err = format!("{:#}", run_training(&resume, &no_stop()).unwrap_err());
    assert!(err.contains("optimizer.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_dataset_with_the_wrong_control_dimension_is_rejected_clearly() {
    let dir = temp_dir("dims");
    let args = setup(&dir, 2, 1e-2, 4);
    let started = std::time::Instant::now();
    let err = format!("{:#}", run_training(&args, &no_stop()).unwrap_err());
    assert!(err.contains("has 6 inputs") && err.contains("model.inputs") && err.contains("has 4"), "{err}");
    assert!(err.contains("sim-train.mcap") && err.contains("train.toml"), "{err}");
    // Refused up front: no run folder, no training time spent.
    assert!(!args.out.exists() && started.elapsed().as_secs_f64() < 5.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_four_input_model_trains_against_a_six_by_four_truth() {
    // The issue-14 case: 4-input data (say a quadrotor's) and a 4-input model. With the
    // evaluation's truth left at B = I (6 inputs) it is refused before training; with an
    // explicit 6 x 4 B it trains and writes a complete metrics.json, gauge-free numbers included.
    let dir = temp_dir("four-inputs");
    let mut args = setup(&dir, 2, 1e-2, 4);
    let config =
        std::fs::read_to_string(args.config.as_ref().unwrap()).unwrap().replace("inputs = 6", "inputs = 4");
    std::fs::write(args.config.as_ref().unwrap(), &config).unwrap();
    let err = format!("{:#}", run_training(&args, &no_stop()).unwrap_err());
    assert!(
        err.contains("evaluation's truth") && err.contains("has 6") && err.contains("has 4 inputs"),
        "{err}"
    );
    let b = "[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], \
             [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]";
    std::fs::write(
        args.config.as_ref().unwrap(),
        format!("{config}\n[evaluation.truth]\nmass_kg = 0.027\ninput_matrix = {b}\n"),
    )
    .unwrap();
    args.out = dir.join("run4");
    let RunOutcome::Finished(m) = run_training(&args, &no_stop()).unwrap() else { panic!("not finished") };
    assert!(m.errors.b_rel_err.is_some_and(f64::is_finite));
    assert!(
        m.errors.j_inv_b_rel_err.is_some_and(f64::is_finite)
            && m.errors.m_inv_b_linear_rel_err.is_some_and(f64::is_finite)
    );
    assert!(m.errors.j_inv_b_rel_err_control_weighted.is_some_and(f64::is_finite));
    assert!(args.out.join("metrics.json").exists() && args.out.join("input_matrix.png").exists());
    assert!(m.non_identifiable.iter().any(|n| n.contains("common scale")), "{:?}", m.non_identifiable);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_shipped_configs_parse_and_validate() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for name in ["configs/train.toml", "configs/train-paper.toml"] {
        let c = hamnav::train::read_config(&root.join(name)).unwrap();
        assert_eq!(c.model.inputs, 6, "{name}");
    }
    // The quadrotor's: 4 inputs, and the truth read from its URDF (6 x 4 rotor map).
    let q = hamnav::train::read_config(&root.join("configs/train-quadrotor.toml")).unwrap();
    assert_eq!((q.model.inputs, q.evaluation.truth.input_dim()), (4, 4));
    assert_eq!(q.evaluation.truth.inertia_kg_m2[2][2], 2.17e-5);
    let b = q.evaluation.truth.input_matrix().unwrap();
    assert_eq!((b[(2, 0)], b[(0, 0)]), (1.0, 0.0));
    let paper = hamnav::train::read_config(&root.join("configs/train-paper.toml")).unwrap();
    let m = NeuralHamiltonian::new(&paper.model, 0).unwrap();
    // 9-400-400-400-6 and 9-400-400-36.
    assert_eq!(
        m.num_params(),
        (9 * 400 + 400)
            + 2 * (400 * 400 + 400)
            + (400 * 6 + 6)
            + (9 * 400 + 400)
            + (400 * 400 + 400)
            + (400 * 36 + 36)
    );
    assert_eq!((paper.training.iterations, paper.training.learning_rate), (5000, 1e-3));
}

/// The loss log can be followed while training runs: with no checkpoint due before the end,
/// its lines appear (flushed) during the run, and the run folder records its configuration
/// and provenance (code version, seed, the datasets' hashes) from the start.
#[test]
fn the_loss_log_grows_while_training_runs_and_the_run_is_recorded() {
    use std::sync::atomic::Ordering;
    let dir = temp_dir("live");
    let args = setup(&dir, 400, 1e-2, 6);
    let config = std::fs::read_to_string(dir.join("train.toml"))
        .unwrap()
        .replace("checkpoint_every = 2", "checkpoint_every = 1000");
    std::fs::write(dir.join("train.toml"), config).unwrap();
    let stop = AtomicBool::new(false);
    let out = args.out.clone();
    let seen = std::thread::scope(|scope| {
        let watcher = scope.spawn(|| {
            // Lines in the loss log while no checkpoint (written at the end or on a stop) exists.
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
            while std::time::Instant::now() < deadline {
                let lines =
                    std::fs::read_to_string(out.join("loss_log.csv")).map_or(0, |t| t.lines().count());
                if lines >= 4 && !out.join("checkpoint.json").exists() {
                    stop.store(true, Ordering::SeqCst);
                    return Some(lines - 1);
                }
                std::thread::sleep(std::time::Duration::from_micros(200));
            }
            None
        });
        let outcome = run_training(&args, &stop).unwrap();
        (watcher.join().unwrap(), outcome)
    });
    let (lines, outcome) = seen;
    let lines = lines.expect("no loss-log line appeared before the run ended");
    let RunOutcome::Stopped { iteration } = outcome else { panic!("{outcome:?}") };
    assert!(lines >= 3 && (iteration as usize) >= lines, "{lines} lines seen, stopped at {iteration}");
    // After the stop the log holds every record of the checkpoint.
    let ckpt = load_checkpoint(&args.out).unwrap();
    let text = std::fs::read_to_string(args.out.join("loss_log.csv")).unwrap();
    assert_eq!(text.lines().count(), 1 + ckpt.meta.history.len());
    // The record of the run.
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(args.out.join("provenance.json")).unwrap()).unwrap();
    assert_eq!(record["command"], "train");
    assert_eq!(record["seeds"]["seed"], 3);
    assert_eq!(record["inputs"][0]["role"], "train_data");
    assert_eq!(record["inputs"][0]["sha256"].as_str().unwrap().len(), 64);
    let train = hamnav_hamiltonian::Dataset::read(dir.join("sim-train.mcap")).unwrap();
    assert_eq!(record["inputs"][0]["dataset_hash"], hamnav_hamiltonian::dataset_hash(&[&train]));
    let resolved = std::fs::read_to_string(args.out.join("config.resolved.toml")).unwrap();
    let back: hamnav_hamiltonian::TrainConfig = toml::from_str(&resolved).unwrap();
    assert_eq!(&back, &ckpt.meta.config);
    std::fs::remove_dir_all(&dir).unwrap();
}
