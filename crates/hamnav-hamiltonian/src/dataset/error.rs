//! Errors reading, validating and writing datasets: each names the file, the record (the
//! window's position in the file and its flight and index when known) and the field.

use std::fmt;
use std::path::PathBuf;

/// Which window an error is about.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordId {
    /// The window's position in the file (or dataset), from 0.
    pub message: usize,
    /// Its flight, when it could be read.
    pub flight: Option<u32>,
    /// Its index within the flight, when it could be read.
    pub index: Option<u32>,
}

impl fmt::Display for RecordId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "window #{}", self.message)?;
        match (self.flight, self.index) {
            (Some(fl), Some(ix)) => write!(f, " (flight {fl}, index {ix})"),
            (Some(fl), None) => write!(f, " (flight {fl})"),
            (None, Some(ix)) => write!(f, " (index {ix})"),
            (None, None) => Ok(()),
        }
    }
}

/// An unreadable or invalid dataset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// The file could not be opened, read, written or renamed.
    #[error("{file}: cannot {action}: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a complete, intact MCAP file.
    #[error("{file}: not a readable MCAP file (truncated or corrupt): {source}")]
    Mcap {
        /// The file.
        file: PathBuf,
        /// The MCAP error.
        #[source]
        source: mcap::McapError,
    },
    /// The file as a whole does not hold a dataset (no windows, wrong schema, ...).
    #[error("{file}: {what}")]
    File {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A file-level metadata entry is missing, malformed or disagrees with the windows.
    #[error("{file}: metadata `{key}` = {value:?}: {reason}")]
    Metadata {
        /// The file.
        file: PathBuf,
        /// The metadata key.
        key: String,
        /// Its value (empty when missing).
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// A window is malformed or invalid.
    #[error("{file}: {record}: field `{field}`: {reason}")]
    Record {
        /// The file.
        file: PathBuf,
        /// The window.
        record: RecordId,
        /// The field, e.g. `q[3][7]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The dataset's control dimension differs from the one the consumer needs.
    #[error(
        "{file}: the windows have {actual} control inputs (u), but {expected} are expected (the model's input dimension)"
    )]
    InputDim {
        /// The file.
        file: PathBuf,
        /// The dimension needed.
        expected: usize,
        /// The dataset's.
        actual: usize,
    },
}
