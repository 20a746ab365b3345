//! Training the SE(3) Hamiltonian neural ODE (paper section 3.1: the loss through RK4, Adam then
//! Levenberg-Marquardt) from Python: the configuration as a TOML string or a dict, a progress
//! callback after every iteration, Ctrl-C between iterations (the trainer stops with a
//! checkpoint when it has a run folder), and the PID data generation of section 3.2.

use std::path::PathBuf;

use hamnav_hamiltonian::{StepOutcome, TrainConfig, Trainer, save_checkpoint};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{config_value, err};
use crate::data::PyDataset;
use crate::model::{AnyModel, PyModel};

/// Parses a training configuration (TOML string or dict), validated.
pub fn train_config(config: &Bound<'_, PyAny>) -> PyResult<TrainConfig> {
    let value = config_value(config, "the training configuration")?;
    let config: TrainConfig =
        serde_json::from_value(value).map_err(|e| err(format!("the training configuration: {e}")))?;
    config.validate().map_err(|e| err(format!("the training configuration: {e}")))?;
    Ok(config)
}

/// Trains the model of `config` (a TOML string like `config_text("train.toml")`, or a dict
/// of the same tables) on `train`, reporting the loss on `test`.
///
/// progress: called after every iteration as `progress(iteration, total, train_loss,
/// test_loss_or_None)`; an exception it raises stops the training and is re-raised.
/// out: a run folder: checkpoints are saved there (every `checkpoint_every` iterations, at
/// the end, and on Ctrl-C), readable by `Model.load(out)` and `hamnav navigate --checkpoint`.
/// Ctrl-C (KeyboardInterrupt) is checked between iterations: the run stops, saves its
/// checkpoint when `out` is given, and the KeyboardInterrupt propagates.
///
/// Returns `(model, history)`: the trained Model and a dict of arrays `iteration`,
/// `train_loss`, `test_loss` (NaN where not evaluated) and `learning_rate`, plus `status`
/// ("finished" or "non_finite": a non-finite loss or gradient stopped the run, the model is
/// the last good one).
#[pyfunction]
#[pyo3(signature = (config, train, test, progress=None, out=None))]
pub fn train<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    train: &PyDataset,
    test: &PyDataset,
    progress: Option<Bound<'py, PyAny>>,
    out: Option<PathBuf>,
) -> PyResult<(PyModel, Bound<'py, PyDict>)> {
    let config = train_config(config)?;
    let mut trainer = py.detach(|| Trainer::new(config, &train.inner, &test.inner)).map_err(err)?;
    if let Some(dir) = &out {
        if dir.join(hamnav_hamiltonian::CHECKPOINT_JSON).exists() {
            return Err(err(format!("{} already holds a training run: choose another `out`", dir.display())));
        }
        std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create {}: {e}", dir.display())))?;
    }
    let total = trainer.total_iterations();
    let every = trainer.config().training.checkpoint_every.max(1);
    let save = |trainer: &Trainer| -> PyResult<()> {
        match &out {
            Some(dir) => save_checkpoint(dir, trainer).map_err(err),
            None => Ok(()),
        }
    };
    let mut status = "finished";
    while !trainer.finished() {
        if let Err(e) = py.check_signals() {
            save(&trainer)?;
            return Err(e);
        }
        match py.detach(|| trainer.step()) {
            StepOutcome::Updated { train_loss } => {
                if let Some(cb) = &progress {
                    let test_loss = trainer.history().last().and_then(|r| r.test_loss);
                    if let Err(e) = cb.call1((trainer.iteration(), total, train_loss, test_loss)) {
                        save(&trainer)?;
                        return Err(e);
                    }
                }
            }
            StepOutcome::NonFinite { .. } => {
                status = "non_finite";
                break;
            }
        }
        if trainer.iteration() % every == 0 && !trainer.finished() {
            py.detach(|| save(&trainer))?;
        }
    }
    if status == "finished" {
        py.detach(|| trainer.record_final());
    }
    save(&trainer)?;
    let h = PyDict::new(py);
    let hist = trainer.history();
    h.set_item("iteration", hist.iter().map(|r| r.iteration).collect::<Vec<_>>())?;
    h.set_item("train_loss", hist.iter().map(|r| r.train_loss).collect::<Vec<_>>())?;
    h.set_item("test_loss", hist.iter().map(|r| r.test_loss.unwrap_or(f64::NAN)).collect::<Vec<_>>())?;
    h.set_item("learning_rate", hist.iter().map(|r| r.learning_rate).collect::<Vec<_>>())?;
    h.set_item("status", status)?;
    let np = py.import("numpy")?;
    for key in ["iteration", "train_loss", "test_loss", "learning_rate"] {
        let v = h.get_item(key)?.ok_or_else(|| err(key))?;
        h.set_item(key, np.getattr("asarray")?.call1((v,))?)?;
    }
    Ok((PyModel { inner: AnyModel::Neural(trainer.model().clone()) }, h))
}

/// Simulates the PID flights of `hamnav generate-data` (paper section 3.2) and returns the
/// `(train, test)` datasets. config: a TOML string or dict like
/// `config_text("generate-data.toml")` (default: that file); seed overrides its seed. The
/// robot's URDF path is relative to the shipped configuration folder.
#[pyfunction]
#[pyo3(signature = (config=None, seed=None))]
pub fn generate_data(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    seed: Option<u64>,
) -> PyResult<(PyDataset, PyDataset)> {
    let dir = crate::configs::config_dir()?;
    let text = match config {
        None => crate::configs::config_text("generate-data.toml")?,
        Some(c) => {
            let v = config_value(c, "the data-generation configuration")?;
            let t: toml::Value = serde_json::from_value(v).map_err(err)?;
            toml::to_string(&t).map_err(err)?
        }
    };
    let file = dir.join("generate-data.toml");
    let mut cfg = hamnav_runs::GenerateConfig::from_toml_str(&text, &file)
        .map_err(|e| crate::convert::anyhow_err(&e))?;
    if let Some(s) = seed {
        cfg.seed = s;
    }
    let robot_path = dir.join(&cfg.robot);
    let robot = hamnav_sim::Multirotor::from_urdf_file(&robot_path).map_err(err)?;
    let stop = &crate::interrupt::STOP;
    stop.store(false, std::sync::atomic::Ordering::SeqCst);
    let generated = crate::interrupt::run_interruptibly(py, move || {
        hamnav_runs::generate_until(&cfg, &robot, &crate::interrupt::STOP, |_| {})
    })?;
    match generated.map_err(|e| crate::convert::anyhow_err(&e))? {
        Some(g) => Ok((PyDataset { inner: g.train }, PyDataset { inner: g.test })),
        None => Err(pyo3::exceptions::PyKeyboardInterrupt::new_err("generate_data interrupted")),
    }
}
