//! The datasets a run is trained on: each with the folder it came from, checked to be distinct,
//! and recorded in the run folder (`training_data.json`) so evaluation can tell which tasks a
//! policy knows and a resume can refuse data of another task or action space.
use crate::error::{LearnError, Result};
use handoff_core::{ActionSpace, Dataset};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// A dataset given to training, with the folder it was read from.
#[derive(Clone, Debug, PartialEq)]
pub struct InputDataset {
    /// The dataset folder as given.
    pub path: PathBuf,
    /// Its contents.
    pub dataset: Dataset,
}

impl InputDataset {
    /// Reads the dataset folder `path`.
    pub fn read(path: impl Into<PathBuf>) -> Result<Self> {
        let path = path.into();
        let dataset = Dataset::read(&path)?;
        Ok(InputDataset { path, dataset })
    }

    /// A dataset already in memory, named by the folder it was read from (or would be written to).
    pub fn new(path: impl Into<PathBuf>, dataset: Dataset) -> Self {
        InputDataset {
            path: path.into(),
            dataset,
        }
    }
}

/// Refuses the same dataset folder twice, however its path is spelled.
pub fn check_distinct(inputs: &[InputDataset]) -> Result<()> {
    let canonical: Vec<PathBuf> = inputs.iter().map(|i| canonical(&i.path)).collect();
    for (i, a) in canonical.iter().enumerate() {
        if let Some(j) = canonical[..i].iter().position(|b| b == a) {
            return Err(LearnError::DuplicateDataset {
                first: inputs[j].path.clone(),
                second: inputs[i].path.clone(),
            });
        }
    }
    Ok(())
}

/// Refuses datasets of different control rates in one training run: an action is one control
/// step's motion, so the same move is a larger action at a lower rate.
pub fn check_same_rate(inputs: &[InputDataset]) -> Result<()> {
    let Some(first) = inputs.first() else {
        return Ok(());
    };
    let first_hz = first.dataset.info.fps;
    match inputs.iter().find(|i| i.dataset.info.fps != first_hz) {
        Some(other) => Err(LearnError::MixedRates {
            first: first.path.clone(),
            first_hz,
            other: other.path.clone(),
            other_hz: other.dataset.info.fps,
        }),
        None => Ok(()),
    }
}

/// A fingerprint as `training_data.json` writes it: 16 hex digits (JSON numbers lose a u64's
/// low bits in most readers).
fn fingerprint_hex(fingerprint: u64) -> String {
    format!("{fingerprint:016x}")
}

/// Whether two paths name the same folder, however they are spelled.
fn same_folder(a: &Path, b: &Path) -> bool {
    canonical(a) == canonical(b)
}

/// `path` with links and `.`/`..` resolved where it exists, otherwise made absolute.
fn canonical(path: &Path) -> PathBuf {
    path.canonicalize()
        .or_else(|_| std::path::absolute(path))
        .unwrap_or_else(|_| path.to_path_buf())
}

/// One dataset a run was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedOn {
    /// The dataset folder as given to training.
    pub path: PathBuf,
    /// The dataset's task (`info.task`).
    pub task: String,
    /// Its action space.
    pub action_space: ActionSpace,
    /// Its number of episodes.
    pub episodes: usize,
    /// Its control rate, steps per second (`info.fps`; absent in runs that predate it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<u32>,
    /// Each episode's [`Episode::frames_fingerprint`](handoff_core::Episode::frames_fingerprint),
    /// in hex: what tells a copy of this data, or some of its episodes, from data the run has
    /// not seen (absent in runs that predate it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episode_fingerprints: Vec<String>,
}

/// `training_data.json`: every dataset of a run, in the order given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingData {
    /// The datasets.
    pub datasets: Vec<TrainedOn>,
}

impl TrainingData {
    /// The record of `inputs`.
    pub fn of(inputs: &[InputDataset]) -> Self {
        let datasets = inputs
            .iter()
            .map(|i| TrainedOn {
                path: i.path.clone(),
                task: i.dataset.info.task.clone(),
                action_space: i.dataset.info.action_space,
                episodes: i.dataset.episodes.len(),
                fps: Some(i.dataset.info.fps),
                episode_fingerprints: i
                    .dataset
                    .episodes
                    .iter()
                    .map(|e| fingerprint_hex(e.frames_fingerprint()))
                    .collect(),
            })
            .collect();
        TrainingData { datasets }
    }

    /// How many of the episodes of `input` the run trained on: all of them when its folder is
    /// one the run read, however spelled; otherwise those whose frames match an episode of the
    /// run's data (a copy of a training dataset, or part of one, moved or renamed).
    pub fn seen_episodes(&self, input: &InputDataset) -> usize {
        if self
            .datasets
            .iter()
            .any(|d| same_folder(&d.path, &input.path))
        {
            return input.dataset.episodes.len();
        }
        let trained: HashSet<&str> = self
            .datasets
            .iter()
            .flat_map(|d| d.episode_fingerprints.iter().map(String::as_str))
            .collect();
        input
            .dataset
            .episodes
            .iter()
            .filter(|e| trained.contains(fingerprint_hex(e.frames_fingerprint()).as_str()))
            .count()
    }

    /// The control rate every dataset was recorded at, where all record one and agree.
    pub fn control_hz(&self) -> Option<u32> {
        let first = self.datasets.first()?.fps?;
        self.datasets
            .iter()
            .all(|d| d.fps == Some(first))
            .then_some(first)
    }

    /// The tasks trained on, each once, in order of first appearance.
    pub fn tasks(&self) -> Vec<&str> {
        let mut tasks: Vec<&str> = Vec::new();
        for d in &self.datasets {
            if !tasks.contains(&d.task.as_str()) {
                tasks.push(&d.task);
            }
        }
        tasks
    }

    fn action_spaces(&self) -> Vec<ActionSpace> {
        let mut spaces = Vec::new();
        for d in &self.datasets {
            if !spaces.contains(&d.action_space) {
                spaces.push(d.action_space);
            }
        }
        spaces
    }

    /// Refuses to continue the run of `run` (trained on `self`) with `given`: the tasks and
    /// action spaces must be the same.
    pub fn check_same_kind(&self, given: &TrainingData, run: &Path) -> Result<()> {
        let (mut tasks, mut given_tasks) = (self.tasks(), given.tasks());
        tasks.sort_unstable();
        given_tasks.sort_unstable();
        let (spaces, given_spaces) = (self.action_spaces(), given.action_spaces());
        let same_spaces =
            spaces.len() == given_spaces.len() && spaces.iter().all(|s| given_spaces.contains(s));
        if tasks == given_tasks && same_spaces {
            return Ok(());
        }
        Err(LearnError::ResumeData {
            run: run.to_path_buf(),
            reason: format!(
                "it was trained on tasks {tasks:?} with action spaces {spaces:?}, the data given \
                 has tasks {given_tasks:?} with {given_spaces:?}"
            ),
        })
    }
}
