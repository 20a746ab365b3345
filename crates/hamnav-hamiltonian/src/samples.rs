//! The importer's shared types: the per-sample arrays one file gives before windowing
//! ([`SampleTable`]) and the error of an import ([`ImportError`]), apart from `import` so that
//! the log converters (`ulog`, `ros2`) and the importer that calls them import them from a
//! file below both.

use std::path::{Path, PathBuf};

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

/// Checks the resampling options a log reader shares (ULog, ROS 2): the rate in (0, 10000]
/// Hz, a positive gap threshold, a time range with start < end and a minimum speed >= 0;
/// the error names `path` and the value.
pub(crate) fn check_resampling(
    path: &Path,
    rate_hz: Option<f64>,
    max_gap_s: Option<f64>,
    time_range_s: Option<(f64, f64)>,
    min_speed_m_s: f64,
) -> Result<(), ImportError> {
    let bad_option = |reason: String| ImportError::Windowing { file: path.to_path_buf(), reason };
    if let Some(r) = rate_hz
        && !(r.is_finite() && r > 0.0 && r <= 10_000.0)
    {
        return Err(bad_option(format!("the resampling rate {r} Hz must be in (0, 10000]")));
    }
    if let Some(g) = max_gap_s
        && !(g.is_finite() && g > 0.0)
    {
        return Err(bad_option(format!("the gap threshold {g} s must be positive")));
    }
    if let Some((a, b)) = time_range_s
        && !(a.is_finite() && b.is_finite() && a < b)
    {
        return Err(bad_option(format!("the time range {a}:{b} s must have START < END")));
    }
    if !(min_speed_m_s.is_finite() && min_speed_m_s >= 0.0) {
        return Err(bad_option(format!("the minimum speed {min_speed_m_s} m/s must be >= 0")));
    }
    Ok(())
}
