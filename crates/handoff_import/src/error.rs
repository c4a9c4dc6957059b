//! The one error type of `handoff_import`: every variant names the file and the key, episode
//! or time involved.
use std::path::PathBuf;

/// Result alias for `handoff_import`.
pub type Result<T> = std::result::Result<T, ImportError>;

/// Errors from importing or exporting recordings.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// An external program the import needs is not installed.
    #[error("`{program}` is needed to {purpose} but could not be started ({reason}); install FFmpeg (Debian/Ubuntu: `apt-get install ffmpeg`)")]
    MissingProgram {
        /// The program (`ffmpeg`, `ffprobe`).
        program: &'static str,
        /// What it was needed for.
        purpose: &'static str,
        /// Why it could not be started.
        reason: String,
    },
    /// A video file cannot be used: unreadable, truncated, empty, or with a frame rate or
    /// timing the import refuses.
    #[error("video {path}: {reason}")]
    Video {
        /// The video file.
        path: PathBuf,
        /// What is wrong, with the time where it matters.
        reason: String,
    },
    /// An image file of an image folder cannot be read.
    #[error("image {path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A key, column or field of a source file is missing or holds the wrong type or values.
    #[error("{path}: `{key}`: {reason}")]
    Field {
        /// The file (dataset folder, parquet file, HDF5 file, mapping, cut list).
        path: PathBuf,
        /// The key, column, group or field.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value inside one source episode is invalid.
    #[error("{path}: episode {episode}, frame {frame}, `{key}`: {reason}")]
    Episode {
        /// The source file or dataset.
        path: PathBuf,
        /// Episode index (or demo number) in the source.
        episode: usize,
        /// Frame index within the source episode.
        frame: usize,
        /// The key or column.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An operating-system error on a path.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A TOML file (mapping, cut list) does not parse.
    #[error("{path}: {source}")]
    Toml {
        /// The TOML file.
        path: PathBuf,
        /// The parse error (with line and column).
        source: toml::de::Error,
    },
    /// Reading or writing a handoff dataset failed.
    #[error(transparent)]
    Core(#[from] handoff_core::CoreError),
}

impl ImportError {
    /// Builds an [`ImportError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ImportError::Io {
            path: path.into(),
            source,
        }
    }

    /// Builds an [`ImportError::Field`].
    pub fn field(path: impl Into<PathBuf>, key: &str, reason: impl Into<String>) -> Self {
        ImportError::Field {
            path: path.into(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }

    /// Builds an [`ImportError::Video`].
    pub fn video(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        ImportError::Video {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
