//! The one error type of `handoff_core`: every variant names the file, episode or field involved.
use std::path::PathBuf;

/// Result alias for `handoff_core`.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Errors from building core data or reading and writing datasets.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// A file or folder the dataset needs is not there.
    #[error("missing file {path}")]
    MissingFile {
        /// The path that was looked for.
        path: PathBuf,
    },
    /// An operating-system error on a path.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A parquet file could not be read or written (truncated, corrupt, wrong schema).
    #[error("parquet file {path} is unreadable (truncated or corrupt?): {source}")]
    Parquet {
        /// The parquet file.
        path: PathBuf,
        /// The underlying error.
        source: parquet::errors::ParquetError,
    },
    /// An arrow array could not be built or read.
    #[error("arrow data in {path}: {source}")]
    Arrow {
        /// The file whose data was being handled.
        path: PathBuf,
        /// The underlying error.
        source: arrow::error::ArrowError,
    },
    /// A JSON metadata file could not be parsed or written.
    #[error("JSON file {path}: {source}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A field of a file has the wrong type, shape or value.
    #[error("{path}: field `{field}`: {reason}")]
    Field {
        /// The file holding the field.
        path: PathBuf,
        /// The field (column or JSON key).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value inside one episode is invalid.
    #[error("{path}: episode {episode}, frame {frame}, field `{field}`: {reason}")]
    Episode {
        /// The file holding the episode.
        path: PathBuf,
        /// Episode index.
        episode: usize,
        /// Frame index within the episode.
        frame: usize,
        /// The offending field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A PNG could not be encoded or decoded.
    #[error("image {what}: {source}")]
    Image {
        /// Which image (file, episode, frame).
        what: String,
        /// The underlying error.
        source: image::ImageError,
    },
    /// The output exists and overwriting was not asked for.
    #[error("{path} already exists; pass --overwrite to replace it")]
    Exists {
        /// The path that exists.
        path: PathBuf,
    },
    /// An output folder exists but may not be replaced: handoff did not write it, or wrote
    /// another kind of output there.
    #[error("refusing to replace {path}: {reason}")]
    NotOutput {
        /// The output folder.
        path: PathBuf,
        /// Why it may not be replaced.
        reason: String,
    },
    /// A command was asked to write its output over one of its own inputs.
    #[error("the output {output} is (or contains, or lies inside) the input {input}; choose another --out")]
    OutputIsInput {
        /// The output path.
        output: PathBuf,
        /// The input it collides with.
        input: PathBuf,
    },
    /// Another running process is writing the same output.
    #[error("{path} is being written by another handoff process (PID {pid}); wait for it or choose another --out")]
    BeingWritten {
        /// The output path.
        path: PathBuf,
        /// The process holding the lock.
        pid: u32,
    },
    /// A killed writer left the previous contents of an output aside, and the output is gone.
    #[error("{old} holds the previous contents of {path}, left by a writer that was killed while replacing it; move it back to {path} (or delete it) and try again")]
    Orphaned {
        /// The output path.
        path: PathBuf,
        /// The folder (or file) holding its previous contents.
        old: PathBuf,
    },
    /// A file was given where a dataset folder is expected.
    #[error("{path} is a file, not a dataset folder")]
    NotAFolder {
        /// The path given.
        path: PathBuf,
    },
    /// A value given to a constructor is invalid (wrong length, non-finite, out of range).
    #[error("invalid {what}: {reason}")]
    Invalid {
        /// What was being built.
        what: String,
        /// Why it was refused.
        reason: String,
    },
}

impl CoreError {
    /// Builds an [`CoreError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound {
            return CoreError::MissingFile { path };
        }
        CoreError::Io { path, source }
    }

    /// Builds a [`CoreError::Field`].
    pub fn field(path: impl Into<PathBuf>, field: &str, reason: impl Into<String>) -> Self {
        CoreError::Field {
            path: path.into(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    /// Builds a [`CoreError::Invalid`].
    pub fn invalid(what: &str, reason: impl Into<String>) -> Self {
        CoreError::Invalid {
            what: what.to_string(),
            reason: reason.into(),
        }
    }
}
