//! The one error type of `handoff_experiment`.
use std::path::PathBuf;

/// Result alias for `handoff_experiment`.
pub type Result<T> = std::result::Result<T, ExperimentError>;

/// Errors of planning, running or reporting an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The spec file is malformed or names something unknown.
    #[error("experiment spec {path}: {reason}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An I/O error on a path.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A stage record could not be read or written.
    #[error("stage record {path}: {reason}")]
    Record {
        /// The record file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The simulator failed.
    #[error("simulator: {0}")]
    Sim(#[from] handoff_sim::SimError),
    /// Training, labeling or evaluation failed.
    #[error("learning: {0}")]
    Learn(#[from] handoff_learn::LearnError),
    /// Reading or writing a dataset failed.
    #[error("dataset: {0}")]
    Core(#[from] handoff_core::CoreError),
}
