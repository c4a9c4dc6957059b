//! Training samples assembled from datasets (frames stay `u8` in memory, borrowed), the split
//! by episode, and batch tensors (mask + normalize + shift per batch).
use crate::config::HumanPace;
use crate::error::{LearnError, Result};
use burn::prelude::*;
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{ActionSpace, Dataset, Embodiment, EpisodeKind, Frame};
use handoff_vision::{prepare_into, prepare_pair_into, MaskSpec, Shift, ShiftSpec};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One inverse-model transition: `(o_t, o_{t+1}) -> a_t`.
#[derive(Clone, Debug)]
pub struct IdmSample<'a> {
    /// Frame at t.
    pub first: &'a Frame,
    /// Frame at t + 1.
    pub second: &'a Frame,
    /// Action at t.
    pub action: Vec<f32>,
}

/// One behavioral-cloning sample: `(o_t, s_t) -> a_t`.
#[derive(Clone, Debug)]
pub struct BcSample<'a> {
    /// Frame at t.
    pub image: &'a Frame,
    /// Grasp state at t (-1 closed, +1 open), as recorded in the observation.
    pub grasp_state: f32,
    /// Action at t (recorded for robot demos, inferred for labeled human demos).
    pub action: Vec<f32>,
    /// Whether it comes from a human dataset (else a robot's).
    pub human: bool,
}

/// Training and validation samples.
#[derive(Clone, Debug)]
pub struct Splits<S> {
    /// Samples to train on.
    pub train: Vec<S>,
    /// Held-out samples (whole episodes, unless `split` says otherwise).
    pub val: Vec<S>,
    /// How the validation samples were chosen.
    pub split: SplitKind,
    /// Episodes that yield no sample (one frame, or no action), left out of both splits.
    pub skipped_episodes: usize,
    /// What a person should know about the split (e.g. why it is not by episode).
    pub warnings: Vec<String>,
}

/// How validation samples were held out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitKind {
    /// Whole episodes (the normal case).
    #[default]
    Episodes,
    /// Single samples: too few episodes to hold whole ones out (validation is optimistic).
    Samples,
}

/// What the samples have in common: image size and action space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataShape {
    /// `[height, width]` of every frame.
    pub image_size: [usize; 2],
    /// Action space of every dataset.
    pub action_space: ActionSpace,
}

/// Episode ids (dataset, episode) of `ids` held out for validation: a seeded shuffle,
/// `ceil(fraction * n)` episodes, at most `n - 1`.
pub fn held_out_episodes(ids: &[(usize, usize)], fraction: f32, seed: u64) -> Vec<(usize, usize)> {
    let mut ids = ids.to_vec();
    let count = ((fraction * ids.len() as f32).ceil() as usize).min(ids.len().saturating_sub(1));
    ids.shuffle(&mut split_rng(seed));
    ids.truncate(count);
    ids
}

fn split_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, SeedStream::ValidationSplit))
}

/// The samples of one episode.
pub(crate) struct EpisodeSamples<S> {
    /// (dataset, episode).
    pub id: (usize, usize),
    /// Its samples.
    pub samples: Vec<S>,
}

/// The smallest share of the samples an episode split must leave for training: half of what
/// `1 - fraction` asks for (with two or more episodes of similar length this always holds).
fn train_floor(total: usize, fraction: f32) -> usize {
    (((1.0 - fraction) * total as f32 / 2.0).ceil() as usize).max(1)
}

/// Splits by episode ([`held_out_episodes`] over the episodes that yield samples); when that
/// holds out no episode, or leaves fewer than [`train_floor`] samples for training, splits by
/// sample instead, with a warning. `what` names the samples in errors.
pub(crate) fn split<S>(
    episodes: Vec<EpisodeSamples<S>>,
    skipped: usize,
    fraction: f32,
    seed: u64,
    what: &str,
) -> Result<Splits<S>> {
    let total: usize = episodes.iter().map(|e| e.samples.len()).sum();
    if total == 0 {
        return Err(LearnError::NoSamples {
            what: format!("{what} ({skipped} episodes without one)"),
        });
    }
    let ids: Vec<(usize, usize)> = episodes.iter().map(|e| e.id).collect();
    let val = held_out_episodes(&ids, fraction, seed);
    let mut splits = Splits {
        train: Vec::new(),
        val: Vec::new(),
        split: SplitKind::Episodes,
        skipped_episodes: skipped,
        warnings: Vec::new(),
    };
    if fraction > 0.0 && val.is_empty() {
        return Ok(split_by_sample(episodes, splits, fraction, seed));
    }
    let in_val: Vec<bool> = ids.iter().map(|id| val.contains(id)).collect();
    let train_count: usize = episodes
        .iter()
        .zip(&in_val)
        .filter(|(_, v)| !**v)
        .map(|(e, _)| e.samples.len())
        .sum();
    if train_count < train_floor(total, fraction) {
        return Ok(split_by_sample(episodes, splits, fraction, seed));
    }
    for (episode, held) in episodes.into_iter().zip(in_val) {
        let target = if held {
            &mut splits.val
        } else {
            &mut splits.train
        };
        target.extend(episode.samples);
    }
    Ok(splits)
}

/// Holds out `ceil(fraction * n)` single samples (at most `n - 1`), chosen by a seeded shuffle.
fn split_by_sample<S>(
    episodes: Vec<EpisodeSamples<S>>,
    mut splits: Splits<S>,
    fraction: f32,
    seed: u64,
) -> Splits<S> {
    let episode_count = episodes.len();
    let samples: Vec<S> = episodes.into_iter().flat_map(|e| e.samples).collect();
    let n = samples.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut split_rng(seed));
    let count = ((fraction * n as f32).ceil() as usize).min(n - 1);
    let mut held = vec![false; n];
    order[..count].iter().for_each(|&i| held[i] = true);
    for (sample, held) in samples.into_iter().zip(held) {
        let target = if held {
            &mut splits.val
        } else {
            &mut splits.train
        };
        target.push(sample);
    }
    splits.split = SplitKind::Samples;
    splits.warnings.push(format!(
        "validation split by sample, not by episode: {episode_count} episode(s) with {n} samples are \
         too few to hold out whole episodes and keep at least {} samples for training; held-out \
         samples neighbour training samples, so the validation loss is optimistic",
        train_floor(n, fraction)
    ));
    splits
}

/// Checks that all datasets share one action space and frame size.
pub fn data_shape(datasets: &[&Dataset]) -> Result<DataShape> {
    let (image_size, action_space) = frame_size(datasets)?;
    for (d, ds) in datasets.iter().enumerate() {
        if ds.info.action_space != action_space {
            return Err(data_error(
                d,
                0,
                0,
                format!(
                    "action space {:?} differs from {action_space:?}",
                    ds.info.action_space
                ),
            ));
        }
    }
    Ok(DataShape {
        image_size,
        action_space,
    })
}

/// The `[height, width]` every frame of every dataset must have (the first dataset's first
/// frame's), checked, and the first dataset's action space.
pub(crate) fn frame_size(datasets: &[&Dataset]) -> Result<([usize; 2], ActionSpace)> {
    let first = datasets.first().ok_or_else(|| LearnError::NoSamples {
        what: "datasets".into(),
    })?;
    let frame = first.episodes.iter().flat_map(|e| e.steps.first()).next();
    let frame = frame.ok_or_else(|| LearnError::NoSamples {
        what: "frames".into(),
    })?;
    let size = (
        frame.observation.image.height(),
        frame.observation.image.width(),
    );
    for (d, ds) in datasets.iter().enumerate() {
        check_frames(d, ds, size)?;
    }
    Ok(([size.0 as usize, size.1 as usize], first.info.action_space))
}

fn check_frames(d: usize, ds: &Dataset, size: (u32, u32)) -> Result<()> {
    for (e, ep) in ds.episodes.iter().enumerate() {
        for (t, step) in ep.steps.iter().enumerate() {
            let img = &step.observation.image;
            if (img.height(), img.width()) != size {
                return Err(data_error(
                    d,
                    e,
                    t,
                    format!(
                        "frame is {}x{}, expected {}x{}",
                        img.width(),
                        img.height(),
                        size.1,
                        size.0
                    ),
                ));
            }
        }
    }
    Ok(())
}

pub(crate) fn data_error(
    dataset: usize,
    episode: usize,
    step: usize,
    reason: String,
) -> LearnError {
    LearnError::Data {
        dataset,
        episode,
        step,
        reason,
    }
}

fn checked_action(
    d: usize,
    e: usize,
    t: usize,
    action: &handoff_core::Action,
    space: ActionSpace,
) -> Result<Vec<f32>> {
    let v = action.to_vec();
    if v.len() != space.dim() || v.iter().any(|x| !x.is_finite()) {
        return Err(data_error(
            d,
            e,
            t,
            format!("action {v:?} does not fit {space:?}"),
        ));
    }
    Ok(v)
}

/// Inverse-model transitions from consecutive steps of labeled episodes (steps without an
/// action are skipped; episodes without a transition, such as one-frame episodes, are counted
/// in [`Splits::skipped_episodes`]). `true_action` is never read.
pub fn idm_samples<'a>(
    play: &[&'a Dataset],
    fraction: f32,
    seed: u64,
) -> Result<(Splits<IdmSample<'a>>, DataShape)> {
    let shape = data_shape(play)?;
    let (episodes, skipped) = per_episode(play, |d, e, ep| {
        let mut samples = Vec::new();
        for (t, pair) in ep.steps.windows(2).enumerate() {
            let Some(action) = &pair[0].action else {
                continue;
            };
            let action = checked_action(d, e, t, action, shape.action_space)?;
            samples.push(IdmSample {
                first: &pair[0].observation.image,
                second: &pair[1].observation.image,
                action,
            });
        }
        Ok(samples)
    })?;
    let splits = split(
        episodes,
        skipped,
        fraction,
        seed,
        "labeled transitions for training",
    )?;
    Ok((splits, shape))
}

/// BC samples from every labeled step (robot demos and labeled human demos alike); the grasp
/// state is the one recorded in the observation. Episodes without a labeled step are counted in
/// [`Splits::skipped_episodes`]. `true_action` is never read.
pub fn bc_samples<'a>(
    datasets: &[&'a Dataset],
    fraction: f32,
    seed: u64,
) -> Result<(Splits<BcSample<'a>>, DataShape)> {
    bc_samples_paced(datasets, fraction, seed, HumanPace::AsLabeled)
}

/// [`bc_samples`] with the human demos' motion paced as `pace` says; the factors, or why none
/// apply, are in [`Splits::warnings`].
pub fn bc_samples_paced<'a>(
    datasets: &[&'a Dataset],
    fraction: f32,
    seed: u64,
    pace: HumanPace,
) -> Result<(Splits<BcSample<'a>>, DataShape)> {
    let shape = data_shape(datasets)?;
    let any_human = datasets.iter().any(|d| is_human(d));
    let (pacing, note) = match pace {
        HumanPace::AsLabeled => (None, None),
        HumanPace::MatchRobot if !any_human => (None, None),
        HumanPace::MatchRobot => match Pacing::of(datasets) {
            Some(pacing) => {
                let note = pacing.describe();
                (Some(pacing), note)
            }
            None => (None, Some(NO_PACE.to_string())),
        },
    };
    let (episodes, skipped) = per_episode(datasets, |d, e, ep| {
        let mut samples = Vec::new();
        let human = is_human(datasets[d]);
        let factor = pacing.as_ref().and_then(|p| p.factor(d, e));
        for (t, step) in ep.steps.iter().enumerate() {
            let Some(action) = &step.action else { continue };
            let mut action = checked_action(d, e, t, action, shape.action_space)?;
            if let Some(factor) = factor {
                scale_motion(&mut action, factor);
            }
            let grasp_state = step.observation.grasp_state;
            if !grasp_state.is_finite() {
                return Err(data_error(d, e, t, "grasp state is not finite".into()));
            }
            samples.push(BcSample {
                image: &step.observation.image,
                grasp_state,
                action,
                human,
            });
        }
        Ok(samples)
    })?;
    let mut splits = split(
        episodes,
        skipped,
        fraction,
        seed,
        "labeled steps for training",
    )?;
    splits.warnings.extend(note);
    Ok((splits, shape))
}

const NO_PACE: &str = "human_pace = \"match_robot\" left the labels as they are: it needs \
    robot demos that move";

/// Steps moving less than this (largest motion component, action units) do not count towards a
/// demonstrator's pace: a squeeze or a pause is no slower a move, only none.
const MOVING: f32 = 0.05;

/// The robot demos' pace and, per human episode, the factor that brings its motion to it.
#[derive(Clone, Debug, PartialEq)]
pub struct Pacing {
    /// Mean speed (largest motion component) of the robot demos' moving steps.
    pub robot_speed: f32,
    /// `factors[d][e]`: what episode `e` of dataset `d` is multiplied by; none for robot data
    /// and for a human episode without a moving step.
    pub factors: Vec<Vec<Option<f32>>>,
}

impl Pacing {
    /// The pacing of `datasets`: `None` without a moving robot demo step (robot play does not
    /// count: its pace is the play generator's, not the expert's).
    pub fn of(datasets: &[&Dataset]) -> Option<Pacing> {
        let robot_demos = datasets
            .iter()
            .filter(|d| !is_human(d) && d.info.kind == EpisodeKind::Demo);
        let robot_speed = mean_speed(robot_demos.flat_map(|d| d.episodes.iter()))?;
        let factors = datasets
            .iter()
            .map(|d| {
                let of = |e: &handoff_core::Episode| {
                    mean_speed(std::iter::once(e)).map(|speed| robot_speed / speed)
                };
                match is_human(d) {
                    true => d.episodes.iter().map(of).collect(),
                    false => vec![None; d.episodes.len()],
                }
            })
            .collect();
        Some(Pacing {
            robot_speed,
            factors,
        })
    }

    /// The factor of episode `e` of dataset `d`.
    pub fn factor(&self, d: usize, e: usize) -> Option<f32> {
        self.factors.get(d)?.get(e).copied().flatten()
    }

    /// What the run's summary says about it: `None` when no episode was scaled.
    fn describe(&self) -> Option<String> {
        let mut all: Vec<f32> = self.factors.iter().flatten().flatten().copied().collect();
        all.sort_by(f32::total_cmp);
        let (first, last) = (all.first()?, all.last()?);
        Some(format!(
            "human demos' motion labels scaled per episode to the robot demos' pace (mean speed \
             of moving steps {:.2}): {} episodes, factors {first:.2}-{last:.2}, median {:.2}",
            self.robot_speed,
            all.len(),
            all[all.len() / 2]
        ))
    }
}

/// Scales every motion component (all but the gripper, last) by `factor`, clamped to [-1, 1].
fn scale_motion(action: &mut [f32], factor: f32) {
    let motion = action.len().saturating_sub(1);
    for v in &mut action[..motion] {
        *v = (*v * factor).clamp(-1.0, 1.0);
    }
}

fn is_human(d: &Dataset) -> bool {
    d.info.embodiment == Embodiment::Human
}

/// Mean largest motion component over the labeled steps of `episodes` that move at least
/// [`MOVING`]; `None` if none does.
fn mean_speed<'a>(episodes: impl Iterator<Item = &'a handoff_core::Episode>) -> Option<f32> {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for action in episodes.flat_map(|e| e.steps.iter().filter_map(|s| s.action.as_ref())) {
        let motion = action
            .delta_position
            .iter()
            .chain(action.delta_rotation.iter().flatten());
        let speed = motion.fold(0.0f32, |m, x| m.max(x.abs()));
        if speed.is_finite() && speed >= MOVING {
            sum += speed as f64;
            n += 1;
        }
    }
    (n > 0).then(|| (sum / n as f64) as f32)
}

/// The samples of every episode that yields any, and how many episodes yield none.
fn per_episode<'a, S>(
    datasets: &[&'a Dataset],
    samples_of: impl Fn(usize, usize, &'a handoff_core::Episode) -> Result<Vec<S>>,
) -> Result<(Vec<EpisodeSamples<S>>, usize)> {
    let mut episodes = Vec::new();
    let mut skipped = 0;
    for (d, &ds) in datasets.iter().enumerate() {
        for (e, ep) in ds.episodes.iter().enumerate() {
            let samples = samples_of(d, e, ep)?;
            match samples.is_empty() {
                true => skipped += 1,
                false => episodes.push(EpisodeSamples {
                    id: (d, e),
                    samples,
                }),
            }
        }
    }
    Ok((episodes, skipped))
}

/// One random shift per sample of a batch of `n` while training (`rng`), none for validation.
pub fn batch_shifts(spec: &ShiftSpec, n: usize, rng: Option<&mut ChaCha8Rng>) -> Vec<Shift> {
    match rng {
        Some(rng) => (0..n).map(|_| spec.sample(rng)).collect(),
        None => vec![Shift::NONE; n],
    }
}

/// Early-fused, masked, normalized (and shifted) pairs.
///
/// # Shapes
/// - output: `[batch, 6, h, w]`
pub fn pair_tensor(
    pairs: &[(&Frame, &Frame)],
    mask: &MaskSpec,
    shifts: &[Shift],
    device: &Device,
) -> Tensor<4> {
    let (h, w) = frame_hw(pairs.first().map(|p| p.0));
    let per = 6 * h * w;
    let mut buf = vec![0.0f32; pairs.len() * per];
    // One sample per task on the training thread pool, which would otherwise wait.
    buf.par_chunks_mut(per.max(1))
        .zip(pairs)
        .zip(shifts)
        .for_each(|((chunk, (a, b)), shift)| prepare_pair_into(a, b, mask, *shift, chunk));
    Tensor::from_data(TensorData::new(buf, [pairs.len(), 6, h, w]), device)
}

/// Masked, normalized (and shifted) single images.
///
/// # Shapes
/// - output: `[batch, 3, h, w]`
pub fn image_tensor(
    frames: &[&Frame],
    mask: &MaskSpec,
    shifts: &[Shift],
    device: &Device,
) -> Tensor<4> {
    let (h, w) = frame_hw(frames.first().copied());
    let per = 3 * h * w;
    let mut buf = vec![0.0f32; frames.len() * per];
    buf.par_chunks_mut(per.max(1))
        .zip(frames)
        .zip(shifts)
        .for_each(|((chunk, frame), shift)| prepare_into(frame, mask, *shift, chunk));
    Tensor::from_data(TensorData::new(buf, [frames.len(), 3, h, w]), device)
}

/// Stacks rows of equal length into a `[rows, cols]` tensor.
pub fn rows_tensor(rows: &[&[f32]], cols: usize, device: &Device) -> Tensor<2> {
    let buf: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    Tensor::from_data(TensorData::new(buf, [rows.len(), cols]), device)
}

fn frame_hw(frame: Option<&Frame>) -> (usize, usize) {
    frame.map_or((0, 0), |f| (f.height() as usize, f.width() as usize))
}

/// Reads a `[rows, cols]` tensor back into rows.
pub fn tensor_rows(t: Tensor<2>) -> Result<Vec<Vec<f32>>> {
    let [_, cols] = t.dims();
    let values = t
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Output {
            what: "tensor".into(),
            reason: format!("{e:?}"),
        })?;
    Ok(values.chunks(cols.max(1)).map(<[f32]>::to_vec).collect())
}
