//! The layout of a run folder: the one place that names its files and decides whether a run can
//! be resumed.
//!
//! ```text
//! <run>/handoff_output.json  marker: this folder is a handoff training run
//! <run>/config.toml          the training config as resolved (steps override applied)
//! <run>/model.toml           the resolved network, action space, mask and normalization
//! <run>/preprocessing.json   the mask, normalization and their order, for other languages
//! <run>/training_data.json   what the run was trained on (path, task, action space, episodes)
//! <run>/model.safetensors    final weights, PyTorch names and layouts (Linear weights [out, in])
//! <run>/metrics.csv          step,train_loss,val_loss,samples_per_s
//! <run>/loss.png             training (red) and validation (blue) loss
//! <run>/checkpoint/          model.bpk, optimizer.bpk, state.json (step + RNG state)
//! <run>/summary.json         the RunSummary
//! ```
//!
//! Other crates ask a [`RunDir`] for these paths and for its [`RunState`]; none spells them.
//!
//! ```
//! use handoff_learn::run_dir::{RunDir, RunState};
//! let tmp = tempfile::tempdir().unwrap();
//! let run = RunDir::new(tmp.path().join("run"));
//! assert_eq!(run.state(), RunState::Fresh);
//! assert!(run.weights().ends_with("model.safetensors"));
//! ```
use crate::error::{LearnError, Result};
use handoff_core::output::{
    check_not_input, check_replaceable, OnExisting, OutputKind, OutputLock,
};
use std::path::{Path, PathBuf};

const CONFIG: &str = "config.toml";
const MODEL_CARD: &str = "model.toml";
const PREPROCESSING: &str = "preprocessing.json";
const TRAINING_DATA: &str = "training_data.json";
const WEIGHTS: &str = "model.safetensors";
const METRICS: &str = "metrics.csv";
const LOSS_PLOT: &str = "loss.png";
const CHECKPOINT: &str = "checkpoint";
const CHECKPOINT_STAGING: &str = "checkpoint.tmp";
const CHECKPOINT_RETIRED: &str = "checkpoint.old";
const SUMMARY: &str = "summary.json";
const CHECKPOINT_STATE: &str = "state.json";
const CHECKPOINT_MODEL: &str = "model.bpk";
const CHECKPOINT_OPTIMIZER: &str = "optimizer.bpk";

/// A training run folder (it need not exist yet).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

/// How far a run folder got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Nothing to continue: the folder is missing or holds no checkpoint and no finished run.
    Fresh,
    /// A checkpoint is there but the run did not finish (no final weights or no summary).
    Resumable,
    /// The final weights and the summary are there.
    Finished,
}

/// The files of one checkpoint folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CheckpointDir {
    dir: PathBuf,
}

impl CheckpointDir {
    /// The folder itself.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `state.json`: optimizer step, RNG state and the open metrics window.
    pub fn state(&self) -> PathBuf {
        self.dir.join(CHECKPOINT_STATE)
    }

    /// `model.bpk`: the weights in burn's format.
    pub fn model(&self) -> PathBuf {
        self.dir.join(CHECKPOINT_MODEL)
    }

    /// `optimizer.bpk`: Adam's state.
    pub fn optimizer(&self) -> PathBuf {
        self.dir.join(CHECKPOINT_OPTIMIZER)
    }
}

/// A run folder claimed for writing: it exists, carries the run marker, and no other process
/// writes it until this is dropped.
#[derive(Debug)]
pub struct ClaimedRun {
    /// What the folder holds now ([`RunState::Fresh`]: empty apart from the marker).
    pub state: RunState,
    _lock: OutputLock,
}

impl RunDir {
    /// The files of a finished run that later stages read (relative to the run folder): the
    /// weights, the model card, the metrics and the loss plot.
    pub const FINISHED_OUTPUTS: &'static [&'static str] =
        &[WEIGHTS, MODEL_CARD, METRICS, LOSS_PLOT];

    /// The run folder at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`: the resolved training config.
    pub fn config(&self) -> PathBuf {
        self.root.join(CONFIG)
    }

    /// `model.toml`: the network, action space, mask and normalization.
    pub fn model_card(&self) -> PathBuf {
        self.root.join(MODEL_CARD)
    }

    /// `preprocessing.json`: the preprocessing record, for readers in other languages.
    pub fn preprocessing(&self) -> PathBuf {
        self.root.join(PREPROCESSING)
    }

    /// `training_data.json`: the datasets the run was trained on.
    pub fn training_data(&self) -> PathBuf {
        self.root.join(TRAINING_DATA)
    }

    /// `model.safetensors`: the final weights.
    pub fn weights(&self) -> PathBuf {
        self.root.join(WEIGHTS)
    }

    /// `metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.root.join(METRICS)
    }

    /// `loss.png`.
    pub fn loss_plot(&self) -> PathBuf {
        self.root.join(LOSS_PLOT)
    }

    /// `summary.json`.
    pub fn summary(&self) -> PathBuf {
        self.root.join(SUMMARY)
    }

    /// The marker file that says this folder is a handoff run.
    pub fn marker(&self) -> PathBuf {
        self.root.join(handoff_core::output::MARKER_FILE)
    }

    /// `checkpoint/`: the last complete checkpoint.
    pub fn checkpoint(&self) -> CheckpointDir {
        CheckpointDir {
            dir: self.root.join(CHECKPOINT),
        }
    }

    /// `checkpoint.tmp/`: a checkpoint being written, swapped in when complete.
    pub(crate) fn checkpoint_staging(&self) -> CheckpointDir {
        CheckpointDir {
            dir: self.root.join(CHECKPOINT_STAGING),
        }
    }

    /// `checkpoint.old/`: the previous checkpoint while the new one is swapped in.
    pub(crate) fn checkpoint_retired(&self) -> PathBuf {
        self.root.join(CHECKPOINT_RETIRED)
    }

    /// How far the run got: the only place that decides whether a run can be resumed.
    pub fn state(&self) -> RunState {
        if self.weights().is_file() && self.summary().is_file() {
            RunState::Finished
        } else if self.checkpoint().state().is_file() {
            RunState::Resumable
        } else {
            RunState::Fresh
        }
    }

    /// Claims the folder for a training run, as `on_existing` says, refusing any path that is,
    /// contains or lies inside one of `inputs`:
    /// - missing: created and marked ([`RunState::Fresh`]);
    /// - [`OnExisting::Refuse`]: an existing folder is an error;
    /// - [`OnExisting::Overwrite`]: a folder handoff marked as a run is emptied and marked again;
    /// - [`OnExisting::Resume`]: a marked run with a checkpoint is kept as it is (its state
    ///   says whether it is finished); one without is started over.
    ///
    /// Nothing is written or removed before every check passed.
    pub fn claim(&self, on_existing: OnExisting, inputs: &[&Path]) -> Result<ClaimedRun> {
        check_not_input(&self.root, inputs)?;
        let lock = OutputLock::acquire(&self.root)?;
        let claimed = |state| ClaimedRun { state, _lock: lock };
        if !self.root.exists() {
            self.create()?;
            return Ok(claimed(RunState::Fresh));
        }
        if on_existing == OnExisting::Refuse {
            return Err(LearnError::RunExists {
                path: self.root.clone(),
            });
        }
        check_replaceable(&self.root, OutputKind::Run, inputs)?;
        match (on_existing, self.state()) {
            (OnExisting::Resume, RunState::Resumable) => Ok(claimed(RunState::Resumable)),
            (OnExisting::Resume, RunState::Finished) => Ok(claimed(RunState::Finished)),
            _ => {
                std::fs::remove_dir_all(&self.root).map_err(|e| LearnError::io(&self.root, e))?;
                self.create()?;
                Ok(claimed(RunState::Fresh))
            }
        }
    }

    fn create(&self) -> Result<()> {
        std::fs::create_dir_all(&self.root).map_err(|e| LearnError::io(&self.root, e))?;
        OutputKind::Run.mark(&self.root)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_follows_the_files() {
        let tmp = tempfile::tempdir().unwrap();
        let run = RunDir::new(tmp.path().join("r"));
        assert_eq!(run.state(), RunState::Fresh);
        std::fs::create_dir_all(run.checkpoint().dir()).unwrap();
        assert_eq!(run.state(), RunState::Fresh);
        std::fs::write(run.checkpoint().state(), "{}").unwrap();
        assert_eq!(run.state(), RunState::Resumable);
        std::fs::write(run.weights(), "").unwrap();
        assert_eq!(run.state(), RunState::Resumable);
        std::fs::write(run.summary(), "{}").unwrap();
        assert_eq!(run.state(), RunState::Finished);
    }

    #[test]
    fn claim_refuses_unmarked_folders_and_inputs_and_keeps_resumable_runs() {
        let tmp = tempfile::tempdir().unwrap();
        let run = RunDir::new(tmp.path().join("r"));
        let claimed = run.claim(OnExisting::Refuse, &[]).unwrap();
        assert_eq!(claimed.state, RunState::Fresh);
        assert!(run.marker().is_file());
        assert!(run.claim(OnExisting::Refuse, &[]).is_err(), "locked");
        drop(claimed);
        let err = run.claim(OnExisting::Refuse, &[]).unwrap_err();
        assert!(matches!(err, LearnError::RunExists { .. }), "{err}");
        std::fs::create_dir_all(run.checkpoint().dir()).unwrap();
        std::fs::write(run.checkpoint().state(), "{}").unwrap();
        let claimed = run.claim(OnExisting::Resume, &[]).unwrap();
        assert_eq!(claimed.state, RunState::Resumable);
        assert!(run.checkpoint().state().is_file());
        drop(claimed);
        let err = run.claim(OnExisting::Overwrite, &[run.root()]).unwrap_err();
        assert!(err.to_string().contains("input"), "{err}");
        assert!(run.checkpoint().state().is_file());
        let plain = RunDir::new(tmp.path().join("plain"));
        std::fs::create_dir_all(plain.root()).unwrap();
        let err = plain.claim(OnExisting::Overwrite, &[]).unwrap_err();
        assert!(err.to_string().contains("handoff_output.json"), "{err}");
    }
}
