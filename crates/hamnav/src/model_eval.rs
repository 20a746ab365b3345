//! The scores of `hamnav evaluate-model`: a trained model (a `train` run folder) scored on any datasets, for
//! example flights generated with another seed (new initial states and targets, not the tails
//! of the training flights: a truly held-out test). For each dataset: the paper's loss (section
//! 3.1: position, `|log(R_pred R^T)^vee|^2` and velocity errors summed over the windows' N
//! steps) per window, the errors of the learned `J^-1` and `B` after the best scale (the
//! training evaluation's, [`hamnav_hamiltonian::evaluate_model`]), and the open-loop rollout
//! errors of its flights.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use hamnav_hamiltonian::{
    Dataset, LossEvaluator, NeuralHamiltonian, TrainConfig, evaluate_model_until, load_checkpoint,
};
use serde::{Deserialize, Serialize};

/// A model's scores on one dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetScore {
    /// The dataset file, as given.
    pub dataset: String,
    /// Its SHA-256 (the hash `train` records for its datasets).
    pub dataset_hash: String,
    /// Windows in it.
    pub windows: usize,
    /// Flights (runs of contiguous windows) the rollouts start from.
    pub flights: usize,
    /// The loss over every window (the training loss's sum), divided by the windows.
    pub loss_per_window: f64,
    /// Max over the flights of the relative error of the scaled `J^-1`.
    pub j_inv_rel_err: f64,
    /// The same for `B` (absent when the model has no learned input matrix to compare).
    pub b_rel_err: Option<f64>,
    /// The same for `B diag(sigma_u)` (controls weighted by their RMS on this dataset).
    pub b_rel_err_control_weighted: Option<f64>,
    /// Max position error of the open-loop rollouts, m.
    pub rollout_pos_err_m: f64,
    /// Max attitude error of the rollouts, degrees.
    pub rollout_att_err_deg: f64,
    /// Length of the rollouts, s.
    pub rollout_s: f64,
}

/// A run's scores on every dataset asked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelScores {
    /// The run folder, as given.
    pub run: String,
    /// The checkpoint's iteration.
    pub iteration: u64,
    /// Whether the run had finished (its `metrics.json` written).
    pub finished: bool,
    /// Per dataset, in the order given.
    pub datasets: Vec<DatasetScore>,
}

/// Scores `model` (trained with `config`) on `data`; `None` when `stop` was set.
pub fn score(
    model: &NeuralHamiltonian,
    config: &TrainConfig,
    data: &Dataset,
    label: &str,
    threads: usize,
    stop: &AtomicBool,
) -> Result<Option<DatasetScore>> {
    let t = &config.training;
    let mut loss =
        LossEvaluator::new(&config.model, data, t.substeps, None, t.precision, threads, t.chunk_windows)
            .with_context(|| format!("{label}: does not fit the model"))?;
    let total = loss.evaluate(model, None);
    let truth = config.evaluation.truth.rigid_body()?;
    let e = &config.evaluation;
    let Some(evaluation) = evaluate_model_until(model, &truth, data, e.rollout_s, e.rollout, stop)
        .with_context(|| format!("evaluating the model on {label}"))?
    else {
        return Ok(None);
    };
    Ok(Some(DatasetScore {
        dataset: label.to_string(),
        dataset_hash: hamnav_hamiltonian::dataset_hash(&[data]),
        windows: data.len(),
        flights: evaluation.flights.len(),
        loss_per_window: total / data.len().max(1) as f64,
        j_inv_rel_err: evaluation.errors.j_inv_rel_err,
        b_rel_err: evaluation.errors.b_rel_err,
        b_rel_err_control_weighted: evaluation.errors.b_rel_err_control_weighted,
        rollout_pos_err_m: evaluation.errors.rollout_pos_err_m,
        rollout_att_err_deg: evaluation.errors.rollout_att_err_deg,
        rollout_s: e.rollout_s,
    }))
}

/// Scores the run in `run` on each of `datasets` (already read; labelled by the given names).
pub fn score_run(
    run: &Path,
    datasets: &[(String, Dataset)],
    threads: Option<usize>,
    stop: &AtomicBool,
) -> Result<Option<ModelScores>> {
    let ckpt =
        load_checkpoint(run).with_context(|| format!("loading the training run in {}", run.display()))?;
    let config = ckpt.meta.config.clone();
    let finished = crate::train::is_finished_run(run);
    let threads = threads.unwrap_or(config.training.threads).max(1);
    // Every pairing is checked before any is scored.
    {
        use crate::inputs::{InputSide, TrainingSides, check_inputs};
        use hamnav_hamiltonian::HamiltonianModel;
        let source = run.join(hamnav_hamiltonian::CHECKPOINT_JSON);
        for (label, data) in datasets {
            check_inputs(&[
                InputSide::model(ckpt.model.input_dim(), &source),
                InputSide::dataset(data, label),
                InputSide::truth(&config.evaluation.truth, &source),
            ])?;
        }
    }
    let mut out = Vec::new();
    for (label, data) in datasets {
        let Some(s) = score(&ckpt.model, &config, data, label, threads, stop)? else { return Ok(None) };
        out.push(s);
    }
    Ok(Some(ModelScores {
        run: run.display().to_string(),
        iteration: ckpt.meta.iteration,
        finished,
        datasets: out,
    }))
}

/// Reads a dataset file.
pub fn read_dataset(path: &Path) -> Result<Dataset> {
    Dataset::read(path).with_context(|| format!("reading the dataset {}", path.display()))
}
