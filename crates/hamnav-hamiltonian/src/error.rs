//! Errors of this crate: bad parameters and bad inputs, each naming what was wrong.

/// An invalid model parameter or input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// A parameter is out of its domain.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        field: &'static str,
        /// Its offending value.
        value: String,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// An input vector has the wrong length.
    #[error("{field} has length {actual}, expected {expected}")]
    WrongLength {
        /// What had the wrong length.
        field: &'static str,
        /// The length given.
        actual: usize,
        /// The length expected.
        expected: usize,
    },
    /// The mass matrix is not positive definite at this state, so the momentum of a velocity
    /// cannot be computed.
    #[error("M^-1(q) is not positive definite at this configuration")]
    SingularMass,
}
