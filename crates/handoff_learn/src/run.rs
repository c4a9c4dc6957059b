//! Run folders: what every training run writes, and how it is refused, overwritten or resumed.
//!
//! ```text
//! <run>/config.toml         the training config as resolved (steps override applied)
//! <run>/model.toml          the resolved network, action space, mask and normalization
//! <run>/preprocessing.json  the mask and normalization, for other languages
//! <run>/model.safetensors   final weights, PyTorch names and layouts (Linear weights [out, in])
//! <run>/metrics.csv         step,train_loss,val_loss,samples_per_s
//! <run>/loss.png            training (red) and validation (blue) loss
//! <run>/checkpoint/         model.bpk, optimizer.bpk, state.json (step + RNG state)
//! <run>/summary.json        the RunSummary
//! ```
use crate::data::Splits;
use crate::error::{LearnError, Result};
use crate::nets::bc::BcPolicyConfig;
use crate::nets::idm::InverseModelConfig;
use burn::module::Module;
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use handoff_core::ActionSpace;
use handoff_vision::MaskSpec;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How to treat the run folder and how long to train.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// Replace an existing run folder.
    pub overwrite: bool,
    /// Continue an existing run from its checkpoint (the config must match, except `steps`);
    /// a folder without a checkpoint is started over.
    pub resume: bool,
    /// Train for this many steps instead of the config's `train.steps`.
    pub steps_override: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
}

/// What a finished run reports (also written to `summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Steps trained in total (including those before a resume).
    pub steps: usize,
    /// Mean training loss over the last metrics window.
    pub final_train_loss: f32,
    /// Validation loss at the end (none without held-out episodes).
    pub final_val_loss: Option<f32>,
    /// Training samples available.
    pub train_samples: usize,
    /// Validation samples available.
    pub val_samples: usize,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
    /// Training throughput of the last metrics window.
    pub samples_per_s: f32,
}

impl RunSummary {
    pub(crate) fn from_metrics<S>(
        run_dir: &Path,
        metrics: &MetricsLog,
        splits: &Splits<S>,
        val: Option<f32>,
        seconds: f64,
    ) -> Result<Self> {
        let rows = metrics.rows()?;
        let last = rows.last();
        Ok(RunSummary {
            run_dir: run_dir.to_path_buf(),
            steps: last.map_or(0, |r| r.step),
            final_train_loss: last.map_or(f32::NAN, |r| r.train_loss),
            final_val_loss: val,
            train_samples: splits.train.len(),
            val_samples: splits.val.len(),
            seconds,
            samples_per_s: last.map_or(0.0, |r| r.samples_per_s),
        })
    }
}

/// Which network a run folder holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// An inverse dynamics model.
    InverseModel,
    /// A BC policy.
    BcPolicy,
}

/// Pixel normalization: `byte * scale + offset` (handoff: `x / 255 - 0.5`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Multiplier of the byte value.
    pub scale: f32,
    /// Added after scaling.
    pub offset: f32,
}

impl Normalization {
    /// The normalization `handoff_vision` applies: `x / 255 - 0.5`, i.e. [-0.5, 0.5].
    pub fn handoff() -> Self {
        Normalization {
            scale: 1.0 / 255.0,
            offset: -0.5,
        }
    }
}

/// `model.toml`: everything needed to rebuild and feed the network of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// Which network.
    pub kind: ModelKind,
    /// The action space of the training data.
    pub action_space: ActionSpace,
    /// The mask applied to every image (training, labeling, evaluation, serving).
    pub mask: MaskSpec,
    /// The pixel normalization.
    pub normalization: Normalization,
    /// The inverse model (when `kind = "inverse_model"`).
    pub inverse_model: Option<InverseModelConfig>,
    /// The policy (when `kind = "bc_policy"`).
    pub policy: Option<BcPolicyConfig>,
}

impl ModelCard {
    /// Reads `run_dir/model.toml` and checks that it holds a `kind` model with handoff's normalization.
    pub fn read(run_dir: &Path, kind: ModelKind) -> Result<Self> {
        let path = run_dir.join("model.toml");
        if !path.exists() {
            return Err(LearnError::MissingRunFile {
                run: run_dir.to_path_buf(),
                file: "model.toml".into(),
            });
        }
        let card: ModelCard = crate::config::read_toml(&path)?;
        if card.kind != kind {
            let name = |k: ModelKind| format!("{k:?}");
            return Err(LearnError::WrongModelKind {
                run: run_dir.to_path_buf(),
                expected: name(kind),
                found: name(card.kind),
            });
        }
        if card.normalization != Normalization::handoff() {
            return Err(LearnError::config(
                "normalization",
                format!(
                    "{path:?} records {:?}, this build applies x/255 - 0.5",
                    card.normalization
                ),
            ));
        }
        card.mask.validated()?;
        Ok(card)
    }
}

/// Creates, replaces or reuses `dir` as `opts` says; returns whether a checkpoint will be resumed.
pub fn prepare_run_dir(dir: &Path, opts: &RunOptions) -> Result<bool> {
    if dir.exists() {
        if opts.resume && crate::train::checkpoint_dir(dir).exists() {
            return Ok(true);
        }
        if !(opts.overwrite || opts.resume) {
            return Err(LearnError::RunExists {
                path: dir.to_path_buf(),
            });
        }
        std::fs::remove_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    }
    std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
    Ok(false)
}

/// On resume, refuses a config that differs from the one the run started with (steps aside).
pub fn check_resumed_config<C>(
    dir: &Path,
    config: &C,
    steps_of: impl Fn(&mut C) -> &mut usize,
) -> Result<()>
where
    C: Serialize + DeserializeOwned + PartialEq + Clone,
{
    let mut stored: C = crate::config::read_toml(&dir.join("config.toml"))?;
    let mut given = config.clone();
    *steps_of(&mut stored) = 0;
    *steps_of(&mut given) = 0;
    match stored == given {
        true => Ok(()),
        false => Err(LearnError::config(
            "config",
            format!(
                "differs from {:?} of the run being resumed",
                dir.join("config.toml")
            ),
        )),
    }
}

/// Writes `config.toml`, `model.toml` and `preprocessing.json`.
pub fn write_run_files<C: Serialize>(dir: &Path, config: &C, card: &ModelCard) -> Result<()> {
    crate::config::write_toml(config, &dir.join("config.toml"))?;
    crate::config::write_toml(card, &dir.join("model.toml"))?;
    let pre = serde_json::json!({
        "mask": { "top_fraction": card.mask.top_fraction, "rows_zeroed_of_100": card.mask.masked_rows(100) },
        "normalization": card.normalization,
        "order": "mask top rows -> (training only: random shift, edge replication) -> x * scale + offset, CHW",
    });
    write_json(&dir.join("preprocessing.json"), &pre)
}

/// A run about to be trained: its resolved file config and model card.
pub struct RunPlan<'a, C> {
    /// The file config as resolved (steps override applied), written to `config.toml`.
    pub config: &'a C,
    /// Its optimization part.
    pub train: &'a crate::config::TrainConfig,
    /// The network, mask and normalization, written to `model.toml`.
    pub card: ModelCard,
    /// Where `steps` lives in `C` (ignored when comparing configs on resume).
    pub steps_of: fn(&mut C) -> &mut usize,
}

/// Prepares `out_dir`, trains with the one loop, writes the weights and `summary.json`.
pub fn execute<T, C>(
    plan: RunPlan<'_, C>,
    task: &T,
    init: impl FnOnce(&burn::prelude::Device) -> T::Model,
    splits: &Splits<T::Sample>,
    out_dir: &Path,
    opts: &RunOptions,
) -> Result<RunSummary>
where
    T: crate::train::TrainTask,
    C: Serialize + DeserializeOwned + PartialEq + Clone,
{
    let resuming = prepare_run_dir(out_dir, opts)?;
    match resuming {
        true => check_resumed_config(out_dir, plan.config, plan.steps_of)?,
        false => write_run_files(out_dir, plan.config, &plan.card)?,
    }
    crate::config::write_toml(plan.config, &out_dir.join("config.toml"))?;
    let device = crate::training_device();
    let model = crate::nets::seeded_init(init(&device), plan.train.seed);
    let settings = crate::train::LoopSettings {
        run_dir: out_dir,
        resume: resuming,
        progress: opts.progress,
        device,
    };
    let (model, summary) = crate::train::train(task, model, splits, plan.train, &settings)?;
    save_weights(&model.valid(), &out_dir.join("model.safetensors"))?;
    write_json(&out_dir.join("summary.json"), &summary)?;
    Ok(summary)
}

/// Writes the final weights with PyTorch names and layouts.
pub fn save_weights<M: Module>(model: &M, path: &Path) -> Result<()> {
    let mut store = SafetensorsStore::from_file(path)
        .with_to_adapter(BurnToPyTorchAdapter)
        .overwrite(true);
    model
        .save_into(&mut store)
        .map_err(|e| LearnError::weights(path, e))
}

/// Loads weights written by [`save_weights`] into `model` (every tensor must be present).
pub fn load_weights<M: Module>(mut model: M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(LearnError::weights(path, "file not found"));
    }
    let mut store = SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter);
    let result = model
        .load_from(&mut store)
        .map_err(|e| LearnError::weights(path, e))?;
    match result.missing.is_empty() && result.errors.is_empty() {
        true => Ok(model),
        false => Err(LearnError::weights(
            path,
            format!("missing {:?}, errors {:?}", result.missing, result.errors),
        )),
    }
}

/// Writes pretty JSON.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| LearnError::Json {
        path: path.to_path_buf(),
        source: e,
    })?;
    std::fs::write(path, text).map_err(|e| LearnError::io(path, e))
}

/// Reads JSON.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| LearnError::Json {
        path: path.to_path_buf(),
        source: e,
    })
}

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    /// Optimizer steps done.
    pub step: usize,
    /// Mean training loss since the previous row.
    pub train_loss: f32,
    /// Validation loss (empty in the file when there is no validation split).
    pub val_loss: Option<f32>,
    /// Training throughput since the previous row.
    pub samples_per_s: f32,
}

/// `metrics.csv`, appended row by row.
pub struct MetricsLog {
    path: PathBuf,
}

const METRICS_HEADER: &str = "step,train_loss,val_loss,samples_per_s";

impl MetricsLog {
    /// Opens `run_dir/metrics.csv`, keeping only rows up to `resume_step` (0: a fresh file).
    pub fn open(run_dir: &Path, resume_step: usize) -> Result<Self> {
        let log = MetricsLog {
            path: run_dir.join("metrics.csv"),
        };
        let kept: Vec<MetricsRow> = match resume_step {
            0 => Vec::new(),
            s => log.rows()?.into_iter().filter(|r| r.step <= s).collect(),
        };
        let mut text = format!("{METRICS_HEADER}\n");
        kept.iter().for_each(|r| text.push_str(&r.to_line()));
        std::fs::write(&log.path, text).map_err(|e| LearnError::io(&log.path, e))?;
        Ok(log)
    }

    /// The metrics file of a finished run, read as it is.
    pub fn open_existing(run_dir: &Path) -> Self {
        MetricsLog {
            path: run_dir.join("metrics.csv"),
        }
    }

    /// Appends one row.
    pub fn append(&self, row: &MetricsRow) -> Result<()> {
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| LearnError::io(&self.path, e))?;
        file.write_all(row.to_line().as_bytes())
            .map_err(|e| LearnError::io(&self.path, e))
    }

    /// All rows in the file (a missing file has none).
    pub fn rows(&self) -> Result<Vec<MetricsRow>> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(LearnError::io(&self.path, e)),
        };
        text.lines()
            .skip(1)
            .filter(|l| !l.is_empty())
            .map(|l| self.parse_line(l))
            .collect()
    }

    fn parse_line(&self, line: &str) -> Result<MetricsRow> {
        let bad = || {
            LearnError::config(
                "metrics.csv",
                format!("{:?}: unreadable row `{line}`", self.path),
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 4 {
            return Err(bad());
        }
        let val_loss = match f[2] {
            "" => None,
            v => Some(v.parse().map_err(|_| bad())?),
        };
        Ok(MetricsRow {
            step: f[0].parse().map_err(|_| bad())?,
            train_loss: f[1].parse().map_err(|_| bad())?,
            val_loss,
            samples_per_s: f[3].parse().map_err(|_| bad())?,
        })
    }
}

impl MetricsRow {
    fn to_line(self) -> String {
        let val = self.val_loss.map_or(String::new(), |v| v.to_string());
        format!(
            "{},{},{},{}\n",
            self.step, self.train_loss, val, self.samples_per_s
        )
    }
}
