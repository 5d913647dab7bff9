//! Errors of the evaluation module: bad embeddings or options are a typed error naming what is
//! wrong, never a panic. The protocol's context variants ([`EvalError::Clip`],
//! [`EvalError::Scoring`], [`EvalError::Stage`]) say where it failed and keep the cause as
//! their `source` (an error chain printed with `{:#}` shows both), not in their own message.

use std::path::PathBuf;

use crate::error::ModelError;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{what}: needs at least {need} samples, got {got}")]
    TooFewSamples {
        what: &'static str,
        need: usize,
        got: usize,
    },

    #[error("{what}: row {index} contains NaN or infinity")]
    NonFinite { what: &'static str, index: usize },

    #[error("{what}: expected {expected} numbers per row, row {index} has {got}")]
    DimMismatch {
        what: &'static str,
        index: usize,
        expected: usize,
        got: usize,
    },

    #[error("{what}: {left} vs {right} rows; they must pair up one to one")]
    CountMismatch {
        what: &'static str,
        left: usize,
        right: usize,
    },

    #[error("invalid evaluation option {field}: {reason}")]
    InvalidOption { field: &'static str, reason: String },

    #[error("{what}: the eigen-decomposition did not produce finite values")]
    LinearAlgebra { what: &'static str },

    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("{}: {reason}", path.display())]
    Export { path: PathBuf, reason: String },

    /// Reading, encoding or generating for one clip failed (the clip's id named).
    #[error("{action} clip '{clip}'")]
    Clip {
        action: &'static str,
        clip: String,
        #[source]
        source: Box<EvalError>,
    },

    /// Scoring one row of the table failed.
    #[error("scoring the {row} row{}", replication.map_or_else(String::new, |r| format!(", replication {r}")))]
    Scoring {
        row: &'static str,
        replication: Option<usize>,
        #[source]
        source: Box<EvalError>,
    },

    /// Another stage of the protocol failed (what it was doing named).
    #[error("{what}")]
    Stage {
        what: String,
        #[source]
        source: Box<EvalError>,
    },

    #[error(transparent)]
    Model(#[from] ModelError),
}

impl From<symoflow_motion::error::MotionError> for EvalError {
    fn from(e: symoflow_motion::error::MotionError) -> Self {
        Self::Model(ModelError::Motion(e))
    }
}

impl From<symoflow_motion::error::ReadError> for EvalError {
    fn from(e: symoflow_motion::error::ReadError) -> Self {
        Self::Model(ModelError::Dataset(e))
    }
}
