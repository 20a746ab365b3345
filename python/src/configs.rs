//! The shipped configurations (`configs/` of the repository, built into the `hamnav` app crate
//! and so into the extension): the paper's two scenarios, the hexarotor URDF, the controller
//! gains, the worlds, the training, data-generation and evaluation settings. They are written
//! once into a folder of the temporary directory named after their content, so that their
//! relative paths (`robot = "hexarotor.urdf"`) resolve as in the repository.

use std::path::PathBuf;

use pyo3::prelude::*;

use crate::convert::err;

/// The folder holding the shipped configurations (written on first use): the `hamnav` app's
/// built-in files (`hamnav_runs::BUILTIN_FILES`), the same that an installed `hamnav` binary uses.
pub fn config_dir() -> PyResult<PathBuf> {
    hamnav_runs::builtin_dir().map_err(|e| err(format!("{e:#}")))
}

/// The folder holding the shipped configurations (the repository's `configs/`): the scenarios
/// `navigate-forest.toml` and `navigate-cluttered.toml`, `hexarotor.urdf`, `control.toml`,
/// `train.toml`, `generate-data.toml` and `worlds/`.
#[pyfunction]
#[pyo3(name = "config_dir")]
pub fn py_config_dir() -> PyResult<PathBuf> {
    config_dir()
}

/// The text of a shipped configuration file (e.g. "train.toml", "navigate-forest.toml").
#[pyfunction]
pub fn config_text(name: &str) -> PyResult<String> {
    let files = hamnav_runs::BUILTIN_FILES;
    files.iter().find(|(n, _)| *n == name).map(|(_, t)| String::from_utf8_lossy(t).into_owned()).ok_or_else(
        || {
            let names: Vec<&str> = files.iter().map(|(n, _)| *n).collect();
            pyo3::exceptions::PyValueError::new_err(format!(
                "no shipped configuration {name:?}; there are {names:?}"
            ))
        },
    )
}
