//! The training of `hamnav train`: the SE(3) Hamiltonian neural ODE of paper section 3 on a dataset.
//!
//! Reads `configs/train.toml` (or `--config`), the train/test MCAP datasets, trains with
//! full-batch Adam showing a progress bar, and writes into the run folder (`--out`):
//! `loss_log.csv`, checkpoints (`checkpoint.json` and the folder it names, holding
//! `model.safetensors` and `optimizer.safetensors`, committed as one set every
//! `checkpoint_every` iterations and at the end, see [`hamnav_hamiltonian::save_checkpoint`]),
//! `metrics.json`, `config.resolved.toml` and `provenance.json` (`hamnav_runs::Provenance`: the
//! code version, the seeds, the data's and the checkpoints' hashes), and the plots of section 3.2 (loss curve, learned `J^-1` and `B` along a
//! test flight after the best scale, open-loop rollouts of the test windows, the held-out 1-s tails of the
//! training flights; `hamnav evaluate-model` scores a run on flights of another seed), PNG and SVG.
//! `--resume` continues a stopped run exactly, whatever instant it was stopped or killed at:
//! every file is written to a temporary name and renamed into place (but `loss_log.csv`, which
//! grows a flushed line per iteration so that it can be followed live, and is rewritten from
//! the checkpoint on resuming), and a resumed run's outputs equal an uninterrupted run's byte
//! for byte (but the wall times in `metrics.json` and the invocation in `provenance.json`). Ctrl-C saves a
//! checkpoint before exiting (during the final evaluation it stops that, which `--resume`
//! redoes); a non-finite loss or gradient stops with a message and keeps the last good
//! checkpoint.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hamnav_hamiltonian::{
    CHECKPOINT_JSON, Dataset, Evaluation, Flight, HamiltonianModel, LossRecord, ModelErrors,
    NeuralHamiltonian, RigidBody, RotationSweep, StepOutcome, TrainConfig, Trainer, dataset_hash,
    evaluate_model_until, flights_from_windows, load_checkpoint, remove_stale_sets, rollout_pair,
    rotation_sweep_until, save_checkpoint, write_atomic,
};
use nalgebra::Matrix3;
use serde::Serialize;

use crate::overrides::Override;
use hamnav_runs::{Figure, Panel, Series, Style};
use hamnav_runs::{InputFile, Provenance, RESOLVED_CONFIG_FILE, checkpoint_files, write_resolved_config};

mod no_truth;
pub use no_truth::{NO_TRUTH, RolloutMetrics};

/// The default configuration file, looked up in the working directory and its parents.
pub const DEFAULT_CONFIG: &str = "configs/train.toml";
/// The default training data (the `generate-data` output); the test file is its `-test` twin.
pub const DEFAULT_DATA: &str = "datasets/hexarotor-train.mcap";

/// One training invocation: what `hamnav train` runs (its options), and what the commands that
/// train a model of their own ask for (the default model made when missing,
/// [`crate::ensure`]; the data sweep's models).
#[derive(Debug, Clone, Default)]
pub struct TrainRun {
    /// `--set SECTION.KEY=VALUE` overrides of the configuration.
    pub overrides: Vec<Override>,
    /// The configuration (TOML) [default: configs/train.toml, looked up in the working
    /// directory and its parents; with `resume`, the checkpoint's own].
    pub config: Option<PathBuf>,
    /// The training dataset.
    pub data: PathBuf,
    /// The test dataset [default: `data` with `-train` replaced by `-test`].
    pub test_data: Option<PathBuf>,
    /// The run folder.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint.
    pub resume: bool,
    /// Stop (with a checkpoint, as Ctrl-C does) after this many iterations of this
    /// invocation.
    pub stop_after: Option<u64>,
    /// No progress bar (also when stderr is not a terminal).
    pub quiet: bool,
}

/// How a training invocation ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunOutcome {
    /// All iterations done; metrics and plots written.
    Finished(Box<Metrics>),
    /// All iterations done with no truth (`[evaluation] truth_known = false`): the rollout
    /// metrics and plots written.
    FinishedWithoutTruth(Box<RolloutMetrics>),
    /// Stopped early (Ctrl-C or --stop-after) after saving a checkpoint (or, stopped during
    /// the final evaluation, with the final checkpoint saved and no metrics).
    Stopped {
        /// Iterations completed.
        iteration: u64,
    },
    /// A non-finite loss or gradient: stopped without updating; the last good checkpoint is
    /// kept.
    NonFinite {
        /// The iteration whose loss or gradient was not finite.
        iteration: u64,
        /// The last checkpointed iteration.
        last_checkpoint: Option<u64>,
    },
}

/// `metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct Metrics {
    /// Iterations completed.
    pub iterations: u64,
    /// Training loss at the final parameters (sum over windows and steps).
    pub final_train_loss: f64,
    /// Test loss at the final parameters (sum over windows and steps).
    pub final_test_loss: f64,
    /// The headline errors at the final parameters (flattened: `j_inv_rel_err`, `b_rel_err`,
    /// ... are top-level keys of `metrics.json`), copied from [`Self::evaluation`].
    #[serde(flatten)]
    pub errors: ModelErrors,
    /// Rollout length, s.
    pub rollout_s: f64,
    /// Wall time of this invocation, s.
    pub wall_s: f64,
    /// Training wall time per iteration in this invocation, s.
    pub s_per_iter: f64,
    /// Learned parameters.
    pub params: usize,
    /// Fitted scale of the angular block (`J^-1 -> g J^-1`, torque rows of B / g).
    pub gamma_angular: f64,
    /// Fitted scale of the linear block (1 when the mass is known).
    pub gamma_linear: f64,
    /// Windows in the training and test sets.
    pub train_windows: usize,
    /// Windows in the test set.
    pub test_windows: usize,
    /// SHA-256 of the train and test data.
    pub dataset_hash: String,
    /// Largest tilt (angle between the body and world z axes) in the train and test data,
    /// degrees: the orientations the model has seen (every heading is flown).
    pub data_max_tilt_deg: f64,
    /// Over uniformly random orientations of the whole of SO(3) (upside down included), after
    /// the test flights' scale: 99th percentile and largest relative error of `J^-1`.
    pub so3_j_inv_rel_err_p99: f64,
    /// The same, largest.
    pub so3_j_inv_rel_err_max: f64,
    /// Over SO(3): 99th percentile of the relative error of `B`.
    pub so3_b_rel_err_p99: Option<f64>,
    /// The same, largest.
    pub so3_b_rel_err_max: Option<f64>,
    /// Over SO(3): 99th percentile of the condition number of `B`.
    pub so3_b_cond_p99: f64,
    /// The same, largest.
    pub so3_b_cond_max: f64,
    /// Over random orientations tilted at most 90 degrees (any heading): largest relative
    /// error of `J^-1`.
    pub tilt90_j_inv_rel_err_max: f64,
    /// The same for `B`.
    pub tilt90_b_rel_err_max: Option<f64>,
    /// The same, largest condition number of `B`.
    pub tilt90_b_cond_max: f64,
    /// The full orientation sweeps (SO(3), tilt <= 90 degrees, tilt <= the data's).
    pub rotation_sweeps: Vec<RotationSweep>,
    /// The full evaluation (per flight).
    pub evaluation: Evaluation,
    /// What the data cannot identify, so that the errors above that involve it measure the
    /// initialization and extrapolation rather than learning (e.g. `J^-1` from flights that
    /// never rotate, the columns of `B` whose controls are always 0); absent when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub non_identifiable: Vec<String>,
}

/// The quantities `config`'s model learns that `train` and `test` cannot identify (the
/// entries of [`Metrics::non_identifiable`]).
pub fn non_identifiable(
    config: &TrainConfig,
    train: &Dataset,
    test: &Dataset,
    max_tilt_deg: f64,
) -> Vec<String> {
    use hamnav_hamiltonian::{InputMatrixConfig, MassBlockConfig};
    let mut out = Vec::new();
    let windows = || train.windows.iter().chain(&test.windows);
    let max_rate = windows()
        .flat_map(|w| w.zeta.iter())
        .map(|z| z.fixed_rows::<3>(3).norm())
        .fold(0.0f64, |a, b| if b.is_nan() { a } else { a.max(b) });
    if matches!(config.model.angular_mass, MassBlockConfig::Learned { .. }) && max_rate < 1e-9 {
        out.push(format!(
            "J^-1: the data never rotate (largest angular rate {max_rate:.1e} rad/s), so the inverse inertia \
             is not identifiable: j_inv_rel_err and the so3_/tilt90_ J^-1 errors measure the initialization"
        ));
    }
    if matches!(config.model.input_matrix, InputMatrixConfig::Learned { .. }) {
        let m = config.model.inputs;
        let mut sum = vec![0.0f64; m];
        for w in windows() {
            for (s, u) in sum.iter_mut().zip(&w.u) {
                *s += u * u;
            }
        }
        let idle: Vec<usize> = (0..m).filter(|&j| sum[j] == 0.0).collect();
        if !idle.is_empty() {
            out.push(format!(
                "B columns {idle:?}: their controls are always 0 in the data, so these columns are not \
                 identifiable: b_rel_err and the so3_/tilt90_ B errors include them"
            ));
        }
    }
    if max_tilt_deg < 1e-3 {
        out.push(format!(
            "R: the data never tilt (largest tilt {max_tilt_deg:.1e} deg), so J^-1(R) and B(R) away from \
             level are extrapolations (the so3_ and tilt90_ fields)"
        ));
    }
    out
}

/// What the evaluation says the data cannot pin down: the common scale of `J^-1` and the
/// torque rows of `B` (section 3.2; the gauge-free products are reported instead) and the
/// weakly identified entries of `B`.
pub fn gauge_notes(config: &TrainConfig, evaluation: &Evaluation) -> Vec<String> {
    use hamnav_hamiltonian::{InputMatrixConfig, MassBlockConfig};
    let mut out = Vec::new();
    let learned_b = matches!(config.model.input_matrix, InputMatrixConfig::Learned { .. });
    if matches!(config.model.angular_mass, MassBlockConfig::Learned { .. }) && learned_b {
        out.push(format!(
            "J^-1 and the torque rows of B: each only up to one common scale (fitted gamma_angular = {:.6}); \
             j_inv_rel_err and b_rel_err are after that fit, j_inv_b_rel_err (J^-1 B_w) needs none",
            evaluation.scale.angular
        ));
    }
    if learned_b && !evaluation.errors.weak_b_entries.is_empty() {
        out.push(format!(
            "B entries {:?} ([row, column]): a fit of the accelerations to {}% pins them only to worse than the \
             RMS entry of B ((M^-1)_ii times the RMS of input j is that small), so the data barely determine \
             them: b_rel_err includes them, b_rel_err_identified and the control-weighted errors do not (or \
             weigh them by their effect)",
            evaluation.errors.weak_b_entries,
            100.0 * hamnav_hamiltonian::WEAK_ENTRY_RATIO
        ));
    }
    out
}

/// Reads a training configuration file (with `[evaluation.truth] robot` resolved into the
/// robot's mass, inertia and input matrix, [`crate::inputs::resolve_truth`]).
pub fn read_config(path: &Path) -> Result<TrainConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_config(&text, path)
}

/// Parses and checks a training configuration; `path` names it in errors (with `[evaluation.truth]
/// robot` resolved as [`read_config`] does).
pub fn parse_config(text: &str, path: &Path) -> Result<TrainConfig> {
    let mut config: TrainConfig =
        toml::from_str(text).with_context(|| format!("parsing {}", path.display()))?;
    config.validate().with_context(|| format!("in {}", path.display()))?;
    crate::inputs::resolve_truth(&mut config, path)?;
    Ok(config)
}

/// The input-dimension check of `train`, before any work: the model of `config` (read from
/// `source`), both datasets and the evaluation's truth must have the same number of inputs.
pub fn check_training_inputs(
    config: &TrainConfig,
    source: &Path,
    train: &Dataset,
    train_file: &Path,
    test: &Dataset,
    test_file: &Path,
) -> Result<()> {
    use crate::inputs::{InputSide, TrainingSides, check_inputs};
    let mut sides = vec![
        InputSide::model_config(config.model.inputs, source),
        InputSide::dataset(train, train_file),
        InputSide::dataset(test, test_file),
    ];
    if config.evaluation.truth_known {
        sides.push(InputSide::truth(&config.evaluation.truth, source));
    }
    check_inputs(&sides)
}

fn test_path(args: &TrainRun) -> PathBuf {
    match &args.test_data {
        Some(p) => p.clone(),
        None => test_path_for(&args.data),
    }
}

/// The test dataset beside the training dataset `data`: `-train` replaced by `-test` in its
/// file name (or `test-` prefixed when it has no `-train`).
pub fn test_path_for(data: &Path) -> PathBuf {
    let name = data.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let test =
        if name.contains("-train") { name.replacen("-train", "-test", 1) } else { format!("test-{name}") };
    data.with_file_name(test)
}

/// Whether `dir` holds a finished training run.
pub fn is_finished_run(dir: &Path) -> bool {
    // A finished run has its metrics; a checkpoint alone may be a stopped run.
    dir.join(CHECKPOINT_JSON).exists() && dir.join("metrics.json").exists()
}

fn read_dataset(path: &Path) -> Result<Dataset> {
    Dataset::read(path).with_context(|| format!("reading dataset {}", path.display()))
}

/// The files of the run folder written by [`write_atomic`] (whose temporary `<name>.tmp` a
/// killed run can leave behind).
const ATOMIC_OUTPUTS: [&str; 4] =
    ["loss_log.csv", "metrics.json", hamnav_runs::PROVENANCE_FILE, hamnav_runs::RESOLVED_CONFIG_FILE];
/// Plots are drawn into `<run>/.plots-tmp-<pid>` and renamed into place when all are drawn.
const PLOTS_TMP_PREFIX: &str = ".plots-tmp-";

/// Removes what a killed invocation can leave in the run folder `dir`: temporary files and
/// folders, and the checkpoint sets `checkpoint.json` does not name.
fn remove_leftovers(dir: &Path) -> Result<()> {
    remove_stale_sets(dir).with_context(|| format!("cleaning {}", dir.display()))?;
    for name in ATOMIC_OUTPUTS {
        remove_if_exists(&dir.join(format!("{name}.tmp")))?;
    }
    for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let entry = entry.with_context(|| format!("reading {}", dir.display()))?;
        if entry.file_name().to_str().is_some_and(|n| n.starts_with(PLOTS_TMP_PREFIX)) {
            std::fs::remove_dir_all(entry.path())
                .with_context(|| format!("removing {}", entry.path().display()))?;
        }
    }
    Ok(())
}

fn remove_if_exists(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(e).with_context(|| format!("removing {}", path.display()))
        }
        _ => Ok(()),
    }
}

/// Runs a training invocation; `stop` is polled between iterations and during the final
/// evaluation (Ctrl-C).
pub fn run_training(args: &TrainRun, stop: &AtomicBool) -> Result<RunOutcome> {
    let started = Instant::now();
    let train = read_dataset(&args.data)?;
    let test_file = test_path(args);
    let test = read_dataset(&test_file)?;
    let ckpt_json = args.out.join(CHECKPOINT_JSON);
    let mut config_source = None;
    let mut trainer = if args.resume {
        let ckpt =
            load_checkpoint(&args.out).with_context(|| format!("resuming from {}", args.out.display()))?;
        config_source.clone_from(&args.config);
        let (config, source) = match &args.config {
            Some(p) => (parse_config(&crate::overrides::read(p, &args.overrides)?, p)?, p.clone()),
            None if !args.overrides.is_empty() => bail!(
                "--set changes a configuration file, and this --resume has none: it continues with the \
                 configuration saved in {} (pass --config FILE with --set to change it)",
                args.out.join(CHECKPOINT_JSON).display()
            ),
            None => (ckpt.meta.config.clone(), args.out.join(CHECKPOINT_JSON)),
        };
        check_training_inputs(&config, &source, &train, &args.data, &test, &test_file)?;
        Trainer::from_checkpoint(config, ckpt, &train, &test).with_context(|| {
            format!("resuming {} on {} and {}", args.out.display(), args.data.display(), test_file.display())
        })?
    } else {
        if ckpt_json.exists() {
            bail!(
                "{} already holds a training run: pass --resume to continue it or choose another --out",
                args.out.display()
            );
        }
        let path = match &args.config {
            Some(p) => p.clone(),
            None => crate::shared::default_config(DEFAULT_CONFIG)?,
        };
        let config = parse_config(&crate::overrides::read(&path, &args.overrides)?, &path)?;
        check_training_inputs(&config, &path, &train, &args.data, &test, &test_file)?;
        config_source = Some(path);
        Trainer::new(config, &train, &test).with_context(|| {
            format!("setting up training on {} and {}", args.data.display(), test_file.display())
        })?
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    remove_leftovers(&args.out)?;
    if args.resume {
        // The loss log and the metrics follow the checkpoint: a run killed after a commit but
        // before the loss log's rewrite, or resumed with more iterations after it finished,
        // must not show another state's outputs.
        if !trainer.finished() {
            remove_if_exists(&args.out.join("metrics.json"))?;
        }
    } else {
        // A fresh run: outputs of a run killed before its first checkpoint belong to nothing.
        for name in ATOMIC_OUTPUTS {
            remove_if_exists(&args.out.join(name))?;
        }
    }
    // What this run is made of, before it starts: the resolved configuration, the code, the
    // data (and, resuming, the checkpoint it continues), hashed.
    let mut record = Provenance::new("train", trainer.config(), RESOLVED_CONFIG_FILE)?
        .input(InputFile::hash("train_data", &args.data)?.with_dataset_hash(dataset_hash(&[&train])))
        .input(InputFile::hash("test_data", &test_file)?.with_dataset_hash(dataset_hash(&[&test])));
    if let Some(p) = &config_source {
        record = record.source(p);
    }
    if args.resume {
        for f in checkpoint_files(&args.out)? {
            record = record.input(InputFile { role: format!("resumed_{}", f.role), ..f });
        }
    }
    write_resolved_config(&args.out, RESOLVED_CONFIG_FILE, "train", trainer.config())?;
    record.write(&args.out)?;
    // The loss log starts from the checkpoint's history (empty for a fresh run) and grows a
    // line per iteration, flushed, so a plot can follow it while the run goes on.
    let mut loss_log = LossLog::rewrite(&args.out, trainer.history())?;
    let total = trainer.total_iterations();
    let every = trainer.config().training.checkpoint_every;
    let show = !args.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = if show { indicatif::ProgressBar::new(total) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} it  {msg}  [{elapsed_precise} < {eta_precise}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(trainer.iteration());
    let mut last_checkpoint = args.resume.then(|| trainer.iteration());
    let mut test_loss = trainer.history().iter().rev().find_map(|r| r.test_loss);
    let loop_start = Instant::now();
    let first = trainer.iteration();
    let mut this_run = 0u64;
    while !trainer.finished() {
        if stop.load(Ordering::SeqCst) || args.stop_after.is_some_and(|n| this_run >= n) {
            save_checkpoint(&args.out, &trainer)?;
            loss_log.append(trainer.history(), usize::MAX)?;
            bar.abandon();
            eprintln!(
                "stopped at iteration {}; checkpoint saved in {} (continue with --resume)",
                trainer.iteration(),
                args.out.display()
            );
            return Ok(RunOutcome::Stopped { iteration: trainer.iteration() });
        }
        match trainer.step() {
            StepOutcome::Updated { train_loss } => {
                if let Some(t) = trainer.history().last().and_then(|r| r.test_loss) {
                    test_loss = Some(t);
                }
                bar.set_position(trainer.iteration());
                bar.set_message(format!(
                    "train {train_loss:.4e}  test {}",
                    test_loss.map_or("-".into(), |t| format!("{t:.4e}"))
                ));
            }
            StepOutcome::NonFinite { train_loss, bad_gradients } => {
                loss_log.append(trainer.history(), usize::MAX)?;
                bar.abandon();
                eprintln!(
                    "error: iteration {}: the training loss is {train_loss} with {bad_gradients} non-finite gradient entries; \
                     training stopped. {}",
                    trainer.iteration(),
                    match last_checkpoint {
                        Some(i) => format!(
                            "The last good checkpoint (iteration {i}) in {} is kept.",
                            args.out.display()
                        ),
                        None => "No checkpoint had been written yet.".to_string(),
                    }
                );
                return Ok(RunOutcome::NonFinite { iteration: trainer.iteration(), last_checkpoint });
            }
        }
        this_run += 1;
        // Every record but the newest, which the final evaluation may still replace.
        loss_log.append(trainer.history(), trainer.history().len().saturating_sub(1))?;
        if trainer.iteration() % every == 0 && !trainer.finished() {
            save_checkpoint(&args.out, &trainer)?;
            last_checkpoint = Some(trainer.iteration());
        }
    }
    let train_s = loop_start.elapsed().as_secs_f64();
    let iterations_run = trainer.iteration() - first;
    let final_rec = trainer.record_final();
    save_checkpoint(&args.out, &trainer)?;
    loss_log.append(trainer.history(), usize::MAX)?;
    drop(loss_log);
    // The trained model, hashed as it was committed.
    for f in checkpoint_files(&args.out)? {
        record = record.output(f);
    }
    record.write(&args.out)?;
    bar.finish_and_clear();
    let stopped = || -> Result<RunOutcome> {
        eprintln!(
            "stopped during the final evaluation; the trained model (iteration {}) is saved in {} \
             (--resume redoes the evaluation)",
            trainer.iteration(),
            args.out.display()
        );
        Ok(RunOutcome::Stopped { iteration: trainer.iteration() })
    };
    if !trainer.config().evaluation.truth_known {
        let finished = no_truth::finish(
            &args.out,
            &trainer,
            (&train, &test),
            final_rec,
            (started, train_s, iterations_run),
            loss_figure(trainer.history()),
            stop,
        )?;
        return Ok(match finished {
            Some(metrics) => RunOutcome::FinishedWithoutTruth(metrics),
            None => RunOutcome::Stopped { iteration: trainer.iteration() },
        });
    }
    let config = trainer.config().clone();
    let truth = config.evaluation.truth.rigid_body()?;
    let Some(evaluation) = evaluate_model_until(
        trainer.model(),
        &truth,
        &test,
        config.evaluation.rollout_s,
        config.evaluation.rollout,
        stop,
    )
    .context("evaluating the learned model on the test flights")?
    else {
        return stopped();
    };
    let flights = flights_from_windows(&test)?;
    let data_max_tilt_deg = hamnav_navigation::max_or_nan(
        train
            .windows
            .iter()
            .chain(&test.windows)
            .flat_map(|w| w.q.iter())
            .map(|q| q[11].clamp(-1.0, 1.0).acos().to_degrees()),
    );
    let e = &config.evaluation;
    let mut sweeps: Vec<RotationSweep> = Vec::new();
    for tilt in [180.0, 90.0, data_max_tilt_deg] {
        let sweep = rotation_sweep_until(
            trainer.model(),
            &truth,
            &evaluation.scale,
            e.rotation_samples,
            tilt,
            e.rotation_seed,
            stop,
        );
        let Some(sweep) = sweep else { return stopped() };
        sweeps.push(sweep);
    }
    let plots = Plots {
        history: trainer.history(),
        model: trainer.model(),
        truth: &truth,
        flights: &flights,
        evaluation: &evaluation,
        config: &config,
    };
    if !write_plots(&args.out, &plots, stop)? {
        return stopped();
    }
    let metrics = Metrics {
        iterations: trainer.iteration(),
        final_train_loss: final_rec.train_loss,
        final_test_loss: final_rec.test_loss.unwrap_or(f64::NAN),
        errors: evaluation.errors.clone(),
        rollout_s: config.evaluation.rollout_s,
        wall_s: started.elapsed().as_secs_f64(),
        s_per_iter: if iterations_run > 0 { train_s / iterations_run as f64 } else { 0.0 },
        params: trainer.model().num_params(),
        gamma_angular: evaluation.scale.angular,
        gamma_linear: evaluation.scale.linear,
        train_windows: train.len(),
        test_windows: test.len(),
        dataset_hash: trainer.dataset_hash().to_string(),
        data_max_tilt_deg,
        so3_j_inv_rel_err_p99: sweeps[0].j_inv_rel_err.p99,
        so3_j_inv_rel_err_max: sweeps[0].j_inv_rel_err.max,
        so3_b_rel_err_p99: sweeps[0].b_rel_err.map(|s| s.p99),
        so3_b_rel_err_max: sweeps[0].b_rel_err.map(|s| s.max),
        so3_b_cond_p99: sweeps[0].b_cond.p99,
        so3_b_cond_max: sweeps[0].b_cond.max,
        tilt90_j_inv_rel_err_max: sweeps[1].j_inv_rel_err.max,
        tilt90_b_rel_err_max: sweeps[1].b_rel_err.map(|s| s.max),
        tilt90_b_cond_max: sweeps[1].b_cond.max,
        rotation_sweeps: sweeps,
        non_identifiable: {
            let mut v = non_identifiable(&config, &train, &test, data_max_tilt_deg);
            v.extend(gauge_notes(&config, &evaluation));
            v
        },
        evaluation,
    };
    let json = serde_json::to_vec_pretty(&metrics)?;
    write_atomic(&args.out.join("metrics.json"), &json)?;
    Ok(RunOutcome::Finished(Box::new(metrics)))
}

const LOSS_LOG_HEADER: &str = "iteration,train_loss,test_loss,learning_rate,lm_damping,lm_objective\n";

/// One line of `loss_log.csv`.
fn loss_line(r: &LossRecord) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:e}"));
    format!(
        "{},{:e},{},{:e},{},{}\n",
        r.iteration,
        r.train_loss,
        opt(r.test_loss),
        r.learning_rate,
        opt(r.damping),
        opt(r.objective)
    )
}

/// Writes `loss_log.csv` (atomically).
pub fn write_loss_log(dir: &Path, history: &[LossRecord]) -> Result<()> {
    let mut s = String::from(LOSS_LOG_HEADER);
    for r in history {
        s.push_str(&loss_line(r));
    }
    write_atomic(&dir.join("loss_log.csv"), s.as_bytes())?;
    Ok(())
}

/// `loss_log.csv` while training runs: written whole from a history, then appended to a line
/// per record and flushed, so `tail -f` or a plot follows the run. Its lines are always the
/// first records of the trainer's history; a record already written that the history no
/// longer holds as written (the final evaluation replacing it) makes it rewrite the file.
struct LossLog {
    dir: PathBuf,
    file: std::fs::File,
    written: usize,
    last: Option<LossRecord>,
}

impl LossLog {
    /// Writes the file from `history` (atomically) and opens it for appending.
    fn rewrite(dir: &Path, history: &[LossRecord]) -> Result<Self> {
        write_loss_log(dir, history)?;
        let path = dir.join("loss_log.csv");
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {} for appending", path.display()))?;
        Ok(Self { dir: dir.to_path_buf(), file, written: history.len(), last: history.last().copied() })
    }

    /// Appends the records of `history` up to index `upto` (exclusive) not yet written, and
    /// flushes.
    fn append(&mut self, history: &[LossRecord], upto: usize) -> Result<()> {
        use std::io::Write as _;
        let upto = upto.min(history.len());
        let consistent = self.written <= history.len()
            && (self.written == 0 || history.get(self.written - 1) == self.last.as_ref());
        if !consistent {
            *self = Self::rewrite(&self.dir, &history[..upto])?;
            return Ok(());
        }
        if upto <= self.written {
            return Ok(());
        }
        let text: String = history[self.written..upto].iter().map(loss_line).collect();
        let path = self.dir.join("loss_log.csv");
        self.file
            .write_all(text.as_bytes())
            .with_context(|| format!("cannot append to {}", path.display()))?;
        self.file.flush().with_context(|| format!("cannot append to {}", path.display()))?;
        self.written = upto;
        self.last = history.get(upto - 1).copied();
        Ok(())
    }
}

/// What the plots show.
struct Plots<'a> {
    history: &'a [LossRecord],
    model: &'a NeuralHamiltonian,
    truth: &'a RigidBody,
    flights: &'a [Flight],
    evaluation: &'a Evaluation,
    config: &'a TrainConfig,
}

/// Draws the plots into a temporary folder of `dir` and, when all are drawn, renames each
/// (synced) into `dir`; `false` when `stop` was set before (nothing is renamed then).
fn write_plots(dir: &Path, plots: &Plots<'_>, stop: &AtomicBool) -> Result<bool> {
    let tmp = dir.join(format!("{PLOTS_TMP_PREFIX}{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
    }
    std::fs::create_dir(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let drawn = draw_plots(&tmp, plots, stop);
    let done = match drawn {
        Ok(Some(names)) => {
            for name in names {
                for ext in ["png", "svg"] {
                    let file = format!("{name}.{ext}");
                    let from = tmp.join(&file);
                    std::fs::File::open(&from)
                        .and_then(|f| f.sync_all())
                        .with_context(|| format!("syncing {}", from.display()))?;
                    std::fs::rename(&from, dir.join(&file))
                        .with_context(|| format!("writing {}", dir.join(&file).display()))?;
                }
            }
            Ok(true)
        }
        Ok(None) => Ok(false),
        Err(e) => Err(e),
    };
    std::fs::remove_dir_all(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
    done
}

/// The loss curve (paper Fig. 2c): train and test loss per iteration, log scale.
fn loss_figure(history: &[LossRecord]) -> Figure {
    let train: Vec<(f64, f64)> = history.iter().map(|r| (r.iteration as f64, r.train_loss)).collect();
    let test: Vec<(f64, f64)> =
        history.iter().filter_map(|r| r.test_loss.map(|t| (r.iteration as f64, t))).collect();
    Figure::new(
        vec![Panel {
            title: "Training loss (sum over windows and steps)".into(),
            x_label: "iteration".into(),
            y_label: "loss".into(),
            log_y: true,
            series: vec![Series::line("train", 0, train), Series::line("test", 1, test)],
            ..Default::default()
        }],
        1,
    )
}

/// Draws every plot into `dir`; the names (without extension) drawn, or `None` when `stop`
/// was set before one of them.
fn draw_plots(dir: &Path, plots: &Plots<'_>, stop: &AtomicBool) -> Result<Option<Vec<&'static str>>> {
    let &Plots { history, model, truth, flights, evaluation, config } = plots;
    let stopped = || stop.load(Ordering::SeqCst);
    let mut drawn = Vec::new();
    // Loss curve (paper Fig. 2c).
    loss_figure(history).save(&dir.join("loss"))?;
    drawn.push("loss");
    let Some(flight) = flights.first() else { return Ok(Some(drawn)) };
    if stopped() {
        return Ok(None);
    }
    // Learned J^-1 and B along a test flight after the best scale (paper Fig. 2d-e).
    let t0 = flight.t_s[0];
    let j_true: Matrix3<f64> = truth.m_inv().fixed_view::<3, 3>(3, 3).into_owned();
    let mut diag = Vec::new();
    let mut off = Vec::new();
    let names = ["x", "y", "z"];
    for (k, (i, j)) in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)].into_iter().enumerate() {
        let pts: Vec<(f64, f64)> = flight
            .t_s
            .iter()
            .zip(&flight.states)
            .map(|(t, x)| {
                let m = model.inverse_mass(&x.q);
                let jb = evaluation.scale.block(1, &m.fixed_view::<3, 3>(3, 3).into_owned());
                (t - t0, jb[(i, j)])
            })
            .collect();
        let t_end = flight.t_s[flight.t_s.len() - 1] - t0;
        let truth_line = vec![(0.0, j_true[(i, j)]), (t_end, j_true[(i, j)])];
        let label = format!("J^-1 {}{}", names[i], names[j]);
        let target = if k < 3 { &mut diag } else { &mut off };
        target.push(Series::line(label, k % 3, pts));
        target.push(Series::dashed(if k == 0 || k == 3 { "truth" } else { "" }, 7, truth_line));
    }
    let gamma = evaluation.scale.angular;
    Figure::new(
        vec![
            Panel {
                title: format!(
                    "Learned J^-1 (diagonal) x gamma = {gamma:.4e}, test flight {}",
                    flight.flight
                ),
                x_label: "t (s)".into(),
                y_label: "1/(kg m^2)".into(),
                series: diag,
                ..Default::default()
            },
            Panel {
                title: "Learned J^-1 (off-diagonal), scaled".into(),
                x_label: "t (s)".into(),
                y_label: "1/(kg m^2)".into(),
                series: off,
                ..Default::default()
            },
        ],
        2,
    )
    .save(&dir.join("inverse_inertia"))?;
    drawn.push("inverse_inertia");
    if stopped() {
        return Ok(None);
    }
    if model.input_dim() == truth.input_dim() {
        let bs: Vec<_> =
            flight.states.iter().map(|x| evaluation.scale.input_matrix(&model.input_matrix(&x.q))).collect();
        let t_b = truth.input_matrix();
        let t_end = flight.t_s[flight.t_s.len() - 1] - t0;
        let mut nonzero = Vec::new();
        let mut zero = Vec::new();
        for i in 0..6 {
            for j in 0..t_b.ncols() {
                let pts: Vec<(f64, f64)> =
                    flight.t_s.iter().zip(&bs).map(|(t, b)| (t - t0, b[(i, j)])).collect();
                let v = t_b[(i, j)];
                if v != 0.0 {
                    let k = nonzero.len() / 2;
                    // Every entry its own line style, none the truth's dashed grey.
                    let (style, color) = hamnav_runs::cycled_style_except(k, &[(Style::Dashed, 7)]);
                    nonzero.push(Series { style, ..Series::line(format!("B{i}{j}"), color, pts) });
                    nonzero.push(Series::dashed(
                        if k == 0 { "truth" } else { "" },
                        7,
                        vec![(0.0, v), (t_end, v)],
                    ));
                } else {
                    zero.push(Series::line(if zero.is_empty() { "entries that are 0" } else { "" }, 0, pts));
                }
            }
        }
        zero.push(Series::dashed("truth", 7, vec![(0.0, 0.0), (t_end, 0.0)]));
        Figure::new(
            vec![
                Panel {
                    title: "Learned B (entries non-zero in the truth), torque rows / gamma".into(),
                    x_label: "t (s)".into(),
                    y_label: "B_ij".into(),
                    series: nonzero,
                    ..Default::default()
                },
                Panel {
                    title: "Learned B (entries zero in the truth), scaled".into(),
                    x_label: "t (s)".into(),
                    y_label: "B_ij".into(),
                    series: zero,
                    ..Default::default()
                },
            ],
            2,
        )
        .save(&dir.join("input_matrix"))?;
        drawn.push("input_matrix");
    }
    // Open-loop rollouts of held-out flights: learned model vs the true model and the data.
    let mut panels = Vec::new();
    for f in flights.iter().take(3) {
        if stopped() {
            return Ok(None);
        }
        let (pre, learned, true_states) =
            rollout_pair(model, truth, f, config.evaluation.rollout_s, config.evaluation.rollout)?;
        let t0 = pre.t_s[0];
        let mut pos = Vec::new();
        let mut att = Vec::new();
        for (k, axis) in names.iter().enumerate() {
            let series = |states: &[hamnav_hamiltonian::VelocityState]| -> Vec<(f64, f64)> {
                pre.t_s.iter().zip(states).map(|(t, x)| (t - t0, x.q[k])).collect()
            };
            pos.push(Series::line(format!("{axis} learned"), k, series(&learned)));
            pos.push(Series::dashed(if k == 0 { "true model" } else { "" }, 7, series(&true_states)));
            let rotvec = |states: &[hamnav_hamiltonian::VelocityState]| -> Vec<(f64, f64)> {
                pre.t_s
                    .iter()
                    .zip(states)
                    .map(|(t, x)| {
                        let r = hamnav_lie::project_to_so3(&x.rotation()).unwrap_or_else(|| x.rotation());
                        (t - t0, hamnav_lie::so3_log(&r)[k].to_degrees())
                    })
                    .collect()
            };
            att.push(Series::line(format!("{axis} learned"), k, rotvec(&learned)));
            att.push(Series::dashed(if k == 0 { "true model" } else { "" }, 7, rotvec(&true_states)));
        }
        panels.push(Panel {
            title: format!("Flight {}: position, open loop", pre.flight),
            x_label: "t (s)".into(),
            y_label: "m".into(),
            series: pos,
            ..Default::default()
        });
        panels.push(Panel {
            title: format!("Flight {}: rotation vector log(R)", pre.flight),
            x_label: "t (s)".into(),
            y_label: "deg".into(),
            series: att,
            ..Default::default()
        });
    }
    Figure::new(panels, 2).save(&dir.join("rollouts"))?;
    drawn.push("rollouts");
    Ok(Some(drawn))
}
