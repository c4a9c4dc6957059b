//! The one training loop shared by the inverse model and the BC policy.
//!
//! Each network implements [`TrainTask`] (its batch loss); [`train`] does the rest: seeded batch
//! sampling, Adam (epsilon 1e-8 as in PyTorch), a progress bar, validation on held-out samples,
//! `metrics.csv` and the loss curve ([`crate::metrics`]), checkpoints ([`crate::checkpoint`]),
//! an optional moving average of the weights ([`crate::ema`], `train.ema_decay`) and a clean
//! stop on a NaN or infinite loss.
use crate::checkpoint::{self, LoopState};
use crate::config::TrainConfig;
use crate::data::Splits;
use crate::ema::Ema;
use crate::error::{LearnError, Result};
use crate::metrics::{write_loss_plot, MetricsLog, MetricsRow};
use crate::run_dir::RunDir;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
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

    /// How likely each training sample is to be drawn into a batch, relative to the others;
    /// `None` (the default) draws every sample alike.
    fn sampling_weights(&self, _samples: &[Self::Sample]) -> Option<Vec<f64>> {
        None
    }

    /// Writes what the task keeps between steps besides the model (e.g. CycleGAN's image
    /// history) into the checkpoint folder being staged; nothing by default.
    fn save_state(&self, _checkpoint_dir: &Path) -> Result<()> {
        Ok(())
    }

    /// Restores what [`TrainTask::save_state`] wrote, on resume; nothing by default.
    fn load_state(&self, _checkpoint_dir: &Path) -> Result<()> {
        Ok(())
    }
}

/// Where and how a run is trained.
#[derive(Clone, Debug)]
pub struct LoopSettings<'a> {
    /// The run folder (already claimed).
    pub run: &'a RunDir,
    /// Continue from the run's checkpoint (which must exist) instead of starting afresh.
    pub resume: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// The training device (an autodiff device).
    pub device: Device,
}

/// What the loop reports at the end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopReport {
    /// Steps trained in total (including those before a resume).
    pub steps: usize,
    /// Mean training loss over the last metrics window.
    pub final_train_loss: f32,
    /// Validation loss at the last step (none without validation samples).
    pub final_val_loss: Option<f32>,
    /// Training throughput of the last metrics window.
    pub samples_per_s: f32,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
}

/// Adam with PyTorch's defaults (betas 0.9/0.999, epsilon 1e-8; burn's default epsilon is
/// 1e-5), β1 as the config sets it.
pub fn adam(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_epsilon(1e-8)
        .with_beta_1(config.adam_beta1.unwrap_or(0.9) as f32)
        .init()
}

/// Trains `model` on `splits` and returns the trained model and what the loop reports.
pub fn train<T: TrainTask>(
    task: &T,
    model: T::Model,
    splits: &Splits<T::Sample>,
    config: &TrainConfig,
    settings: &LoopSettings<'_>,
) -> Result<(T::Model, LoopReport)> {
    let started = Instant::now();
    let (mut model, mut optim, state) = start(task, model, config, settings)?;
    let (mut step, mut rng) = (state.step, state.rng(&settings.run.checkpoint().state())?);
    let metrics = MetricsLog::open(settings.run, step)?;
    let bar = progress_bar(settings.progress, config.steps, step);
    let mut window = Window {
        loss_sum: state.window_loss_sum,
        steps: state.window_steps,
        ..Window::new()
    };
    let mut last_checkpoint = (step > 0).then_some(step);
    let mut last_val = None;
    let mut ema = start_ema(&model, config, settings)?;
    let sampler = Sampler::new(task.sampling_weights(&splits.train));
    while step < config.steps {
        let batch = sampler.batch(&splits.train, config.batch_size, &mut rng);
        let (next, loss) = train_step(
            task,
            model,
            &mut optim,
            &batch,
            &mut rng,
            config.learning_rate_at(step),
            step,
            last_checkpoint,
            &settings.device,
        )?;
        model = next;
        step += 1;
        ema = ema.map(|average| average.update(&model.valid(), step));
        window.add(loss, config.batch_size);
        bar.set_position(step as u64);
        bar.set_message(format!("loss {loss:.4}  {:.0} samples/s", window.rate()));
        if step % config.validate_every == 0 || step == config.steps {
            let shipped = ema
                .as_ref()
                .map_or_else(|| model.valid(), |e| e.model().clone());
            last_val = validate(task, &shipped, &splits.val, config, &settings.device);
            metrics.append(&MetricsRow {
                step,
                train_loss: window.mean(),
                val_loss: last_val,
                samples_per_s: window.rate(),
            })?;
            window = Window::new();
        }
        if step % config.checkpoint_every == 0 || step == config.steps {
            let state = LoopState::capture(step, &rng, window.loss_sum, window.steps);
            checkpoint::save(settings.run, &model, &optim, &state, &|dir| {
                if let Some(average) = &ema {
                    checkpoint::save_average(dir, average.model())?;
                }
                task.save_state(dir)
            })?;
            write_loss_plot(settings.run, &metrics)?;
            last_checkpoint = Some(step);
        }
    }
    bar.finish_and_clear();
    let report = report(&metrics, step, last_val, started)?;
    Ok((ema.map_or(model, Ema::into_model), report))
}

/// The weight average of a config with `ema_decay`: fresh from the initial weights, or, on
/// resume, the one the checkpoint holds.
fn start_ema<M: Module>(
    model: &M,
    config: &TrainConfig,
    settings: &LoopSettings<'_>,
) -> Result<Option<Ema<M>>> {
    let Some(decay) = config.ema_decay else {
        return Ok(None);
    };
    let average = match settings.resume {
        true => checkpoint::load_average(settings.run, model.valid())?,
        false => model.valid(),
    };
    Ok(Some(Ema::new(average, decay)))
}

/// The report from the last metrics row (the validation loss of a loop that ran no step is the
/// one recorded at the step it resumed from).
fn report(
    metrics: &MetricsLog,
    step: usize,
    last_val: Option<f32>,
    started: Instant,
) -> Result<LoopReport> {
    let rows = metrics.rows()?;
    let last = rows.last();
    let recorded_val = last.filter(|r| r.step == step).and_then(|r| r.val_loss);
    Ok(LoopReport {
        steps: last.map_or(0, |r| r.step),
        final_train_loss: last.map_or(f32::NAN, |r| r.train_loss),
        final_val_loss: last_val.or(recorded_val),
        samples_per_s: last.map_or(0.0, |r| r.samples_per_s),
        seconds: started.elapsed().as_secs_f64(),
    })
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

/// A fresh start (seeded RNG, new Adam) or the state of the run's checkpoint.
fn start<T: TrainTask>(
    task: &T,
    model: T::Model,
    config: &TrainConfig,
    settings: &LoopSettings<'_>,
) -> Result<(T::Model, ModuleOptimizer, LoopState)> {
    if settings.resume {
        let loaded = checkpoint::load(settings.run, model, adam(config))?;
        task.load_state(settings.run.checkpoint().dir())?;
        return Ok(loaded);
    }
    let fresh = LoopState::capture(0, &ChaCha8Rng::seed_from_u64(config.seed), 0.0, 0);
    Ok((model, adam(config), fresh))
}

/// Sampling with replacement, reproducible from the RNG state alone: uniform, or in proportion
/// to per-sample weights (their running sums).
struct Sampler {
    cumulative: Option<Vec<f64>>,
}

impl Sampler {
    fn new(weights: Option<Vec<f64>>) -> Sampler {
        let cumulative = weights.map(|w| {
            w.iter()
                .scan(0.0, |sum, &x| {
                    *sum += x;
                    Some(*sum)
                })
                .collect()
        });
        Sampler { cumulative }
    }

    fn batch<'s, S>(
        &self,
        samples: &'s [S],
        batch_size: usize,
        rng: &mut ChaCha8Rng,
    ) -> Vec<&'s S> {
        (0..batch_size)
            .map(|_| &samples[self.index(samples.len(), rng)])
            .collect()
    }

    fn index(&self, len: usize, rng: &mut ChaCha8Rng) -> usize {
        match self.cumulative.as_deref() {
            None => rng.random_range(0..len),
            Some(cumulative) => {
                let total = cumulative.last().copied().unwrap_or(0.0);
                let u = rng.random::<f64>() * total;
                cumulative.partition_point(|&c| c <= u).min(len - 1)
            }
        }
    }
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

/// How many held-out samples one validation pass looks at: at most [`MAX_VALIDATION_SAMPLES`]
/// and at most a quarter of the samples trained on between two passes (but one batch at
/// least), so that a pass costs under a tenth of the training between passes (a forward pass is
/// about a third of a training step). Small-batch training needs the second bound: a CycleGAN
/// at batch 4 validating every 100 steps spent as long on 1,024 validation pairs as on training.
pub fn validation_samples(available: usize, batch_size: usize, validate_every: usize) -> usize {
    let budget = (validate_every.saturating_mul(batch_size) / 4).max(batch_size);
    available.min(MAX_VALIDATION_SAMPLES).min(budget)
}

/// `valid` is the model in inference mode (`valid()`, or the weight average).
fn validate<T: TrainTask>(
    task: &T,
    valid: &T::Model,
    val: &[T::Sample],
    config: &TrainConfig,
    device: &Device,
) -> Option<f32> {
    if val.is_empty() {
        return None;
    }
    let inner = device.clone().inner();
    let batch_size = config.batch_size;
    let wanted = validation_samples(val.len(), batch_size, config.validate_every);
    let stride = val.len().div_ceil(wanted.max(1));
    let picked: Vec<&T::Sample> = val.iter().step_by(stride).collect();
    let mut total = 0.0f64;
    for batch in picked.chunks(batch_size) {
        let loss: f32 = task.batch_loss(valid, batch, None, &inner).into_scalar();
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

#[cfg(test)]
mod tests {
    use super::{validation_samples, Sampler};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_sampler_is_uniform_without_weights_and_follows_them_with() {
        let samples: Vec<usize> = (0..4).collect();
        // without weights it draws exactly as a uniform draw from the same RNG
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(7), ChaCha8Rng::seed_from_u64(7));
        let drawn: Vec<usize> = Sampler::new(None)
            .batch(&samples, 50, &mut a)
            .into_iter()
            .copied()
            .collect();
        let uniform: Vec<usize> = (0..50).map(|_| b.random_range(0..4)).collect();
        assert_eq!(drawn, uniform);
        // weights 3:1:0:0 give about three draws of the first per draw of the second
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let weighted = Sampler::new(Some(vec![3.0, 1.0, 0.0, 0.0]));
        let mut counts = [0usize; 4];
        for &i in weighted.batch(&samples, 8000, &mut rng) {
            counts[i] += 1;
        }
        assert_eq!(counts[2] + counts[3], 0, "{counts:?}");
        let ratio = counts[0] as f64 / counts[1] as f64;
        assert!((ratio - 3.0).abs() < 0.3, "{counts:?}");
    }

    #[test]
    fn validation_passes_stay_small_next_to_the_training_between_them() {
        // The cpu CycleGAN: batch 4 every 100 steps trains on 400 samples between passes.
        assert_eq!(validation_samples(1000, 4, 100), 100);
        // The cpu inverse model: batch 32 every 100 steps.
        assert_eq!(validation_samples(2000, 32, 100), 800);
        // The cpu policy: its 10 % split is smaller than either bound.
        assert_eq!(validation_samples(138, 64, 100), 138);
        // Large splits stop at the cap; validating every step still looks at one batch.
        assert_eq!(validation_samples(50_000, 256, 100), 1024);
        assert_eq!(validation_samples(500, 32, 1), 32);
        assert_eq!(validation_samples(0, 32, 100), 0);
    }
}
