//! Errors of the learned-model and training code: bad configuration, data or files, each
//! naming what was wrong (the file, the field, the value).

// Some helpers serve only the training engine (feature `training`).
#![cfg_attr(not(feature = "training"), allow(dead_code))]

use std::path::PathBuf;

use crate::error::ModelError;

/// An error of model construction, training, checkpoints or evaluation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The model structure or an input is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A configuration field is invalid.
    #[error("invalid {field} = {value}: {reason}")]
    Config {
        /// The field's name.
        field: String,
        /// Its offending value.
        value: String,
        /// What it must satisfy.
        reason: String,
    },
    /// The dataset does not fit the model or is malformed.
    #[error("dataset {what}: {reason}")]
    Dataset {
        /// Which dataset (train, test, or a path).
        what: String,
        /// What is wrong.
        reason: String,
    },
    /// The model and something it is used with (the evaluation's truth, a dataset) have
    /// different numbers of inputs.
    #[error("the model has {model} inputs but {what} has {other}")]
    InputMismatch {
        /// What the model was paired with.
        what: String,
        /// The model's inputs.
        model: usize,
        /// Its inputs.
        other: usize,
    },
    /// A named tensor is missing from a checkpoint.
    #[error("tensor `{name}` is missing")]
    MissingTensor {
        /// The tensor's name.
        name: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor `{name}` has shape {actual:?}, expected {expected:?}")]
    TensorShape {
        /// The tensor's name.
        name: String,
        /// Its shape.
        actual: Vec<usize>,
        /// The expected shape.
        expected: Vec<usize>,
    },
    /// A checkpoint file cannot be read or is corrupt.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

impl TrainError {
    pub(crate) fn config(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self::Config { field: field.into(), value: value.to_string(), reason: reason.into() }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), source }
    }
}
