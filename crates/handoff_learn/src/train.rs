//! The one training loop shared by the inverse model and the BC policy.
//!
//! Each network implements [`TrainTask`] (its batch loss); [`train`] does the rest: seeded batch
//! sampling, Adam (epsilon 1e-8 as in PyTorch), a progress bar, validation on held-out episodes,
//! `metrics.csv`, a loss-curve PNG, checkpoints (weights + optimizer state + step + RNG state)
//! and a clean stop on a NaN or infinite loss.
use crate::config::TrainConfig;
use crate::data::Splits;
use crate::error::{LearnError, Result};
use crate::plot::{write_panels, Panel, Series, BLUE, RED};
use crate::run::{MetricsLog, MetricsRow, RunSummary};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A network the loop can train: how to compute the loss of one batch.
pub trait TrainTask {
    /// The network.
    type Model: Module;
    /// One training sample.
    type Sample;

    /// Loss of `batch` (a scalar). `augment` is the RNG to draw random shifts from while
    /// training, `None` for validation. Tensors go on `device` (autodiff while training).
    fn batch_loss(
        &self,
        model: &Self::Model,
        batch: &[&Self::Sample],
        augment: Option<&mut ChaCha8Rng>,
        device: &Device,
    ) -> Tensor<1>;
}

/// Where and how a run is trained.
#[derive(Clone, Debug)]
pub struct LoopSettings<'a> {
    /// The run folder (already prepared).
    pub run_dir: &'a Path,
    /// Continue from `run_dir/checkpoint` when one exists.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// The training device (an autodiff device).
    pub device: Device,
}

/// Optimizer step, RNG state and last checkpoint, as stored in `checkpoint/state.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    step: usize,
    rng_seed: Vec<u8>,
    rng_stream: u64,
    rng_word_pos: String,
    /// Loss sum and steps of the metrics window open at the checkpoint.
    window_loss_sum: f64,
    window_steps: usize,
}

impl LoopState {
    fn capture(step: usize, rng: &ChaCha8Rng, window: &Window) -> Self {
        LoopState {
            step,
            rng_seed: rng.get_seed().to_vec(),
            rng_stream: rng.get_stream(),
            rng_word_pos: rng.get_word_pos().to_string(),
            window_loss_sum: window.loss_sum,
            window_steps: window.steps,
        }
    }

    fn rng(&self, path: &Path) -> Result<ChaCha8Rng> {
        let seed: [u8; 32] = self
            .rng_seed
            .as_slice()
            .try_into()
            .map_err(|_| LearnError::weights(path, "rng_seed must be 32 bytes"))?;
        let pos: u128 = self
            .rng_word_pos
            .parse()
            .map_err(|_| LearnError::weights(path, "rng_word_pos is not an integer"))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.rng_stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Adam with PyTorch's defaults (betas 0.9/0.999, epsilon 1e-8; burn's default epsilon is 1e-5).
pub fn adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// Trains `model` on `splits` and returns the trained model and a summary.
pub fn train<T: TrainTask>(
    task: &T,
    model: T::Model,
    splits: &Splits<T::Sample>,
    config: &TrainConfig,
    settings: &LoopSettings<'_>,
) -> Result<(T::Model, RunSummary)> {
    let started = Instant::now();
    let (mut model, mut optim, state) = start(model, config, settings)?;
    let (mut step, mut rng) = (
        state.step,
        state.rng(&checkpoint_dir(settings.run_dir).join(STATE_FILE))?,
    );
    let metrics = MetricsLog::open(settings.run_dir, step)?;
    let bar = progress_bar(settings.progress, config.steps, step);
    let mut window = Window {
        loss_sum: state.window_loss_sum,
        steps: state.window_steps,
        ..Window::new()
    };
    let mut last_checkpoint = (step > 0).then_some(step);
    let mut last_val = None;
    while step < config.steps {
        let batch = sample_batch(&splits.train, config.batch_size, &mut rng);
        let (next, loss) = train_step(
            task,
            model,
            &mut optim,
            &batch,
            &mut rng,
            config.learning_rate,
            step,
            last_checkpoint,
            &settings.device,
        )?;
        model = next;
        step += 1;
        window.add(loss, config.batch_size);
        bar.set_position(step as u64);
        bar.set_message(format!("loss {loss:.4}  {:.0} samples/s", window.rate()));
        if step % config.validate_every == 0 || step == config.steps {
            last_val = validate(
                task,
                &model,
                &splits.val,
                config.batch_size,
                &settings.device,
            );
            metrics.append(&MetricsRow {
                step,
                train_loss: window.mean(),
                val_loss: last_val,
                samples_per_s: window.rate(),
            })?;
            window = Window::new();
        }
        if step % config.checkpoint_every == 0 || step == config.steps {
            save_checkpoint(
                settings.run_dir,
                &model,
                &optim,
                &LoopState::capture(step, &rng, &window),
            )?;
            write_loss_plot(settings.run_dir, &metrics)?;
            last_checkpoint = Some(step);
        }
    }
    bar.finish_and_clear();
    let summary = RunSummary::from_metrics(
        settings.run_dir,
        &metrics,
        splits,
        last_val,
        started.elapsed().as_secs_f64(),
    )?;
    Ok((model, summary))
}

/// Loss and throughput since the last metrics row.
struct Window {
    loss_sum: f64,
    steps: usize,
    samples: usize,
    start: Instant,
}

impl Window {
    fn new() -> Self {
        Window {
            loss_sum: 0.0,
            steps: 0,
            samples: 0,
            start: Instant::now(),
        }
    }
    fn add(&mut self, loss: f32, samples: usize) {
        self.loss_sum += loss as f64;
        self.steps += 1;
        self.samples += samples;
    }
    fn mean(&self) -> f32 {
        (self.loss_sum / self.steps.max(1) as f64) as f32
    }
    fn rate(&self) -> f32 {
        self.samples as f32 / self.start.elapsed().as_secs_f32().max(1e-6)
    }
}

/// A fresh start (seeded RNG, new Adam) or the state of `run_dir/checkpoint`.
fn start<M: Module>(
    model: M,
    config: &TrainConfig,
    settings: &LoopSettings<'_>,
) -> Result<(M, ModuleOptimizer, LoopState)> {
    let dir = checkpoint_dir(settings.run_dir);
    if settings.resume && dir.join(STATE_FILE).exists() {
        return load_checkpoint(&dir, model);
    }
    let fresh = LoopState::capture(0, &ChaCha8Rng::seed_from_u64(config.seed), &Window::new());
    Ok((model, adam(), fresh))
}

/// Uniform sampling with replacement (reproducible from the RNG state alone).
fn sample_batch<'s, S>(samples: &'s [S], batch_size: usize, rng: &mut ChaCha8Rng) -> Vec<&'s S> {
    (0..batch_size)
        .map(|_| &samples[rng.random_range(0..samples.len())])
        .collect()
}

/// One forward + backward + Adam step; refuses a non-finite loss before touching the weights.
#[allow(clippy::too_many_arguments)]
fn train_step<T: TrainTask>(
    task: &T,
    model: T::Model,
    optim: &mut ModuleOptimizer,
    batch: &[&T::Sample],
    rng: &mut ChaCha8Rng,
    lr: f64,
    step: usize,
    last_checkpoint: Option<usize>,
    device: &Device,
) -> Result<(T::Model, f32)> {
    let loss = task.batch_loss(&model, batch, Some(rng), device);
    let value: f32 = loss.clone().into_scalar();
    if !value.is_finite() {
        let checkpoint = last_checkpoint.map_or("none".to_string(), |s| format!("step {s}"));
        return Err(LearnError::NonFiniteLoss {
            step: step + 1,
            value,
            checkpoint,
        });
    }
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    Ok((optim.step(lr, model, grads), value))
}

/// Mean loss over the validation samples (inference mode, no augmentation), `None` if there are none.
/// Validation passes look at most this many held-out samples (evenly spaced through the split),
/// so that frequent validation does not cost more than training on large datasets.
pub const MAX_VALIDATION_SAMPLES: usize = 1024;

fn validate<T: TrainTask>(
    task: &T,
    model: &T::Model,
    val: &[T::Sample],
    batch_size: usize,
    device: &Device,
) -> Option<f32> {
    if val.is_empty() {
        return None;
    }
    let valid = model.valid();
    let inner = device.clone().inner();
    let stride = val.len().div_ceil(MAX_VALIDATION_SAMPLES);
    let picked: Vec<&T::Sample> = val.iter().step_by(stride).collect();
    let mut total = 0.0f64;
    for batch in picked.chunks(batch_size) {
        let loss: f32 = task.batch_loss(&valid, batch, None, &inner).into_scalar();
        total += loss as f64 * batch.len() as f64;
    }
    Some((total / picked.len() as f64) as f32)
}

fn progress_bar(show: bool, steps: usize, start: usize) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(steps as u64).with_position(start as u64);
    let style = ProgressStyle::with_template(
        "{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
    );
    if let Ok(style) = style {
        bar.set_style(style);
    }
    bar
}

const STATE_FILE: &str = "state.json";
const MODEL_FILE: &str = "model.bpk";
const OPTIM_FILE: &str = "optimizer.bpk";

/// `run_dir/checkpoint`.
pub fn checkpoint_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoint")
}

/// Writes the checkpoint into `checkpoint.tmp`, then swaps it in (a kill leaves the old one).
fn save_checkpoint<M: Module>(
    run_dir: &Path,
    model: &M,
    optim: &ModuleOptimizer,
    state: &LoopState,
) -> Result<()> {
    let tmp = run_dir.join("checkpoint.tmp");
    let old = run_dir.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| LearnError::io(&tmp, e))?;
    let model_path = tmp.join(MODEL_FILE);
    // `valid()` first: burn's `RunningState` (batch-norm statistics) is one update stale until
    // synced, and saving the raw module would checkpoint stale statistics (resume would differ).
    model
        .valid()
        .save_file(&model_path)
        .map_err(|e| LearnError::weights(&model_path, e))?;
    let optim_path = tmp.join(OPTIM_FILE);
    optim
        .save(&optim_path)
        .map_err(|e| LearnError::weights(&optim_path, e))?;
    crate::run::write_json(&tmp.join(STATE_FILE), state)?;
    let dir = checkpoint_dir(run_dir);
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(|e| LearnError::io(&dir, e))?;
    }
    std::fs::rename(&tmp, &dir).map_err(|e| LearnError::io(&dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

fn load_checkpoint<M: Module>(dir: &Path, model: M) -> Result<(M, ModuleOptimizer, LoopState)> {
    let state_path = dir.join(STATE_FILE);
    let state: LoopState = crate::run::read_json(&state_path)?;
    let model_path = dir.join(MODEL_FILE);
    let model = model
        .try_load_file(&model_path)
        .map_err(|e| LearnError::weights(&model_path, e))?;
    let optim_path = dir.join(OPTIM_FILE);
    let optim = adam()
        .load(&optim_path)
        .map_err(|e| LearnError::weights(&optim_path, e))?;
    Ok((model, optim, state))
}

/// `loss.png`: training loss (red) and validation loss (blue) against the step.
fn write_loss_plot(run_dir: &Path, metrics: &MetricsLog) -> Result<()> {
    let rows = metrics.rows()?;
    let train = rows.iter().map(|r| (r.step as f32, r.train_loss)).collect();
    let val = rows
        .iter()
        .filter_map(|r| r.val_loss.map(|v| (r.step as f32, v)))
        .collect();
    let series = vec![
        Series {
            label: "train".into(),
            points: train,
            color: RED,
        },
        Series {
            label: "validation".into(),
            points: val,
            color: BLUE,
        },
    ];
    let panel = Panel {
        title: "loss".into(),
        x_label: "step".into(),
        series,
    };
    write_panels(&run_dir.join("loss.png"), &[panel])
}
