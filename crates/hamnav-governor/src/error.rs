//! Errors for bad input (parameters, non-finite numbers, goals outside the map). Outcomes such as
//! "no path" or "holding still" are not errors: they are the status enums of the planner and
//! the governor.

use thiserror::Error;

/// A bad parameter or input. Every variant names the offending field and its value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum GovernorError {
    /// A parameter that must be strictly positive (and finite) is not.
    #[error("`{field}` must be a finite number > 0, got {value}")]
    NotPositive {
        /// The parameter's name, e.g. `k_g` or `voxel_size_m`.
        field: &'static str,
        /// The value it had.
        value: f64,
    },
    /// A parameter that must be finite and >= 0 is not.
    #[error("`{field}` must be a finite number >= 0, got {value}")]
    Negative {
        /// The parameter's name.
        field: &'static str,
        /// The value it had.
        value: f64,
    },
    /// An input that must be finite is NaN or infinite.
    #[error("`{field}` must be finite, got {value}")]
    NonFinite {
        /// The input's name, e.g. `delta_e` or `path[3].y`.
        field: String,
        /// The value it had.
        value: f64,
    },
    /// A parameter is outside the range it must lie in.
    #[error("`{field}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// The parameter's name.
        field: &'static str,
        /// The value it had.
        value: f64,
        /// What the range is.
        reason: &'static str,
    },
    /// A parameter that would make a structure too big for memory or time.
    #[error("`{field}` = {value} makes {size}: at most {limit}")]
    TooLarge {
        /// The parameter's name.
        field: &'static str,
        /// The value it had.
        value: f64,
        /// What it makes, e.g. `an inflation kernel of 2.1e9 voxels (radius 0.45 m / 0.0003 m)`.
        size: String,
        /// The limit, e.g. `1e6 voxels`.
        limit: String,
    },
    /// A planning goal (or start) outside the map's configured bounds.
    #[error("`{field}` = ({x}, {y}, {z}) lies outside the map bounds {bounds}")]
    OutsideBounds {
        /// `goal` or `start`.
        field: &'static str,
        /// Point x, metres.
        x: f64,
        /// Point y, metres.
        y: f64,
        /// Point z, metres.
        z: f64,
        /// The bounds, formatted.
        bounds: String,
    },
}

pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64, GovernorError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(GovernorError::NotPositive { field, value })
    }
}

pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<f64, GovernorError> {
    if value.is_finite() && value >= 0.0 { Ok(value) } else { Err(GovernorError::Negative { field, value }) }
}

pub(crate) fn finite(field: impl FnOnce() -> String, value: f64) -> Result<f64, GovernorError> {
    if value.is_finite() { Ok(value) } else { Err(GovernorError::NonFinite { field: field(), value }) }
}

pub(crate) fn finite_point(
    name: &str,
    p: &nalgebra::Point3<f64>,
) -> Result<nalgebra::Point3<f64>, GovernorError> {
    for (axis, v) in ["x", "y", "z"].iter().zip(p.iter()) {
        finite(|| format!("{name}.{axis}"), *v)?;
    }
    Ok(*p)
}
