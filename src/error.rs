//! One error type for the whole core, mapped once to Python exceptions in the
//! binding layer.

use thiserror::Error;

/// Everything that can go wrong when building or running a simulation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CdprError {
    /// A known parameter got a value outside its admissible range (or NaN/inf).
    #[error("invalid value for parameter '{name}': {reason}")]
    InvalidParameter { name: String, reason: String },
    /// A name passed to `set` that no parameter has.
    #[error("unknown parameter '{name}' (known: {known})")]
    UnknownParameter { name: String, known: String },
    /// A vector parameter got the wrong number of entries.
    #[error("parameter '{name}' takes {expected} value(s), got {got}")]
    WrongLength {
        name: String,
        expected: String,
        got: usize,
    },
    /// The cable geometry cannot hold the platform (rank-deficient Jacobian or
    /// no strictly positive internal force), so the robot is not fully constrained.
    #[error("singular geometry in '{name}': {detail}")]
    SingularGeometry { name: String, detail: String },
    /// A name of a controller, trajectory or option that does not exist.
    #[error("unknown {what} '{name}' (expected one of: {expected})")]
    UnknownChoice {
        what: String,
        name: String,
        expected: String,
    },
}

impl CdprError {
    pub(crate) fn invalid(name: &str, reason: impl Into<String>) -> Self {
        CdprError::InvalidParameter {
            name: name.to_string(),
            reason: reason.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, CdprError>;
