//! The experiment folder: the one place its paths are spelled.
//!
//! ```text
//! <out>/handoff_output.json                            marker: an experiment folder
//! <out>/data/<task>/{robot_demos,human_demos,play}/   collected datasets (LeRobot v3.0)
//! <out>/data/<task>/robot_all_variants/                diagnostic robot demos in every variant
//! <out>/data/<task>/robot_demos_split/{train,held_out}/ recordings: imported robot demos, split
//! <out>/idm/<task>/{masked,unmasked}/                  inverse-model run folders
//! <out>/labeled/<task>/{masked,unmasked}/              labeled human data (dataset/) + label report
//! <out>/labeled/<task>/true_labels/dataset/            human data with the simulator's true labels
//! <out>/checked/<task>/{masked,unmasked}/              the inverse model against the robot demos' actions
//! <out>/cyclegan/<task>/                               CycleGAN run folder (the cyclegan method)
//! <out>/translated/<task>/{dataset/,translations.png}  human demos translated into robot frames
//! <out>/labeled/<task>/cyclegan/                       the translations labeled (dataset/) + label report
//! <out>/bc/<task>/<method>/                            BC run folders
//! <out>/bc/<task>/<method>/eval/                       rollouts.json and rollout GIFs (recordings: offline.json)
//! <out>/rollouts.json                                  every rollout of the experiment
//! <out>/report.{md,html,json}, bar_plot.svg            the report
//! ```
use crate::error::{ExperimentError, Result};
use crate::method::{Images, Method};
use crate::spec::DataKind;
use handoff_core::output::{OutputKind, OutputLock, MARKER_FILE};
use std::path::{Path, PathBuf};

/// Entries of an experiment folder written before folders carried a marker file.
const LAYOUT_ENTRIES: [&str; 12] = [
    "data",
    "idm",
    "labeled",
    "cyclegan",
    "translated",
    "bc",
    "rollouts.json",
    "report.md",
    "report.html",
    "report.json",
    "bar_plot.svg",
    MARKER_FILE,
];

/// An experiment folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExperimentDir {
    root: PathBuf,
}

impl ExperimentDir {
    /// The experiment folder at `root`.
    pub fn new(root: &Path) -> Self {
        ExperimentDir { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Claims the folder for this run: takes its [`OutputLock`], refuses a folder that is not an
    /// experiment's, and marks it as [`OutputKind::Experiment`]. An unmarked folder is accepted
    /// only when it is empty or holds nothing but the entries an experiment writes.
    pub fn claim(&self) -> Result<OutputLock> {
        let lock = OutputLock::acquire(&self.root)?;
        if self.root.exists() && OutputKind::of(&self.root)?.is_none() {
            self.check_unmarked()?;
        } else {
            handoff_core::output::check_replaceable(&self.root, OutputKind::Experiment, &[])?;
        }
        std::fs::create_dir_all(&self.root).map_err(|source| ExperimentError::Io {
            path: self.root.clone(),
            source,
        })?;
        OutputKind::Experiment.mark(&self.root)?;
        Ok(lock)
    }

    fn check_unmarked(&self) -> Result<()> {
        let io = |source| ExperimentError::Io {
            path: self.root.clone(),
            source,
        };
        for entry in std::fs::read_dir(&self.root).map_err(io)? {
            let name = entry.map_err(io)?.file_name().to_string_lossy().to_string();
            let hidden = name.starts_with('.');
            if !hidden && !LAYOUT_ENTRIES.contains(&name.as_str()) {
                return Err(ExperimentError::NotExperiment {
                    path: self.root.clone(),
                    entry: name,
                });
            }
        }
        Ok(())
    }

    /// A collected dataset.
    pub fn data(&self, task: &str, data: DataKind) -> PathBuf {
        self.root.join("data").join(task).join(data.name())
    }

    /// The imported robot demos of a recordings experiment, split into `train/` and
    /// `held_out/` (the offline evaluation's episodes).
    pub fn robot_split(&self, task: &str) -> PathBuf {
        self.root.join("data").join(task).join("robot_demos_split")
    }

    /// An inverse-model run folder.
    pub fn idm(&self, task: &str, images: Images) -> PathBuf {
        self.root.join("idm").join(task).join(images.name())
    }

    /// The labeling stage's folder (label report and traces).
    pub fn labels(&self, task: &str, images: Images) -> PathBuf {
        self.root.join("labeled").join(task).join(images.name())
    }

    /// The labeled human dataset inside [`ExperimentDir::labels`].
    pub fn labeled_dataset(&self, task: &str, images: Images) -> PathBuf {
        self.labels(task, images).join("dataset")
    }

    /// The folder of the stage that checks an inverse model against the robot demos' recorded
    /// actions (label report and traces).
    pub fn idm_check(&self, task: &str, images: Images) -> PathBuf {
        self.root.join("checked").join(task).join(images.name())
    }

    /// The folder of the stage that labels the human demos with their true actions.
    pub fn true_labels(&self, task: &str) -> PathBuf {
        self.root.join("labeled").join(task).join("true_labels")
    }

    /// The human dataset with true labels inside [`ExperimentDir::true_labels`].
    pub fn true_labeled_dataset(&self, task: &str) -> PathBuf {
        self.true_labels(task).join("dataset")
    }

    /// The CycleGAN run folder of a task.
    pub fn cyclegan(&self, task: &str) -> PathBuf {
        self.root.join("cyclegan").join(task)
    }

    /// The translation stage's folder (the contact sheet).
    pub fn translated(&self, task: &str) -> PathBuf {
        self.root.join("translated").join(task)
    }

    /// The translated human dataset inside [`ExperimentDir::translated`].
    pub fn translated_dataset(&self, task: &str) -> PathBuf {
        self.translated(task).join("dataset")
    }

    /// The contact sheet (human | translated | masked) inside [`ExperimentDir::translated`].
    pub fn translation_sheet(&self, task: &str) -> PathBuf {
        self.translated(task).join("translations.png")
    }

    /// The folder of the stage that labels the translations (label report and traces).
    pub fn translated_labels(&self, task: &str) -> PathBuf {
        self.root.join("labeled").join(task).join("cyclegan")
    }

    /// The labeled translations inside [`ExperimentDir::translated_labels`].
    pub fn translated_labeled_dataset(&self, task: &str) -> PathBuf {
        self.translated_labels(task).join("dataset")
    }

    /// A BC run folder.
    pub fn bc(&self, task: &str, method: Method) -> PathBuf {
        self.root.join("bc").join(task).join(method.key())
    }

    /// The evaluation folder of a BC run.
    pub fn eval(&self, task: &str, method: Method) -> PathBuf {
        self.bc(task, method).join("eval")
    }

    /// A file of the folder's root (`report.md`, `rollouts.json`, ...).
    pub fn file(&self, name: &str) -> PathBuf {
        debug_assert!(LAYOUT_ENTRIES.contains(&name), "{name}");
        self.root.join(name)
    }

    /// `path` relative to the folder (as the report and rollout records name files).
    pub fn rel(&self, path: &Path) -> String {
        path.strip_prefix(&self.root)
            .unwrap_or(path)
            .to_string_lossy()
            .to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_claimed_only_when_it_is_an_experiments() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = ExperimentDir::new(&tmp.path().join("exp"));
        let lock = dir.claim().unwrap();
        assert!(
            dir.claim().is_err(),
            "a second run is refused while the first holds it"
        );
        drop(lock);
        assert_eq!(
            OutputKind::of(dir.root()).unwrap(),
            Some(OutputKind::Experiment)
        );
        drop(dir.claim().unwrap());

        let old = ExperimentDir::new(&tmp.path().join("old"));
        std::fs::create_dir_all(old.root().join("data")).unwrap();
        std::fs::write(old.root().join("report.md"), "").unwrap();
        drop(old.claim().unwrap());

        let other = ExperimentDir::new(&tmp.path().join("home"));
        std::fs::create_dir_all(other.root()).unwrap();
        std::fs::write(other.root().join("notes.txt"), "mine").unwrap();
        let err = other.claim().unwrap_err().to_string();
        assert!(err.contains("notes.txt"), "{err}");
        let dataset = ExperimentDir::new(&tmp.path().join("ds"));
        std::fs::create_dir_all(dataset.root()).unwrap();
        OutputKind::Dataset.mark(dataset.root()).unwrap();
        assert!(dataset.claim().is_err());
    }
}
