//! What every world generator shares: the arena's [`Bounds`], the [`ClearZone`]s kept free
//! around the start and the goal, a generator's [`Shortfall`]s, the [`WorldError`] of a world
//! that cannot be made and the checks that name the field at fault.

use std::path::PathBuf;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// An axis-aligned box, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    /// The lowest corner.
    pub min_m: Point3<f64>,
    /// The highest corner.
    pub max_m: Point3<f64>,
}

impl Bounds {
    /// Whether `p` is inside the box (boundary included).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min_m[i] && p[i] <= self.max_m[i])
    }

    /// Edge lengths, metres.
    pub fn size_m(&self) -> Vector3<f64> {
        self.max_m - self.min_m
    }
}

/// A region kept free of generated obstacles (for a scenario's start or goal).
///
/// The cluttered world keeps the ball of `radius_m` around `center_m` free; the forest keeps
/// the whole vertical column over the disk of `radius_m` around `center_m`'s x and y free.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClearZone {
    /// Centre, metres.
    pub center_m: Point3<f64>,
    /// Radius, metres.
    pub radius_m: f64,
}

/// Why a world could not be made. Every variant names the file or field at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A world TOML file does not parse.
    #[error("{path}: not a valid world description: {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// What the parser said (with the line and column).
        message: String,
    },
    /// An STL file does not parse.
    #[error("{path}: not a valid STL file: {message}")]
    Stl {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// An OBJ file does not parse.
    #[error("{path}: not a valid OBJ file: {message}")]
    Obj {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A mesh parsed but cannot be used.
    #[error("{path}: unusable mesh: {message}")]
    Mesh {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("invalid world: `{field}` = {value}: {reason}")]
    Invalid {
        /// The field.
        field: String,
        /// Its value.
        value: String,
        /// What it must be.
        reason: String,
    },
    /// An error in a world that a file describes.
    #[error("{path}: {source}")]
    InFile {
        /// The world file.
        path: PathBuf,
        /// The error.
        source: Box<WorldError>,
    },
    /// World files reference each other too deeply (a cycle?).
    #[error("{path}: world files nest more than {MAX_FILE_DEPTH} deep (do they reference each other?)")]
    TooDeep {
        /// The file at which the limit was hit.
        path: PathBuf,
    },
}

/// How deep world files may reference each other.
pub(crate) const MAX_FILE_DEPTH: usize = 8;

pub(crate) fn invalid(
    field: impl Into<String>,
    value: impl ToString,
    reason: impl Into<String>,
) -> WorldError {
    WorldError::Invalid { field: field.into(), value: value.to_string(), reason: reason.into() }
}

/// Checks a `[min, max]` range with `min >= floor`.
pub(crate) fn check_range(field: &str, range: [f64; 2], floor: f64) -> Result<(), WorldError> {
    let [lo, hi] = range;
    if !(lo.is_finite() && hi.is_finite()) || lo < floor || hi < lo {
        return Err(invalid(field, format!("[{lo}, {hi}]"), format!("needs finite {floor} <= min <= max")));
    }
    Ok(())
}

pub(crate) fn check_positive(field: &str, v: f64) -> Result<(), WorldError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(invalid(field, v, "must be finite and > 0")) }
}

/// A world generator's count of one kind of obstacle it placed against what its config asked
/// for (trees at a density their gaps cannot reach, boxes that do not fit the room).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shortfall {
    /// What was asked for: `trees`, `boxes`, `pillars`, `overhangs`.
    pub what: String,
    /// How many the config asked for.
    pub asked: usize,
    /// How many were placed.
    pub built: usize,
}

impl std::fmt::Display for Shortfall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} of the {} {} asked for", self.built, self.asked, self.what)
    }
}
