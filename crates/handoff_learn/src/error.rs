//! The one error type of `handoff_learn`: every variant names the file, field, episode or step.
use std::path::PathBuf;

/// Result alias for `handoff_learn`.
pub type Result<T> = std::result::Result<T, LearnError>;

/// Errors from training, labeling, loading and evaluating networks.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// An operating-system error on a path.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The path being read or written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A TOML config could not be parsed.
    #[error("config {path}: {source}")]
    TomlRead {
        /// The TOML file.
        path: PathBuf,
        /// The underlying error.
        source: Box<toml::de::Error>,
    },
    /// A config could not be serialized to TOML.
    #[error("writing config {path}: {source}")]
    TomlWrite {
        /// The TOML file.
        path: PathBuf,
        /// The underlying error.
        source: toml::ser::Error,
    },
    /// A JSON file could not be read or written.
    #[error("JSON file {path}: {source}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A config value is invalid.
    #[error("config field `{field}`: {reason}")]
    Config {
        /// The offending field (dotted path, e.g. `train.batch_size`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A value inside one episode of the training or labeling data is unusable.
    #[error("dataset {dataset}, episode {episode}, step {step}: {reason}")]
    Data {
        /// Index of the dataset in the list passed in.
        dataset: usize,
        /// Episode index within the dataset.
        episode: usize,
        /// Step index within the episode.
        step: usize,
        /// What is wrong.
        reason: String,
    },
    /// The datasets yield no usable samples.
    #[error("no {what} in the given datasets")]
    NoSamples {
        /// What was looked for (e.g. "labeled transitions").
        what: String,
    },
    /// The run folder exists and neither overwrite nor resume was asked for.
    #[error("run folder {path} already exists; pass overwrite (or resume) to use it")]
    RunExists {
        /// The run folder.
        path: PathBuf,
    },
    /// The same dataset folder was given twice (perhaps spelled differently).
    #[error("dataset {second} is the same folder as {first}; give each dataset once")]
    DuplicateDataset {
        /// The first spelling.
        first: PathBuf,
        /// The repeated one.
        second: PathBuf,
    },
    /// Datasets recorded at different control rates were given to one training run.
    #[error("{first} was recorded at {first_hz} Hz and {other} at {other_hz} Hz: an action is the motion of one control step, so one network cannot learn from both; collect or import them at one rate (`handoff import ... --fps {first_hz}`)")]
    MixedRates {
        /// The first dataset.
        first: PathBuf,
        /// Its rate.
        first_hz: u32,
        /// The first dataset of another rate.
        other: PathBuf,
        /// That one's rate.
        other_hz: u32,
    },
    /// Videos to label run at another rate than the inverse model's training data.
    #[error("the inverse model in {run} was trained on {model_hz} Hz data, the videos run at {data_hz} Hz: each label would be one {model_hz} Hz step's motion; import the videos at {model_hz} Hz (`handoff import ... --fps {model_hz}`)")]
    LabelRate {
        /// The inverse model's run folder.
        run: PathBuf,
        /// The rate it was trained at.
        model_hz: u32,
        /// The videos' rate.
        data_hz: u32,
    },
    /// A run cannot be resumed with the data given.
    #[error("cannot resume {run}: {reason}; train it afresh (overwrite) or give the data it was trained on")]
    ResumeData {
        /// The run folder.
        run: PathBuf,
        /// What differs.
        reason: String,
    },
    /// Videos given to labeling carry robot actions or come from a robot.
    #[error("the dataset to label is not human video: {reason}; label only human videos")]
    NotHumanData {
        /// What shows it is robot data.
        reason: String,
    },
    /// A run folder lacks a file it needs.
    #[error("run folder {run}: missing {file}")]
    MissingRunFile {
        /// The run folder.
        run: PathBuf,
        /// The file looked for.
        file: String,
    },
    /// The run folder holds a different kind of model than the one asked for.
    #[error("run folder {run} holds a {found} model, expected {expected}")]
    WrongModelKind {
        /// The run folder.
        run: PathBuf,
        /// What the caller needs.
        expected: String,
        /// What the folder holds.
        found: String,
    },
    /// The loss became NaN or infinite; the last good checkpoint is kept.
    #[error("loss is {value} at step {step}; stopped (last good checkpoint: {checkpoint})")]
    NonFiniteLoss {
        /// The training step.
        step: usize,
        /// The loss value.
        value: f32,
        /// The last checkpoint kept, or "none".
        checkpoint: String,
    },
    /// Weights or optimizer state could not be saved or loaded.
    #[error("weights file {path}: {reason}")]
    Weights {
        /// The weights, optimizer or checkpoint file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A PNG plot could not be written.
    #[error("image {path}: {source}")]
    Image {
        /// The PNG file.
        path: PathBuf,
        /// The underlying error.
        source: image::ImageError,
    },
    /// A network output could not be read back or had the wrong shape.
    #[error("network output ({what}): {reason}")]
    Output {
        /// Which output.
        what: String,
        /// What went wrong.
        reason: String,
    },
    /// An environment failed during evaluation.
    #[error("environment failed at seed {seed}, step {step}: {source}")]
    Env {
        /// The episode seed.
        seed: u64,
        /// The step within the rollout.
        step: usize,
        /// The environment's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A policy failed during evaluation.
    #[error("policy failed at seed {seed}, step {step}: {source}")]
    Policy {
        /// The episode seed.
        seed: u64,
        /// The step within the rollout.
        step: usize,
        /// The policy's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A core data error (frames, actions, datasets).
    #[error(transparent)]
    Core(#[from] handoff_core::CoreError),
    /// A vision parameter error (mask, augmentation).
    #[error(transparent)]
    Vision(#[from] handoff_vision::VisionError),
}

impl LearnError {
    /// Builds a [`LearnError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        LearnError::Io {
            path: path.into(),
            source,
        }
    }

    /// Builds a [`LearnError::Config`].
    pub fn config(field: &str, reason: impl Into<String>) -> Self {
        LearnError::Config {
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    /// Builds a [`LearnError::Weights`].
    pub fn weights(path: impl Into<PathBuf>, reason: impl std::fmt::Display) -> Self {
        LearnError::Weights {
            path: path.into(),
            reason: reason.to_string(),
        }
    }
}
