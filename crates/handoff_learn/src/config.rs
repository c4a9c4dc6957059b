//! Training configs as read from TOML (`configs/idm/*.toml`, `configs/bc/*.toml`), their
//! validation, and the presets shipped with the repository.
//!
//! Two stages: these file configs hold what a person chooses; [`crate::nets`] configs are the
//! resolved networks (sizes plus what the dataset says: image size, action dimension), written
//! into every run folder as `model.toml`.
use crate::error::{LearnError, Result};
use crate::nets::bc::BcPolicyConfig;
use crate::nets::encoder::{EncoderConfig, KERNEL};
use crate::nets::idm::InverseModelConfig;
use handoff_vision::{MaskSpec, ShiftSpec};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Optimization settings shared by both networks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Adam learning rate (Adam betas 0.9/0.999, epsilon 1e-8 as in PyTorch).
    pub learning_rate: f64,
    /// Samples per step (at least 2: batch norm needs a batch).
    pub batch_size: usize,
    /// Optimizer steps.
    pub steps: usize,
    /// Fraction of the episodes held out for validation (split by episode).
    pub validation_fraction: f32,
    /// Steps between validation passes (and `metrics.csv` rows). A pass looks at an evenly
    /// spaced subset of the held-out samples: at most 1,024 and at most a quarter of the samples
    /// trained on between two passes (`train::validation_samples`).
    pub validate_every: usize,
    /// Steps between checkpoints (a checkpoint is also written at the end).
    pub checkpoint_every: usize,
    /// Seed of weight initialization, batch sampling, augmentation and the split.
    pub seed: u64,
    /// Adam's first-moment decay β1 (none: PyTorch's 0.9; the CycleGAN reference uses 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam_beta1: Option<f64>,
    /// Share of the steps, at the end, over which the learning rate falls linearly toward zero
    /// (the CycleGAN reference: 0.5); none: constant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decay_fraction: Option<f32>,
    /// Decay of an exponential moving average of the weights (batch-norm statistics included,
    /// warmed up as `min(decay, (1 + t) / (10 + t))` after step `t`: [`crate::ema`]), updated
    /// after every step; validation and the saved model use the average, and the checkpoint
    /// keeps it beside the training weights. None: the last step's weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ema_decay: Option<f32>,
}

impl TrainConfig {
    fn validate(&self, min_batch: usize) -> Result<()> {
        check(
            self.learning_rate.is_finite() && self.learning_rate > 0.0,
            "train.learning_rate",
            "must be > 0",
        )?;
        check(
            self.batch_size >= min_batch,
            "train.batch_size",
            format!("must be at least {min_batch} for this network"),
        )?;
        if let Some(b) = self.adam_beta1 {
            check_below_one(b, "train.adam_beta1")?;
        }
        if let Some(f) = self.decay_fraction {
            check(
                f.is_finite() && (0.0..=1.0).contains(&f),
                "train.decay_fraction",
                "must be within [0, 1]",
            )?;
        }
        if let Some(d) = self.ema_decay {
            check_below_one(d.into(), "train.ema_decay")?;
        }
        check(self.steps >= 1, "train.steps", "must be at least 1")?;
        check_below_one(self.validation_fraction.into(), "train.validation_fraction")?;
        check(
            self.validate_every >= 1,
            "train.validate_every",
            "must be at least 1",
        )?;
        check(
            self.checkpoint_every >= 1,
            "train.checkpoint_every",
            "must be at least 1",
        )
    }

    /// The learning rate of optimizer step `step` (0-based): constant, then, with
    /// `decay_fraction`, falling linearly over the last steps as the CycleGAN reference's
    /// `1 - max(0, step + 1 - start) / (decay_steps + 1)`.
    pub fn learning_rate_at(&self, step: usize) -> f64 {
        let Some(fraction) = self.decay_fraction else {
            return self.learning_rate;
        };
        let decay_steps = (fraction as f64 * self.steps as f64).round() as usize;
        let start = self.steps - decay_steps.min(self.steps);
        let past = (step + 1).saturating_sub(start);
        self.learning_rate * (1.0 - past as f64 / (decay_steps + 1) as f64).max(0.0)
    }
}

/// Sizes of an encoder as chosen in a config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderSizes {
    /// Filters of every conv layer.
    pub filters: usize,
    /// Stride of each conv layer (the number of entries is the number of conv layers).
    pub strides: Vec<usize>,
    /// Width of the first feed-forward layer.
    pub hidden: usize,
    /// Width of the latent embedding (second feed-forward layer).
    pub latent: usize,
}

impl EncoderSizes {
    /// Checks every field; `prefix` is where the sizes sit in the file (e.g. `network`).
    pub fn validate_at(&self, prefix: &str) -> Result<()> {
        let field = |f: &str| format!("{prefix}.{f}");
        check(self.filters >= 1, &field("filters"), "must be at least 1")?;
        check(
            !self.strides.is_empty(),
            &field("strides"),
            "needs at least one conv layer",
        )?;
        check(
            self.strides.iter().all(|&s| s >= 1),
            &field("strides"),
            "strides must be at least 1",
        )?;
        check(self.hidden >= 1, &field("hidden"), "must be at least 1")?;
        check(self.latent >= 1, &field("latent"), "must be at least 1")
    }

    /// The resolved encoder for images of `image_size` with `in_channels` channels; refuses a
    /// conv stack in which a layer's input is smaller than its kernel, naming the layer and
    /// every size (`prefix`: where the sizes sit in the file).
    pub fn resolve_encoder(
        &self,
        prefix: &str,
        in_channels: usize,
        image_size: [usize; 2],
    ) -> Result<EncoderConfig> {
        check_conv_stack(&format!("{prefix}.strides"), image_size, &self.strides)?;
        Ok(EncoderConfig {
            in_channels,
            image_size,
            filters: self.filters,
            strides: self.strides.clone(),
            hidden: self.hidden,
            latent: self.latent,
        })
    }
}

/// Follows the image through the conv stack; the first layer whose input is smaller than
/// its kernel is an error listing the sizes up to it.
fn check_conv_stack(field: &str, image_size: [usize; 2], strides: &[usize]) -> Result<()> {
    let mut size = image_size;
    let mut sizes = vec![format!("{}x{}", size[0], size[1])];
    for (layer, &stride) in strides.iter().enumerate() {
        if size.iter().any(|&n| n < KERNEL) {
            return Err(LearnError::config(
                field,
                format!(
                    "conv layer {} of {} (stride {stride}) gets a {}x{} input, smaller than its \
                     {KERNEL}x{KERNEL} kernel (sizes through the stack: {}); use smaller strides \
                     or fewer layers",
                    layer + 1,
                    strides.len(),
                    size[0],
                    size[1],
                    sizes.join(" -> ")
                ),
            ));
        }
        size = size.map(|n| (n - KERNEL) / stride + 1);
        sizes.push(format!("{}x{}", size[0], size[1]));
    }
    Ok(())
}

/// Policy network sizes as chosen in a config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcSizes {
    /// The image encoder.
    pub encoder: EncoderSizes,
    /// Width of both head layers.
    pub head: usize,
    /// Whether the grasp state is an input (false: the no-grasp-state ablation).
    pub grasp_state: bool,
}

/// A training config file (`configs/idm/*.toml` with [`EncoderSizes`] as the network,
/// `configs/bc/*.toml` with [`BcSizes`]): the network sizes, the optimization, the mask and
/// the augmentation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFileConfig<N> {
    /// Network sizes (the inverse model's input is the 6-channel fused pair).
    pub network: N,
    /// Optimization.
    pub train: TrainConfig,
    /// The fixed mask (top_fraction 0 is the no-mask ablation); a policy trained on labeled
    /// human data must use the inverse model's mask.
    pub mask: MaskSpec,
    /// Random-shift augmentation.
    pub shift: ShiftSpec,
    /// How the human demos' labeled motion is paced against the robot demos' (BC only).
    #[serde(default, skip_serializing_if = "HumanPace::is_as_labeled")]
    pub human_pace: HumanPace,
    /// What a BC policy's training minimises (BC only).
    #[serde(default, skip_serializing_if = "BcObjective::is_gaussian_nll")]
    pub objective: BcObjective,
    /// The share of each batch, on average, drawn from robot data when a BC policy trains on
    /// robot and human data together (BC only; within (0, 1)). Absent: every sample is as
    /// likely as any other, as in the paper, so the larger or slower source dominates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_share: Option<f32>,
}

/// What a BC policy's training minimises. Either way the policy acts with the Gaussian's mean.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BcObjective {
    /// The negative log-likelihood of the demonstrated action under the predicted diagonal
    /// Gaussian (mean and standard deviation trained together).
    #[default]
    GaussianNll,
    /// The squared error of the Gaussian's mean, summed over action components (the standard
    /// deviation is not trained and nothing reads it). The likelihood weights each sample's
    /// error by the inverse of the variance the network predicts for it, so the samples it
    /// finds hard (a masked view that looks the same before and after a decision) count
    /// least; the squared error weights every sample alike.
    MeanSquaredError,
}

impl BcObjective {
    fn is_gaussian_nll(&self) -> bool {
        *self == BcObjective::GaussianNll
    }
}

/// How a BC policy takes the pace of the labeled human demos.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HumanPace {
    /// The labels as the inverse model inferred them (the paper's method).
    #[default]
    AsLabeled,
    /// Each human demo's motion labels (translation and rotation) scaled by one factor, so that
    /// their mean speed over moving steps is the robot demos' (clamped to the action range): a
    /// person moving at half the robot expert's pace otherwise teaches the policy half-speed
    /// moves wherever the image does not tell the two apart, and an episode whose labels the
    /// inverse model shrank (a uniform surface shows little motion) is brought back with it
    /// ([`crate::data::Pacing`]).
    MatchRobot,
}

impl HumanPace {
    fn is_as_labeled(&self) -> bool {
        *self == HumanPace::AsLabeled
    }
}

/// Everything needed to train an inverse model (`configs/idm/*.toml`).
pub type IdmTrainConfig = TrainFileConfig<EncoderSizes>;

/// Everything needed to train a BC policy (`configs/bc/*.toml`).
pub type BcTrainConfig = TrainFileConfig<BcSizes>;

/// The network part of a [`TrainFileConfig`]: how to check it and resolve it against the data.
pub trait NetworkSizes: Clone + std::fmt::Debug + PartialEq + Serialize + DeserializeOwned {
    /// The resolved network (written into `model.toml`).
    type Network;

    /// The text of a shipped preset (`configs/<kind>/<name>.toml`).
    fn preset_text(preset: Preset) -> &'static str;

    /// Names the preset in errors (e.g. `configs/idm (preset)`).
    fn preset_origin() -> &'static str;

    /// Checks every field (as found under `[network]`).
    fn validate(&self) -> Result<()>;

    /// The resolved network for the data's image size and action dimension.
    fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<Self::Network>;

    /// What training holds per sample and in all (for the memory estimate).
    fn memory(network: &Self::Network) -> Memory;

    /// The smallest batch the network trains on (batch norm needs two samples).
    fn min_batch() -> usize {
        2
    }

    /// Whether the network trains on labeled human demos (the BC policy).
    fn trains_on_labels() -> bool {
        false
    }

    /// Initializes every weight as a pure function of `seed`.
    fn initialize<M: burn::module::Module>(model: M, seed: u64) -> M {
        crate::nets::seeded_init(model, seed)
    }
}

/// A training run's size for the memory estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Memory {
    /// Floats one sample keeps for the backward pass.
    pub activation_floats_per_sample: usize,
    /// Trainable parameters.
    pub parameters: usize,
}

impl Memory {
    /// The estimate of an image encoder.
    pub fn of_encoder(encoder: &EncoderConfig) -> Self {
        Memory {
            activation_floats_per_sample: encoder.activation_floats_per_sample(),
            parameters: encoder.parameter_count(),
        }
    }
}

impl NetworkSizes for EncoderSizes {
    type Network = InverseModelConfig;

    fn preset_text(preset: Preset) -> &'static str {
        match preset {
            Preset::Paper => include_str!("../../../configs/idm/paper.toml"),
            Preset::Cpu => include_str!("../../../configs/idm/cpu.toml"),
        }
    }

    fn preset_origin() -> &'static str {
        "configs/idm (preset)"
    }

    fn validate(&self) -> Result<()> {
        self.validate_at("network")
    }

    fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<InverseModelConfig> {
        Ok(InverseModelConfig {
            encoder: self.resolve_encoder("network", 6, image_size)?,
            action_dim,
        })
    }

    fn memory(network: &InverseModelConfig) -> Memory {
        Memory::of_encoder(&network.encoder)
    }
}

impl NetworkSizes for BcSizes {
    type Network = BcPolicyConfig;

    fn preset_text(preset: Preset) -> &'static str {
        match preset {
            Preset::Paper => include_str!("../../../configs/bc/paper.toml"),
            Preset::Cpu => include_str!("../../../configs/bc/cpu.toml"),
        }
    }

    fn preset_origin() -> &'static str {
        "configs/bc (preset)"
    }

    fn trains_on_labels() -> bool {
        true
    }

    fn validate(&self) -> Result<()> {
        self.encoder.validate_at("network.encoder")?;
        check(self.head >= 1, "network.head", "must be at least 1")
    }

    fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<BcPolicyConfig> {
        Ok(BcPolicyConfig {
            encoder: self
                .encoder
                .resolve_encoder("network.encoder", 3, image_size)?,
            head: self.head,
            grasp_state: self.grasp_state,
            action_dim,
        })
    }

    fn memory(network: &BcPolicyConfig) -> Memory {
        Memory::of_encoder(&network.encoder)
    }
}

/// The presets shipped in `configs/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// The paper's sizes (`paper.toml`).
    Paper,
    /// Small sizes that train on two CPU cores in minutes (`cpu.toml`).
    Cpu,
}

impl Preset {
    /// Parses a preset name (`paper` or `cpu`).
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Preset::Paper),
            "cpu" => Ok(Preset::Cpu),
            other => Err(LearnError::config(
                "preset",
                format!("unknown preset `{other}` (paper, cpu)"),
            )),
        }
    }
}

impl<N: NetworkSizes> TrainFileConfig<N> {
    /// Reads and validates a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        read_toml(path).and_then(Self::validated)
    }

    /// A shipped preset (the same text as the file in `configs/`).
    pub fn preset(preset: Preset) -> Result<Self> {
        parse_toml(N::preset_text(preset), Path::new(N::preset_origin())).and_then(Self::validated)
    }

    fn validated(self) -> Result<Self> {
        self.validate().map(|()| self)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        self.train.validate(N::min_batch())?;
        self.mask.validated()?;
        self.shift.validated()?;
        check(
            self.human_pace.is_as_labeled() || N::trains_on_labels(),
            "human_pace",
            "only a BC policy trains on the human demos' labels",
        )?;
        check(
            self.objective.is_gaussian_nll() || N::trains_on_labels(),
            "objective",
            "only a BC policy has a choice of objective (the inverse model trains with L1)",
        )?;
        check(
            self.robot_share.is_none() || N::trains_on_labels(),
            "robot_share",
            "only a BC policy trains on robot and human data together",
        )?;
        check(
            self.robot_share
                .is_none_or(|s| s.is_finite() && s > 0.0 && s < 1.0),
            "robot_share",
            "must lie strictly between 0 and 1",
        )
    }

    /// The resolved network for the data's image size and action dimension.
    pub fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<N::Network> {
        self.network.resolve(image_size, action_dim)
    }
}

/// Refuses `value` unless it is finite and within [0, 1).
fn check_below_one(value: f64, field: &str) -> Result<()> {
    check(
        value.is_finite() && (0.0..1.0).contains(&value),
        field,
        "must be within [0, 1)",
    )
}

fn check(ok: bool, field: &str, reason: impl Into<String>) -> Result<()> {
    match ok {
        true => Ok(()),
        false => Err(LearnError::config(field, reason)),
    }
}

/// Reads a TOML file into `T`.
pub(crate) fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
    parse_toml(&text, path)
}

fn parse_toml<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    toml::from_str(text).map_err(|e| LearnError::TomlRead {
        path: path.to_path_buf(),
        source: Box::new(e),
    })
}

/// Writes `value` as TOML to `path`.
pub(crate) fn write_toml<T: Serialize>(value: &T, path: &Path) -> Result<()> {
    let text = toml::to_string_pretty(value).map_err(|e| LearnError::TomlWrite {
        path: path.to_path_buf(),
        source: e,
    })?;
    std::fs::write(path, text).map_err(|e| LearnError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_in_configs_parse_and_validate() {
        for preset in [Preset::Paper, Preset::Cpu] {
            IdmTrainConfig::preset(preset).unwrap();
            BcTrainConfig::preset(preset).unwrap();
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for name in ["paper", "cpu"] {
            IdmTrainConfig::from_toml_file(&root.join(format!("idm/{name}.toml"))).unwrap();
            BcTrainConfig::from_toml_file(&root.join(format!("bc/{name}.toml"))).unwrap();
        }
    }

    #[test]
    fn paper_presets_hold_the_paper_numbers() {
        let idm = IdmTrainConfig::preset(Preset::Paper).unwrap();
        assert_eq!((idm.network.filters, idm.network.latent), (128, 200));
        assert_eq!(idm.network.strides, vec![2, 1, 1, 1]);
        assert_eq!(idm.mask.masked_rows(100), 36);
        assert_eq!((idm.shift.pad, idm.shift.probability), (4, 0.8));
        let bc = BcTrainConfig::preset(Preset::Paper).unwrap();
        assert_eq!(
            (
                bc.network.encoder.filters,
                bc.network.encoder.latent,
                bc.network.head
            ),
            (32, 50, 64)
        );
        assert!(bc.network.grasp_state);
        let cfg = bc.resolve([100, 100], 4).unwrap();
        assert_eq!(cfg.encoder.conv_output_size(), [43, 43]);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused() {
        let mut text = include_str!("../../../configs/idm/cpu.toml").to_string();
        text.push_str("\n[extra]\nx = 1\n");
        assert!(parse_toml::<IdmTrainConfig>(&text, Path::new("x")).is_err());
        let mut bad = IdmTrainConfig::preset(Preset::Cpu).unwrap();
        bad.train.batch_size = 1;
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("train.batch_size"), "{err}");
        let mut idm = IdmTrainConfig::preset(Preset::Cpu).unwrap();
        idm.human_pace = HumanPace::MatchRobot;
        let err = idm.validate().unwrap_err().to_string();
        assert!(err.contains("human_pace"), "{err}");
        let mut idm = IdmTrainConfig::preset(Preset::Cpu).unwrap();
        idm.objective = BcObjective::MeanSquaredError;
        let err = idm.validate().unwrap_err().to_string();
        assert!(err.contains("objective"), "{err}");
        let mut share = BcTrainConfig::preset(Preset::Cpu).unwrap();
        share.robot_share = Some(1.0);
        let err = share.validate().unwrap_err().to_string();
        assert!(err.contains("robot_share"), "{err}");
        let mut ema = BcTrainConfig::preset(Preset::Cpu).unwrap();
        ema.train.ema_decay = Some(1.0);
        let err = ema.validate().unwrap_err().to_string();
        assert!(err.contains("train.ema_decay"), "{err}");
    }
}
