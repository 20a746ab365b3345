//! Errors of this crate: bad gains and configuration files (naming the file, field and value),
//! bad references and distances, and states at which the control law of eq. (stab_ctrl_law)
//! does not exist (a rank-deficient or badly conditioned `B(q)`, a singular `M^-1(q)`).

/// A bad input to the controller or a state at which the control law does not exist.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ControlError {
    /// A gain or setting is out of its domain.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidParameter {
        /// The field's name, e.g. `gains.k_r`.
        field: String,
        /// Its offending value.
        value: String,
        /// What it must satisfy.
        reason: String,
    },
    /// A configuration file could not be read.
    #[error("cannot read {file}: {message}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// A configuration file is not valid TOML for this schema, or one of its values is invalid.
    #[error("{file}: {message}")]
    Config {
        /// The file (or `<string>` for text given directly).
        file: String,
        /// What is wrong, naming the field and value.
        message: String,
    },
    /// The model has no inputs, or more than six: `B^dagger = (B^T B)^-1 B^T` needs a 6 x m
    /// input matrix of full column rank, so `1 <= m <= 6`.
    #[error("the model has {input_dim} inputs; the control law needs between 1 and 6")]
    UnsupportedInputDim {
        /// The model's number of inputs.
        input_dim: usize,
    },
    /// `B(q)` is not of full column rank, or its condition number exceeds the configured
    /// maximum, at the current configuration: the pseudo-inverse of eq. (stab_ctrl_law) does not
    /// exist or would amplify errors beyond use.
    #[error(
        "B(q) is rank deficient or badly conditioned at this state: condition number {condition_number:.3e} (largest singular value {largest_singular_value:.3e}, smallest {smallest_singular_value:.3e}) exceeds the maximum {max_condition_number:.3e}"
    )]
    IllConditionedInput {
        /// `sigma_max / sigma_min` of `B(q)` (infinite when `B(q)` is rank deficient).
        condition_number: f64,
        /// The largest singular value of `B(q)`.
        largest_singular_value: f64,
        /// The smallest singular value of `B(q)`.
        smallest_singular_value: f64,
        /// The configured maximum (`input_matrix.max_condition_number`).
        max_condition_number: f64,
    },
    /// `M^-1(q)` is not positive definite at this configuration, so the momentum
    /// `p = M(q) zeta` of a measured velocity does not exist.
    #[error("M^-1(q) is not positive definite at this configuration")]
    SingularMass,
    /// The under-actuated law's desired attitude does not exist at this state: the desired
    /// thrust vector vanishes, or points along the reference heading (a 90 degree tilt).
    #[error("no desired attitude at this state: {reason}")]
    NoDesiredAttitude {
        /// Which condition failed.
        reason: &'static str,
    },
    /// The state or the model's terms at it contain a NaN or an infinity.
    #[error("non-finite {what} at this state")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
    },
}
