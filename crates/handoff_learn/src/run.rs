//! Training runs: the checks made before anything is written, how a run folder is started,
//! replaced or resumed ([`RunDir::claim`]), and what a run reports. The folder's layout is
//! [`crate::run_dir`]'s.
use crate::config::{Memory, NetworkSizes, TrainConfig, TrainFileConfig};
use crate::data::{DataShape, SplitKind, Splits};
use crate::error::{LearnError, Result};
use crate::json::{read_json, write_json};
use crate::nets::bc::BcPolicyConfig;
use crate::nets::idm::InverseModelConfig;
use crate::preprocessing::{Normalization, Preprocessing};
use crate::run_dir::{RunDir, RunState};
use crate::train::{LoopReport, LoopSettings, TrainTask};
use crate::training_data::{check_distinct, InputDataset, TrainingData};
use crate::weights::save_weights;
use burn::module::Module;
use handoff_core::output::{check_not_input, OnExisting};
use handoff_core::{ActionSpace, Dataset};
use handoff_vision::MaskSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How to treat an existing run folder and how long to train.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    /// What to do when the run folder exists: refuse (default), replace a run folder, or
    /// continue its checkpoint (the config must match, except `steps`; a folder without a
    /// checkpoint is started over; a finished run with nothing left to train is left as it is).
    pub on_existing: OnExisting,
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
    /// Validation loss at the end (none without held-out samples).
    pub final_val_loss: Option<f32>,
    /// Training samples available.
    pub train_samples: usize,
    /// Validation samples available.
    pub val_samples: usize,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
    /// Training throughput of the last metrics window.
    pub samples_per_s: f32,
    /// Episodes that yield no sample (one frame, or no action), skipped.
    #[serde(default)]
    pub skipped_episodes: usize,
    /// How the validation samples were held out.
    #[serde(default)]
    pub split: SplitKind,
    /// What a person should know about this run's data (e.g. a split by sample).
    #[serde(default)]
    pub warnings: Vec<String>,
}

impl RunSummary {
    fn new<S>(run: &RunDir, report: LoopReport, splits: &Splits<S>) -> Self {
        RunSummary {
            run_dir: run.root().to_path_buf(),
            steps: report.steps,
            final_train_loss: report.final_train_loss,
            final_val_loss: report.final_val_loss,
            train_samples: splits.train.len(),
            val_samples: splits.val.len(),
            seconds: report.seconds,
            samples_per_s: report.samples_per_s,
            skipped_episodes: splits.skipped_episodes,
            split: splits.split,
            warnings: splits.warnings.clone(),
        }
    }
}

/// What a training call did.
#[derive(Clone, Debug, PartialEq)]
pub enum RunOutcome {
    /// The run was trained (from scratch or from its checkpoint).
    Trained(RunSummary),
    /// Asked to resume a run that had already finished: nothing was written; the summary is the
    /// one stored in the folder.
    AlreadyFinished(RunSummary),
}

impl RunOutcome {
    /// The run's summary.
    pub fn summary(&self) -> &RunSummary {
        match self {
            RunOutcome::Trained(s) | RunOutcome::AlreadyFinished(s) => s,
        }
    }

    /// The run's summary, by value.
    pub fn into_summary(self) -> RunSummary {
        match self {
            RunOutcome::Trained(s) | RunOutcome::AlreadyFinished(s) => s,
        }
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
    /// A CycleGAN (human-to-robot frame translation).
    CycleGan,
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
    /// The CycleGAN (when `kind = "cycle_gan"`; it takes the normalized frames times two, [-1, 1]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cyclegan: Option<crate::cyclegan::ResolvedCycleGan>,
}

impl ModelCard {
    /// Reads the `model.toml` of the run folder `run_dir` and checks that it holds a `kind`
    /// model with handoff's preprocessing.
    pub fn read(run_dir: &Path, kind: ModelKind) -> Result<Self> {
        let run = &RunDir::new(run_dir);
        let path = run.model_card();
        if !path.exists() {
            return Err(missing(run, "model.toml"));
        }
        let card: ModelCard = crate::config::read_toml(&path)?;
        if card.kind != kind {
            let name = |k: ModelKind| format!("{k:?}");
            return Err(LearnError::WrongModelKind {
                run: run.root().to_path_buf(),
                expected: name(kind),
                found: name(card.kind),
            });
        }
        card.preprocessing(&path)?;
        Ok(card)
    }

    /// The preprocessing this card records, checked against this build's (`path`: where the
    /// card was read from, for errors).
    pub fn preprocessing(&self, path: &Path) -> Result<Preprocessing> {
        Preprocessing {
            normalization: self.normalization,
            ..Preprocessing::handoff(self.mask)
        }
        .validated(&format!("{path:?}"))
    }
}

fn missing(run: &RunDir, file: &str) -> LearnError {
    LearnError::MissingRunFile {
        run: run.root().to_path_buf(),
        file: file.into(),
    }
}

/// The file config with the steps override applied, validated.
pub fn resolved_config<N: NetworkSizes>(
    config: &TrainFileConfig<N>,
    opts: &RunOptions,
) -> Result<TrainFileConfig<N>> {
    let mut config = config.clone();
    if let Some(steps) = opts.steps_override {
        config.train.steps = steps;
    }
    config.validate()?;
    Ok(config)
}

/// Refuses a dataset given twice and an output folder that is, holds or lies inside an input.
pub fn check_inputs(data: &[InputDataset], out_dir: &Path) -> Result<()> {
    check_distinct(data)?;
    check_not_input(out_dir, &input_paths(data))?;
    Ok(())
}

fn input_paths(data: &[InputDataset]) -> Vec<&Path> {
    data.iter().map(|d| d.path.as_path()).collect()
}

/// The datasets of `data`, borrowed.
pub fn datasets(data: &[InputDataset]) -> Vec<&Dataset> {
    data.iter().map(|d| &d.dataset).collect()
}

/// A run checked and ready to train: the resolved config, the samples split into training and
/// validation, the data's shape and the resolved network.
pub struct Prepared<N: NetworkSizes, S> {
    /// The file config with the steps override applied.
    pub config: TrainFileConfig<N>,
    /// Training and validation samples.
    pub splits: Splits<S>,
    /// Image size and action space of the data.
    pub shape: DataShape,
    /// The network resolved for that shape.
    pub network: N::Network,
}

/// Everything a training run checks before it writes anything: the config with the steps
/// override, inputs distinct and apart from `out_dir`, the samples (built by `samples`), the
/// network's layer sizes and the batch size against the data and memory.
pub fn prepare<'a, N: NetworkSizes, S>(
    config: &TrainFileConfig<N>,
    data: &'a [InputDataset],
    out_dir: &Path,
    opts: &RunOptions,
    samples: impl FnOnce(&[&'a Dataset], f32, u64) -> Result<(Splits<S>, DataShape)>,
) -> Result<Prepared<N, S>> {
    let config = resolved_config(config, opts)?;
    check_inputs(data, out_dir)?;
    let train = &config.train;
    let (splits, shape) = samples(&datasets(data), train.validation_fraction, train.seed)?;
    let network = config.resolve(shape.image_size, shape.action_space.dim())?;
    check_batch(&config.train, splits.train.len(), N::memory(&network))?;
    Ok(Prepared {
        config,
        splits,
        shape,
        network,
    })
}

/// What training is estimated to hold in memory at once above this many bytes is refused when
/// the machine's memory cannot be read.
const DEFAULT_MEMORY_BYTES: f64 = 64.0 * (1u64 << 30) as f64;

/// Refuses a batch larger than the training set, or one whose estimated training memory
/// (activations kept for the backward pass, twice over for their gradients, plus weights,
/// gradients and Adam's two moments) exceeds the machine's memory.
pub fn check_batch(train: &TrainConfig, train_samples: usize, memory: Memory) -> Result<()> {
    if train.batch_size > train_samples {
        return Err(LearnError::config(
            "train.batch_size",
            format!(
                "{} is more than the {train_samples} training samples",
                train.batch_size
            ),
        ));
    }
    let activations = 2.0 * train.batch_size as f64 * memory.activation_floats_per_sample as f64;
    let parameters = 4.0 * memory.parameters as f64;
    let bytes = 4.0 * (activations + parameters);
    let limit = memory_bytes().unwrap_or(DEFAULT_MEMORY_BYTES);
    if bytes > limit {
        return Err(LearnError::config(
            "train.batch_size",
            format!(
                "{} needs an estimated {:.1} GiB for training, more than the {:.1} GiB of memory",
                train.batch_size,
                bytes / (1u64 << 30) as f64,
                limit / (1u64 << 30) as f64
            ),
        ));
    }
    Ok(())
}

/// The machine's memory in bytes (`MemTotal` of `/proc/meminfo`), where it can be read.
fn memory_bytes() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// A run about to be trained.
pub struct RunPlan<'a, N> {
    /// The file config as resolved (steps override applied), written to `config.toml`.
    pub config: &'a TrainFileConfig<N>,
    /// The network, mask and normalization, written to `model.toml`.
    pub card: ModelCard,
    /// The datasets trained on, recorded in `training_data.json`.
    pub data: &'a [InputDataset],
}

/// Claims `out_dir`, trains with the one loop, writes the weights and `summary.json`. A resumed
/// run must have the same config (steps aside) and data of the same tasks and action spaces; a
/// finished one with no more steps to train is left untouched.
pub fn execute<T, N>(
    plan: RunPlan<'_, N>,
    task: &T,
    init: impl FnOnce(&burn::prelude::Device) -> T::Model,
    splits: &Splits<T::Sample>,
    out_dir: &Path,
    opts: &RunOptions,
) -> Result<RunOutcome>
where
    T: TrainTask,
    N: NetworkSizes,
{
    let run = RunDir::new(out_dir);
    let record = TrainingData::of(plan.data);
    let claim = run.claim(opts.on_existing, &input_paths(plan.data))?;
    let resume = match claim.state {
        RunState::Fresh => {
            write_run_files(&run, plan.config, &plan.card, &record)?;
            false
        }
        RunState::Resumable | RunState::Finished => {
            check_resumable(&run, plan.config, &record)?;
            true
        }
    };
    if claim.state == RunState::Finished {
        let summary: RunSummary = read_json(&run.summary())?;
        if summary.steps >= plan.config.train.steps {
            return Ok(RunOutcome::AlreadyFinished(summary));
        }
    }
    if resume {
        update_steps(&run, plan.config)?;
    }
    let device = crate::training_device();
    let model = N::initialize(init(&device), plan.config.train.seed);
    let settings = LoopSettings {
        run: &run,
        resume,
        progress: opts.progress,
        device,
    };
    let (model, report) = crate::train::train(task, model, splits, &plan.config.train, &settings)?;
    save_weights(&model.valid(), &run.weights())?;
    let summary = RunSummary::new(&run, report, splits);
    write_json(&run.summary(), &summary)?;
    Ok(RunOutcome::Trained(summary))
}

/// Writes `config.toml`, `model.toml`, `preprocessing.json` and `training_data.json` of a new run.
fn write_run_files<N: NetworkSizes>(
    run: &RunDir,
    config: &TrainFileConfig<N>,
    card: &ModelCard,
    record: &TrainingData,
) -> Result<()> {
    crate::config::write_toml(config, &run.config())?;
    crate::config::write_toml(card, &run.model_card())?;
    write_json(
        &run.preprocessing(),
        &card.preprocessing(&run.model_card())?,
    )?;
    write_json(&run.training_data(), record)
}

/// Refuses to resume with a config that differs (steps aside) or data of other tasks or
/// action spaces than the run was started with.
fn check_resumable<N: NetworkSizes>(
    run: &RunDir,
    config: &TrainFileConfig<N>,
    record: &TrainingData,
) -> Result<()> {
    let mut stored: TrainFileConfig<N> = crate::config::read_toml(&run.config())?;
    stored.train.steps = config.train.steps;
    if stored != *config {
        return Err(LearnError::config(
            "config",
            format!("differs from {:?} of the run being resumed", run.config()),
        ));
    }
    if !run.training_data().is_file() {
        return Err(LearnError::ResumeData {
            run: run.root().to_path_buf(),
            reason: "it has no training_data.json to check the data against".into(),
        });
    }
    let trained_on: TrainingData = read_json(&run.training_data())?;
    trained_on.check_same_kind(record, run.root())
}

/// On resume, records a changed step count in `config.toml` (the only other write of it).
fn update_steps<N: NetworkSizes>(run: &RunDir, config: &TrainFileConfig<N>) -> Result<()> {
    let stored: TrainFileConfig<N> = crate::config::read_toml(&run.config())?;
    match stored.train.steps == config.train.steps {
        true => Ok(()),
        false => crate::config::write_toml(config, &run.config()),
    }
}
