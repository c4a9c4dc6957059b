//! The CycleGAN baseline (paper §5, appendix A.6): unpaired robot and human eye-in-hand frames,
//! a generator that turns human frames into robot frames, and the translated copy of a human
//! dataset that the unmasked inverse model then labels.
//!
//! Training is the one loop of [`crate::train`]: the batch loss of a step is the generators'
//! loss (least-squares GAN against discriminators whose weights are detached, plus λ·cycle and
//! 0.5·λ·identity L1) plus the discriminators' loss (real against translated frames drawn from a
//! 50-image history), so one backward pass gives each network the gradient the reference's
//! alternating updates give it, and one Adam (β1 0.5) updates all four. Validation loss is the
//! cycle-consistency L1 on held-out frames. The history is saved with every checkpoint, so a
//! resumed run matches an uninterrupted one.
use crate::config::{Memory, NetworkSizes, Preset, TrainFileConfig};
use crate::data::{
    batch_shifts, frame_size, image_tensor, split, DataShape, EpisodeSamples, SplitKind, Splits,
};
use crate::error::{LearnError, Result};
use crate::nets::cyclegan::{gan_init, CycleGan, CycleGanConfig};
use crate::preprocessing::Normalization;
use crate::run::{self, ModelCard, ModelKind, RunOptions, RunOutcome};
use crate::run_dir::RunDir;
use crate::train::TrainTask;
use crate::training_data::InputDataset;
use crate::weights::load_weights;
use burn::prelude::*;
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Dataset, Embodiment, Frame};
use handoff_vision::{MaskSpec, Shift, ShiftSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::marker::PhantomData;
use std::path::Path;

/// CycleGAN sizes and loss weights as chosen in a config file (`configs/cyclegan/*.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CycleGanSizes {
    /// Filters of the generators' first layer (the reference: 64).
    pub generator_filters: usize,
    /// Residual blocks per generator (the reference: 6 at 128 px).
    pub residual_blocks: usize,
    /// Filters of the discriminators' first layer (the reference: 64).
    pub discriminator_filters: usize,
    /// Stride-2 layers per discriminator (the reference: 3).
    pub discriminator_layers: usize,
    /// λ, the weight of the cycle-consistency L1 (the reference: 10).
    pub cycle_weight: f32,
    /// The identity L1's weight as a share of λ (the reference: 0.5).
    pub identity_weight: f32,
    /// Translated images kept for the discriminators (the reference: 50).
    pub history: usize,
}

/// Everything needed to train a CycleGAN (`configs/cyclegan/*.toml`).
pub type CycleGanTrainConfig = TrainFileConfig<CycleGanSizes>;

/// The CycleGAN as resolved, with its loss weights (written into `model.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResolvedCycleGan {
    /// The networks.
    pub network: CycleGanConfig,
    /// The sizes and loss weights as chosen.
    pub sizes: CycleGanSizes,
}

impl NetworkSizes for CycleGanSizes {
    type Network = ResolvedCycleGan;

    fn preset_text(preset: Preset) -> &'static str {
        match preset {
            Preset::Paper => include_str!("../../../configs/cyclegan/paper.toml"),
            Preset::Cpu => include_str!("../../../configs/cyclegan/cpu.toml"),
        }
    }

    fn preset_origin() -> &'static str {
        "configs/cyclegan (preset)"
    }

    fn validate(&self) -> Result<()> {
        let at_least_one = |v: usize, field: &str| match v >= 1 {
            true => Ok(()),
            false => Err(LearnError::config(field, "must be at least 1")),
        };
        at_least_one(self.generator_filters, "network.generator_filters")?;
        at_least_one(self.discriminator_filters, "network.discriminator_filters")?;
        at_least_one(self.discriminator_layers, "network.discriminator_layers")?;
        for (v, field) in [
            (self.cycle_weight, "network.cycle_weight"),
            (self.identity_weight, "network.identity_weight"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(LearnError::config(field, "must be a number >= 0"));
            }
        }
        Ok(())
    }

    fn resolve(&self, image_size: [usize; 2], _action_dim: usize) -> Result<ResolvedCycleGan> {
        if image_size.iter().any(|n| n % 4 != 0) {
            return Err(LearnError::config(
                "network",
                format!(
                    "the generators halve the image twice and double it back: {}x{} frames must \
                     have sides divisible by 4",
                    image_size[1], image_size[0]
                ),
            ));
        }
        let network = CycleGanConfig {
            image_size,
            generator_filters: self.generator_filters,
            residual_blocks: self.residual_blocks,
            discriminator_filters: self.discriminator_filters,
            discriminator_layers: self.discriminator_layers,
        };
        let smallest = image_size[0].min(image_size[1]);
        let strided = (0..self.discriminator_layers).fold(smallest, |n, _| n / 2);
        if strided < 3 {
            return Err(LearnError::config(
                "network.discriminator_layers",
                format!(
                    "{} stride-2 layers leave no patch of a {smallest}-pixel image to score",
                    self.discriminator_layers
                ),
            ));
        }
        Ok(ResolvedCycleGan {
            network,
            sizes: self.clone(),
        })
    }

    fn memory(network: &ResolvedCycleGan) -> Memory {
        Memory {
            activation_floats_per_sample: network.network.activation_floats_per_sample(),
            parameters: network.network.parameter_count(),
        }
    }

    fn min_batch() -> usize {
        1
    }

    fn initialize<M: burn::module::Module>(model: M, seed: u64) -> M {
        gan_init(model, seed)
    }
}

/// One unpaired training sample: a robot frame and a human frame drawn independently.
#[derive(Clone, Copy, Debug)]
pub struct UnpairedSample<'a> {
    /// A robot eye-in-hand frame.
    pub robot: &'a Frame,
    /// A human eye-in-hand frame.
    pub human: &'a Frame,
}

/// Unpaired samples from robot datasets and human datasets (told apart by each dataset's
/// embodiment): each domain's episodes are split for validation on their own, then every frame
/// of the larger domain is paired with a frame of the other drawn at random (seeded).
pub fn unpaired_samples<'a>(
    datasets: &[&'a Dataset],
    fraction: f32,
    seed: u64,
) -> Result<(Splits<UnpairedSample<'a>>, DataShape)> {
    let (image_size, action_space) = frame_size(datasets)?;
    let shape = DataShape {
        image_size,
        action_space,
    };
    let domain = |embodiment: Embodiment, what: &str| {
        let episodes: Vec<EpisodeSamples<&'a Frame>> = datasets
            .iter()
            .enumerate()
            .filter(|(_, d)| d.info.embodiment == embodiment)
            .flat_map(|(d, ds)| {
                ds.episodes
                    .iter()
                    .enumerate()
                    .map(move |(e, ep)| EpisodeSamples {
                        id: (d, e),
                        samples: ep.steps.iter().map(|s| &s.observation.image).collect(),
                    })
            })
            .filter(|e| !e.samples.is_empty())
            .collect();
        split(episodes, 0, fraction, seed, what)
    };
    let robot = domain(Embodiment::Robot, "robot frames (give a robot dataset)")?;
    let human = domain(Embodiment::Human, "human frames (give a human dataset)")?;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, SeedStream::UnpairedFrames));
    let mut warnings = robot.warnings;
    warnings.extend(human.warnings);
    let splits = Splits {
        train: pair_up(&robot.train, &human.train, &mut rng),
        val: pair_up(&robot.val, &human.val, &mut rng),
        split: match (robot.split, human.split) {
            (SplitKind::Episodes, SplitKind::Episodes) => SplitKind::Episodes,
            _ => SplitKind::Samples,
        },
        skipped_episodes: 0,
        warnings,
    };
    Ok((splits, shape))
}

/// Every frame of the larger list paired with a random frame of the other (none if either is empty).
fn pair_up<'a>(
    robot: &[&'a Frame],
    human: &[&'a Frame],
    rng: &mut ChaCha8Rng,
) -> Vec<UnpairedSample<'a>> {
    if robot.is_empty() || human.is_empty() {
        return Vec::new();
    }
    let pick = |list: &[&'a Frame], i: usize, rng: &mut ChaCha8Rng, longer: bool| match longer {
        true => list[i],
        false => list[rng.random_range(0..list.len())],
    };
    let robot_longer = robot.len() >= human.len();
    (0..robot.len().max(human.len()))
        .map(|i| UnpairedSample {
            robot: pick(robot, i, rng, robot_longer),
            human: pick(human, i, rng, !robot_longer),
        })
        .collect()
}

/// Frames as the networks take them: handoff's normalization (`x / 255 - 0.5`) times two, i.e.
/// [-1, 1] as in the reference, no mask.
fn gan_images(frames: &[&Frame], shifts: &[Shift], device: &Device) -> Tensor<4> {
    image_tensor(frames, &MaskSpec::none(), shifts, device).mul_scalar(2.0)
}

/// A generator's output in [-1, 1] back to frames.
fn to_frames(images: Tensor<4>) -> Result<Vec<Frame>> {
    let [n, _, h, w] = images.dims();
    let values = images
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Output {
            what: "translated images".into(),
            reason: format!("{e:?}"),
        })?;
    let plane = h * w;
    (0..n)
        .map(|i| {
            let image = &values[i * 3 * plane..(i + 1) * 3 * plane];
            let mut pixels = vec![0u8; 3 * plane];
            for p in 0..plane {
                for c in 0..3 {
                    let v = (image[c * plane + p] + 1.0) * 127.5;
                    pixels[3 * p + c] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
            Frame::new(w as u32, h as u32, pixels).map_err(LearnError::from)
        })
        .collect()
}

/// The reference's image history: until full, every translated image is kept and used; then
/// each one, with probability ½, replaces a random kept image and the kept one is used instead.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImagePool {
    capacity: usize,
    images: Vec<Vec<f32>>,
}

impl ImagePool {
    /// An empty history of `capacity` images (0: no history, every image used as it is).
    pub fn new(capacity: usize) -> Self {
        ImagePool {
            capacity,
            images: Vec::new(),
        }
    }

    /// The images the discriminator sees for the batch `images` (`[b, 3, h, w]`, detached).
    fn query(&mut self, images: Tensor<4>, rng: &mut ChaCha8Rng) -> Tensor<4> {
        if self.capacity == 0 {
            return images;
        }
        let dims = images.dims();
        let device = images.device();
        let values = images.into_data().try_to_vec::<f32>().unwrap_or_default();
        let per = dims[1] * dims[2] * dims[3];
        let mut out = Vec::with_capacity(values.len());
        for image in values.chunks(per) {
            out.extend_from_slice(&self.swap(image.to_vec(), rng));
        }
        Tensor::from_data(TensorData::new(out, dims), &device)
    }

    fn swap(&mut self, image: Vec<f32>, rng: &mut ChaCha8Rng) -> Vec<f32> {
        if self.images.len() < self.capacity {
            self.images.push(image.clone());
            return image;
        }
        match rng.random::<f64>() > 0.5 {
            true => {
                let i = rng.random_range(0..self.images.len());
                std::mem::replace(&mut self.images[i], image)
            }
            false => image,
        }
    }

    /// Bytes of the kept images: count, floats per image, then the floats (little-endian).
    fn to_bytes(&self) -> Vec<u8> {
        let per = self.images.first().map_or(0, Vec::len);
        let mut bytes = Vec::with_capacity(16 + 4 * per * self.images.len());
        bytes.extend_from_slice(&(self.images.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&(per as u64).to_le_bytes());
        for image in &self.images {
            for v in image {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        bytes
    }

    fn read_bytes(&mut self, bytes: &[u8], path: &Path) -> Result<()> {
        let bad = |reason: &str| LearnError::weights(path, reason.to_string());
        let word = |i: usize| -> Result<usize> {
            let b: [u8; 8] = bytes
                .get(8 * i..8 * i + 8)
                .and_then(|b| b.try_into().ok())
                .ok_or_else(|| bad("shorter than its header"))?;
            Ok(u64::from_le_bytes(b) as usize)
        };
        let (count, per) = (word(0)?, word(1)?);
        let body = &bytes[16..];
        if count > self.capacity || body.len() != 4 * count * per {
            return Err(bad(&format!(
                "holds {} bytes for {count} images of {per} floats (history of {})",
                body.len(),
                self.capacity
            )));
        }
        let floats: Vec<f32> = body
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        self.images = floats.chunks(per.max(1)).map(<[f32]>::to_vec).collect();
        if per == 0 {
            self.images.clear();
        }
        Ok(())
    }
}

const POOL_FILES: [&str; 2] = ["history_robot.bin", "history_human.bin"];

/// CycleGAN's batch loss (see the module documentation).
pub struct CycleGanTask<'a> {
    /// λ.
    pub cycle_weight: f32,
    /// The identity loss's share of λ.
    pub identity_weight: f32,
    /// Augmentation (a random shift, the same for neither domain's pair).
    pub shift: ShiftSpec,
    /// Histories of translated robot-domain and human-domain images.
    pools: RefCell<[ImagePool; 2]>,
    samples: PhantomData<&'a ()>,
}

impl CycleGanTask<'_> {
    /// The task of `sizes`.
    pub fn new(sizes: &CycleGanSizes, shift: ShiftSpec) -> Self {
        CycleGanTask {
            cycle_weight: sizes.cycle_weight,
            identity_weight: sizes.identity_weight,
            shift,
            pools: RefCell::new([ImagePool::new(sizes.history), ImagePool::new(sizes.history)]),
            samples: PhantomData,
        }
    }
}

fn l1(a: Tensor<4>, b: Tensor<4>) -> Tensor<1> {
    (a - b).abs().mean()
}

/// Least-squares GAN loss of patch scores against `target` (1 real, 0 translated).
fn lsgan(scores: Tensor<4>, target: f32) -> Tensor<1> {
    scores.sub_scalar(target).powi_scalar(2).mean()
}

impl<'a> TrainTask for CycleGanTask<'a> {
    type Model = CycleGan;
    type Sample = UnpairedSample<'a>;

    fn batch_loss(
        &self,
        model: &CycleGan,
        batch: &[&UnpairedSample<'a>],
        augment: Option<&mut ChaCha8Rng>,
        device: &Device,
    ) -> Tensor<1> {
        let (robot, human): (Vec<&Frame>, Vec<&Frame>) =
            batch.iter().map(|s| (s.robot, s.human)).unzip();
        let n = batch.len();
        let Some(rng) = augment else {
            let real_r = gan_images(&robot, &batch_shifts(&self.shift, n, None), device);
            let real_h = gan_images(&human, &batch_shifts(&self.shift, n, None), device);
            return cycle_loss(model, real_r, real_h);
        };
        let shifts_r = batch_shifts(&self.shift, n, Some(&mut *rng));
        let shifts_h = batch_shifts(&self.shift, n, Some(&mut *rng));
        let real_r = gan_images(&robot, &shifts_r, device); // [b, 3, h, w]
        let real_h = gan_images(&human, &shifts_h, device);
        let fake_r = model.human_to_robot.forward(real_h.clone());
        let fake_h = model.robot_to_human.forward(real_r.clone());
        let cycle = l1(model.robot_to_human.forward(fake_r.clone()), real_h.clone())
            + l1(model.human_to_robot.forward(fake_h.clone()), real_r.clone());
        let identity = l1(model.human_to_robot.forward(real_r.clone()), real_r.clone())
            + l1(model.robot_to_human.forward(real_h.clone()), real_h.clone());
        // The generators are judged by detached copies of the critics: their loss moves the
        // generators only.
        let (critic_r, critic_h) = (
            model.robot_critic.clone().no_grad(),
            model.human_critic.clone().no_grad(),
        );
        let fool = lsgan(critic_r.forward(fake_r.clone()), 1.0)
            + lsgan(critic_h.forward(fake_h.clone()), 1.0);
        let generators = fool
            + cycle.mul_scalar(self.cycle_weight)
            + identity.mul_scalar(self.cycle_weight * self.identity_weight);
        // The critics see translated images detached from the generators, through the history.
        let (past_r, past_h) = {
            let mut pools = self.pools.borrow_mut();
            let [pool_r, pool_h] = &mut *pools;
            (
                pool_r.query(fake_r.detach(), rng),
                pool_h.query(fake_h.detach(), rng),
            )
        };
        let critics = (lsgan(model.robot_critic.forward(real_r), 1.0)
            + lsgan(model.robot_critic.forward(past_r), 0.0)
            + lsgan(model.human_critic.forward(real_h), 1.0)
            + lsgan(model.human_critic.forward(past_h), 0.0))
        .mul_scalar(0.5);
        generators + critics
    }

    fn save_state(&self, checkpoint_dir: &Path) -> Result<()> {
        for (pool, file) in self.pools.borrow().iter().zip(POOL_FILES) {
            let path = checkpoint_dir.join(file);
            std::fs::write(&path, pool.to_bytes()).map_err(|e| LearnError::io(&path, e))?;
        }
        Ok(())
    }

    fn load_state(&self, checkpoint_dir: &Path) -> Result<()> {
        for (pool, file) in self.pools.borrow_mut().iter_mut().zip(POOL_FILES) {
            let path = checkpoint_dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| LearnError::io(&path, e))?;
            pool.read_bytes(&bytes, &path)?;
        }
        Ok(())
    }
}

/// Cycle-consistency L1 of both directions (the validation loss).
fn cycle_loss(model: &CycleGan, real_r: Tensor<4>, real_h: Tensor<4>) -> Tensor<1> {
    let rec_h = model
        .robot_to_human
        .forward(model.human_to_robot.forward(real_h.clone()));
    let rec_r = model
        .human_to_robot
        .forward(model.robot_to_human.forward(real_r.clone()));
    l1(rec_h, real_h) + l1(rec_r, real_r)
}

/// Trains a CycleGAN on the frames of `datasets` (robot datasets form the robot domain, human
/// datasets the human domain; actions are not read) and writes the run folder `out_dir`.
/// Everything is checked before anything is written.
pub fn train_cyclegan(
    config: &CycleGanTrainConfig,
    datasets: &[InputDataset],
    out_dir: &Path,
    opts: RunOptions,
) -> Result<RunOutcome> {
    if config.mask != MaskSpec::none() {
        return Err(LearnError::config(
            "mask",
            "a CycleGAN translates whole frames: set mask.top_fraction = 0",
        ));
    }
    let run::Prepared {
        config,
        splits,
        shape,
        network,
    } = run::prepare(config, datasets, out_dir, &opts, unpaired_samples)?;
    let card = ModelCard {
        kind: ModelKind::CycleGan,
        action_space: shape.action_space,
        mask: config.mask,
        normalization: Normalization::handoff(),
        inverse_model: None,
        policy: None,
        cyclegan: Some(network.clone()),
    };
    let task = CycleGanTask::new(&network.sizes, config.shift);
    let plan = run::RunPlan {
        config: &config,
        card,
        data: datasets,
    };
    run::execute(
        plan,
        &task,
        |device| network.network.init(device),
        &splits,
        out_dir,
        &opts,
    )
}

/// A trained human-to-robot generator loaded from its run folder.
pub struct Translator {
    model: CycleGan,
    device: Device,
}

/// Frames translated per forward pass.
const TRANSLATE_BATCH: usize = 16;

impl Translator {
    /// Loads `model.toml` and `model.safetensors` of the CycleGAN run folder `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self> {
        let run = RunDir::new(run_dir);
        let card = ModelCard::read(run_dir, ModelKind::CycleGan)?;
        let resolved = card.cyclegan.ok_or_else(|| LearnError::MissingRunFile {
            run: run_dir.to_path_buf(),
            file: "model.toml: [cyclegan]".into(),
        })?;
        let device = crate::inference_device();
        let model = load_weights(resolved.network.init(&device), &run.weights())?;
        Ok(Translator { model, device })
    }

    /// Human frames translated into the robot domain.
    pub fn translate(&self, frames: &[&Frame]) -> Result<Vec<Frame>> {
        let mut out = Vec::with_capacity(frames.len());
        for chunk in frames.chunks(TRANSLATE_BATCH) {
            let images = gan_images(chunk, &vec![Shift::NONE; chunk.len()], &self.device);
            out.extend(to_frames(self.model.human_to_robot.forward(images))?);
        }
        Ok(out)
    }

    /// A copy of the human dataset `human` with every frame translated (metadata, grasp states
    /// and any ground truth unchanged).
    pub fn translate_dataset(&self, human: &Dataset) -> Result<Dataset> {
        if human.info.embodiment != Embodiment::Human {
            return Err(LearnError::NotHumanData {
                reason: format!("its embodiment is {:?}", human.info.embodiment),
            });
        }
        let mut translated = human.clone();
        for episode in &mut translated.episodes {
            let frames: Vec<&Frame> = episode.steps.iter().map(|s| &s.observation.image).collect();
            let done = self.translate(&frames)?;
            for (step, frame) in episode.steps.iter_mut().zip(done) {
                step.observation.image = frame;
            }
        }
        Ok(translated)
    }
}

/// The contact sheet of a translation: one row per sampled step, spread over the episodes and
/// their phases, each row the human frame | its translation | the human frame masked as the
/// paper's method sees it (`mask`), so a person can judge where the translation succeeds.
pub fn translation_sheet(
    human: &Dataset,
    translated: &Dataset,
    mask: &MaskSpec,
    rows: usize,
) -> Result<Frame> {
    let picks = sample_steps(human, rows);
    let rows: Vec<Vec<Frame>> = picks
        .into_iter()
        .map(|(e, t)| {
            let original = &human.episodes[e].steps[t].observation.image;
            let after = &translated.episodes[e].steps[t].observation.image;
            vec![original.clone(), after.clone(), mask.apply(original)]
        })
        .collect();
    Ok(handoff_core::media::contact_sheet(&rows, 2)?)
}

/// Up to `n` (episode, step) picks, episodes evenly spaced, each at a quarter, half or three
/// quarters of its length in turn.
fn sample_steps(data: &Dataset, n: usize) -> Vec<(usize, usize)> {
    let episodes: Vec<usize> = (0..data.episodes.len())
        .filter(|&e| !data.episodes[e].steps.is_empty())
        .collect();
    if episodes.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|k| {
            let e = episodes[k * episodes.len() / n];
            let len = data.episodes[e].steps.len();
            (e, (len * (k % 3 + 1) / 4).min(len - 1))
        })
        .collect()
}
