//! The importer's shared types: the per-sample arrays one file gives before windowing
//! ([`SampleTable`]) and the error of an import ([`ImportError`]), apart from `import` so that
//! the log converters (`ulog`, `ros2`) and the importer that calls them import them from a
//! file below both.

use std::path::PathBuf;

use hamnav_lie::Vector12;
use nalgebra::Vector6;

use crate::dataset::DatasetError;

/// An input that cannot be imported; each names the file and, when it applies, the line
/// or row and the column.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file's layout is unknown or not what it should be.
    #[error("{file}: {reason}")]
    Format {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A required column (CSV, NPY) or array (NPZ) is missing.
    #[error("{file}: missing column `{column}` (found: {found})")]
    MissingColumn {
        /// The file.
        file: PathBuf,
        /// The column or array.
        column: String,
        /// The columns or arrays that are there.
        found: String,
    },
    /// A value is unreadable or invalid.
    #[error("{file}: {location}, column `{column}`: {reason}")]
    Value {
        /// The file.
        file: PathBuf,
        /// `line L` (CSV, from 1) or `row R` (NPY/NPZ, from 0).
        location: String,
        /// The column (or array).
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// The options are inconsistent or the samples give no usable window.
    #[error("{file}: {reason}")]
    Windowing {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The windows failed the dataset's checks.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// Per-sample arrays read from one file, before windowing.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleTable {
    /// The file.
    pub file: PathBuf,
    /// How rows are named in errors (`line` for CSV, `row` for arrays) and each sample's
    /// line or row number.
    pub row_label: &'static str,
    /// Each sample's line (CSV) or row (arrays) number.
    pub rows: Vec<usize>,
    /// Times (s).
    pub t_s: Vec<f64>,
    /// World-frame coordinates `q = [p, r1, r2, r3]`, rotations projected onto SO(3).
    pub q: Vec<Vector12>,
    /// Body-frame velocities `[v, w]`.
    pub zeta: Vec<Vector6<f64>>,
    /// Controls, one row per sample.
    pub u: Vec<Vec<f64>>,
    /// Flight labels, when the file has a `flight` (or `segment`) column.
    pub flight: Option<Vec<i64>>,
}
