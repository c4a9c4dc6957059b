//! The on-disk dataset format: LeRobot v3.0 with image features.
//!
//! ```text
//! root/
//!   meta/info.json                          codebase_version "v3.0", fps, features, `handoff` metadata
//!   meta/stats.json                         min/max/mean/std/count per feature
//!   meta/tasks.parquet                      task string -> task_index (pandas index, as LeRobot writes it)
//!   meta/episodes/chunk-000/file-000.parquet one row per episode: length, from/to index, data file
//!   data/chunk-000/file-000.parquet         one row per frame: wrist PNG, state, action, indices
//! ```
//!
//! Every action component lies in [-1, 1]; the gripper of robot `action`s and of every
//! [`TRUE_ACTION_KEY`] is exactly -1 or +1 (commanded), while labeled human video may hold any
//! gripper value in [-1, 1] (predicted). Each frame's `timestamp` is `frame_index / fps`.
//! Reading checks all of this and names the file, episode, frame and field of what is wrong.
//!
//! Human videos have no `action` column. Simulated human demos keep the simulator's true action
//! under [`TRUE_ACTION_KEY`], which training never reads: it exists to measure label quality.
//! Writes go to a temporary sibling folder that is renamed into place, so a failed or
//! interrupted write never destroys what is already on disk; the folder carries the
//! [`OutputKind::Dataset`](crate::output::OutputKind) marker and is written under an
//! [`OutputLock`](crate::output::OutputLock) (see [`Dataset::write_with_inputs`]).
mod columns;
mod info;
mod read;
mod write;

use crate::data::{
    ActionSpace, CameraInfo, Embodiment, Episode, EpisodeKind, GRIPPER_CLOSE, GRIPPER_OPEN,
};
use serde::{Deserialize, Serialize};

/// LeRobot codebase version written and accepted.
pub const FORMAT_VERSION: &str = "v3.0";
/// Feature key of the wrist image.
pub const IMAGE_KEY: &str = "observation.images.wrist";
/// Feature key of the grasp state.
pub const STATE_KEY: &str = "observation.state";
/// Feature key of the action.
pub const ACTION_KEY: &str = "action";
/// Feature key of the ground-truth action of simulated human demos (never read by training).
pub const TRUE_ACTION_KEY: &str = "ground_truth.action";

/// How to treat an existing output folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteMode {
    /// Refuse when the folder exists.
    CreateNew,
    /// Replace the folder, if it is a dataset handoff wrote (the old one is removed only after
    /// the new one is complete).
    Overwrite,
}

/// Checks the values of one action read from or written to the column `key`.
///
/// Every component lies in [-1, 1] (finite). The gripper of a commanded action, the `action`
/// of robot data and every [`TRUE_ACTION_KEY`], is exactly -1 (close) or +1 (open); the
/// `action` of human video was predicted by the inverse model, and its gripper may be any value
/// in [-1, 1] (the sign decides).
pub(crate) fn check_action_values(
    info: &DatasetInfo,
    key: &str,
    action: &crate::data::Action,
) -> std::result::Result<(), String> {
    let names = info.action_space.names();
    for (value, name) in action.to_vec().into_iter().zip(names) {
        if !value.is_finite() {
            return Err(format!(
                "component `{name}` is {value}, not a finite number"
            ));
        }
        if !(-1.0..=1.0).contains(&value) {
            return Err(format!("component `{name}` is {value}, outside [-1, 1]"));
        }
    }
    let commanded = key == TRUE_ACTION_KEY || info.embodiment == Embodiment::Robot;
    if commanded && action.gripper != GRIPPER_CLOSE && action.gripper != GRIPPER_OPEN {
        return Err(format!(
            "gripper is {}, but a commanded gripper is {GRIPPER_CLOSE} (close) or {GRIPPER_OPEN} (open)",
            action.gripper
        ));
    }
    Ok(())
}

/// handoff's metadata of a dataset (stored under the `handoff` key of `meta/info.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    /// Control rate in Hz.
    pub fps: u32,
    /// Action space.
    pub action_space: ActionSpace,
    /// Who recorded it.
    pub embodiment: Embodiment,
    /// Play or demos.
    pub kind: EpisodeKind,
    /// Task name.
    pub task: String,
    /// Variants the episodes come from.
    pub variants: Vec<String>,
    /// The camera.
    pub camera: CameraInfo,
    /// Where imported episodes came from (absent for simulator data).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
    /// Simulated human demos: how far the simulated person's style was from the robot expert's
    /// (0 to 1), where it was not the default full gap; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub style_gap: Option<f32>,
    /// Simulated demos of which a share begins only once a subtask is done (the human videos
    /// of "the portions of the task that follow the grasp"); absent: every episode whole.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after_subtask: Option<AfterSubtaskInfo>,
}

/// Which subtask a share of a dataset's demos begins after, and how large the share is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AfterSubtaskInfo {
    /// The subtask's name in the task (`grasp`).
    pub subtask: String,
    /// The fraction of episodes that begin after it, within [0, 1].
    pub fraction: f32,
}

/// Where an imported dataset's episodes came from: the recordings it was converted from, so a
/// person can trace every episode back to a file and a time range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The command that converted it (`handoff import video`, ...).
    pub importer: String,
    /// One entry per episode, in episode order.
    pub episodes: Vec<EpisodeSource>,
}

/// The recording one imported episode was cut from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSource {
    /// The source file or folder, as given on the command line.
    pub file: String,
    /// The episode, demo or stream inside it, where the file holds several.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
    /// Start of the episode in the source, in seconds of the source's own clock.
    pub start_s: f64,
    /// End of the episode in the source (exclusive), in seconds.
    pub end_s: f64,
    /// The source's frame rate in frames per second (its average where it varies).
    pub source_fps: f64,
}

/// A whole dataset in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// Metadata.
    pub info: DatasetInfo,
    /// Episodes, in index order.
    pub episodes: Vec<Episode>,
}

impl Dataset {
    /// Total number of frames.
    pub fn num_frames(&self) -> usize {
        self.episodes.iter().map(Episode::len).sum()
    }

    /// Whether every step carries an action (robot data or labeled human data).
    pub fn has_actions(&self) -> bool {
        self.all_steps(|s| s.action.is_some())
    }

    /// Whether every step carries a ground-truth action (simulated human demos).
    pub fn has_true_actions(&self) -> bool {
        self.all_steps(|s| s.true_action.is_some())
    }

    fn all_steps(&self, f: impl Fn(&crate::data::Step) -> bool) -> bool {
        self.num_frames() > 0 && self.episodes.iter().flat_map(|e| &e.steps).all(f)
    }

    /// Reads and validates the dataset at `root`.
    pub fn read(root: &std::path::Path) -> crate::Result<Dataset> {
        read::read_dataset(root)
    }

    /// Writes the dataset to `root` atomically (temporary folder, then rename), with its
    /// [`OutputKind::Dataset`](crate::output::OutputKind) marker; see
    /// [`Dataset::write_with_inputs`].
    pub fn write(&self, root: &std::path::Path, mode: WriteMode) -> crate::Result<()> {
        self.write_with_inputs(root, mode, &[])
    }

    /// The checks [`Dataset::write_with_inputs`] makes on `root` before writing, for a command
    /// to fail before a long computation; the write repeats them under the output lock.
    pub fn check_target(
        root: &std::path::Path,
        mode: WriteMode,
        inputs: &[&std::path::Path],
    ) -> crate::Result<()> {
        write::check_target(root, mode, inputs)
    }

    /// Writes the dataset to `root` atomically, refusing a `root` that is, holds or lies inside
    /// one of `inputs` (the command's own input files and folders).
    ///
    /// The write holds `root`'s [`OutputLock`](crate::output::OutputLock) throughout, so a
    /// concurrent writer of the same folder fails with [`CoreError::BeingWritten`] (or, once
    /// this write is done, [`CoreError::Exists`]). Temporaries left beside `root` by killed
    /// writers are removed first. [`WriteMode::Overwrite`] replaces only a dataset handoff
    /// wrote: one with the dataset marker, or, from versions before markers, one whose
    /// `meta/info.json` holds the `handoff` metadata key.
    ///
    /// [`CoreError::BeingWritten`]: crate::CoreError::BeingWritten
    /// [`CoreError::Exists`]: crate::CoreError::Exists
    pub fn write_with_inputs(
        &self,
        root: &std::path::Path,
        mode: WriteMode,
        inputs: &[&std::path::Path],
    ) -> crate::Result<()> {
        write::write_dataset(self, root, mode, inputs)
    }
}

#[cfg(test)]
pub(crate) mod test_data;

#[cfg(test)]
mod tests;
