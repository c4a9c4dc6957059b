//! The one error type of `handoff_sim`: every variant names the file, task, variant or field involved.
use std::path::PathBuf;

/// Errors from loading tasks, building scenes, stepping environments and collecting data.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A task file could not be read.
    #[error("cannot read task file {path}: {source}")]
    Io {
        /// The task file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A task file is not valid TOML for the task schema (unknown field, wrong type, ...).
    #[error("task file {path}: {message}")]
    Parse {
        /// The task file (or `builtin:<name>` for an embedded one).
        path: PathBuf,
        /// The TOML parser's message, which names the offending field and line.
        message: String,
    },
    /// A task file parsed but one of its values is out of range or inconsistent.
    #[error("task file {path}: field `{field}`: {reason}")]
    Invalid {
        /// The task file.
        path: PathBuf,
        /// The dotted path of the field (for example `variants[2].objects[0].size_m`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A task name that the catalog does not hold.
    #[error("unknown task `{name}`; known tasks: {known}")]
    UnknownTask {
        /// The name asked for.
        name: String,
        /// The known task names, comma-separated.
        known: String,
    },
    /// A variant name that the task does not declare.
    #[error("task `{task}` has no variant `{variant}`; known variants: {known}")]
    UnknownVariant {
        /// The task.
        task: String,
        /// The variant asked for.
        variant: String,
        /// The task's variant names, comma-separated.
        known: String,
    },
    /// An action does not fit the environment (wrong action space or non-finite component).
    #[error("task `{task}`, variant `{variant}`: bad action: {reason}")]
    BadAction {
        /// The task.
        task: String,
        /// The variant.
        variant: String,
        /// What is wrong with the action.
        reason: String,
    },
    /// The physics produced a non-finite state.
    #[error("task `{task}`, variant `{variant}`: physics diverged at step {step}")]
    PhysicsDiverged {
        /// The task.
        task: String,
        /// The variant.
        variant: String,
        /// The control step at which it was noticed.
        step: usize,
    },
    /// A collection request is inconsistent.
    #[error("collect request for task `{task}`: field `{field}`: {reason}")]
    Request {
        /// The task of the request.
        task: String,
        /// The request field at fault.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A frame could not be built (an internal size mismatch).
    #[error("rendering task `{task}`, variant `{variant}`: {source}")]
    Frame {
        /// The task.
        task: String,
        /// The variant.
        variant: String,
        /// The underlying error (boxed: it is large, and rare).
        source: Box<handoff_core::CoreError>,
    },
}

/// Result alias for `handoff_sim`.
pub type Result<T> = std::result::Result<T, SimError>;
