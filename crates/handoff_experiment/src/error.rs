//! The one error type of `handoff_experiment`.
use std::path::PathBuf;

/// Result alias for `handoff_experiment`.
pub type Result<T> = std::result::Result<T, ExperimentError>;

/// Errors of planning, running or reporting an experiment, or of an evaluation.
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
    /// An evaluation request is invalid (no trials, an unknown variant, ...).
    #[error("evaluation of task {task}: {reason}")]
    Eval {
        /// The task.
        task: String,
        /// What is wrong.
        reason: String,
    },
    /// The evaluation folder already holds rollouts.
    #[error("{path} already holds rollouts.json; pass --overwrite to replace that evaluation")]
    EvalExists {
        /// The evaluation folder.
        path: PathBuf,
    },
    /// The evaluation folder would hold the policy it evaluates.
    #[error("evaluation folder {out} is or holds the policy run folder {policy}")]
    EvalHoldsPolicy {
        /// The evaluation folder.
        out: PathBuf,
        /// The policy's run folder.
        policy: PathBuf,
    },
    /// The experiment folder holds something an experiment did not write.
    #[error("{path} is not an experiment folder: it holds {entry:?}, which no experiment writes")]
    NotExperiment {
        /// The folder.
        path: PathBuf,
        /// The unexpected entry.
        entry: String,
    },
    /// A human demo to label with the simulator's truth lacks its true action.
    #[error(
        "{dataset}: episode {episode}, step {step} has no `ground_truth.action` to label it with"
    )]
    MissingTrueAction {
        /// The human dataset.
        dataset: PathBuf,
        /// Episode index.
        episode: usize,
        /// Step index.
        step: usize,
    },
    /// An I/O error on a path.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A stage record, rollout record or report could not be read or written.
    #[error("record {path}: {reason}")]
    Record {
        /// The record file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The worker pool of a phase could not be started.
    #[error("starting {workers} worker threads: {source}")]
    Workers {
        /// Threads asked for.
        workers: usize,
        /// The underlying error.
        source: rayon::ThreadPoolBuildError,
    },
    /// The simulator failed.
    #[error("simulator: {0}")]
    Sim(Box<handoff_sim::SimError>),
    /// Training, labeling or evaluation failed.
    #[error("learning: {0}")]
    Learn(Box<handoff_learn::LearnError>),
    /// Reading or writing a dataset or an output folder failed.
    #[error("{0}")]
    Core(Box<handoff_core::CoreError>),
}

// The wrapped errors are boxed to keep `Result<T>` small.
impl From<handoff_sim::SimError> for ExperimentError {
    fn from(e: handoff_sim::SimError) -> Self {
        ExperimentError::Sim(Box::new(e))
    }
}

impl From<handoff_learn::LearnError> for ExperimentError {
    fn from(e: handoff_learn::LearnError) -> Self {
        ExperimentError::Learn(Box::new(e))
    }
}

impl From<handoff_core::CoreError> for ExperimentError {
    fn from(e: handoff_core::CoreError) -> Self {
        ExperimentError::Core(Box::new(e))
    }
}
