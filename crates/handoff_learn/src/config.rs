//! Training configs as read from TOML (`configs/idm/*.toml`, `configs/bc/*.toml`), their
//! validation, and the presets shipped with the repository.
//!
//! Two stages: these file configs hold what a person chooses; [`crate::nets`] configs are the
//! resolved networks (sizes plus what the dataset says: image size, action dimension), written
//! into every run folder as `model.toml`.
use crate::error::{LearnError, Result};
use crate::nets::bc::BcPolicyConfig;
use crate::nets::encoder::EncoderConfig;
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
    /// Steps between validation passes (and `metrics.csv` rows).
    pub validate_every: usize,
    /// Steps between checkpoints (a checkpoint is also written at the end).
    pub checkpoint_every: usize,
    /// Seed of weight initialization, batch sampling, augmentation and the split.
    pub seed: u64,
}

impl TrainConfig {
    fn validate(&self) -> Result<()> {
        check(
            self.learning_rate.is_finite() && self.learning_rate > 0.0,
            "train.learning_rate",
            "must be > 0",
        )?;
        check(
            self.batch_size >= 2,
            "train.batch_size",
            "must be at least 2 (batch norm)",
        )?;
        check(self.steps >= 1, "train.steps", "must be at least 1")?;
        let f = self.validation_fraction;
        check(
            f.is_finite() && (0.0..1.0).contains(&f),
            "train.validation_fraction",
            "must be within [0, 1)",
        )?;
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
    fn validate(&self, prefix: &str) -> Result<()> {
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

    /// The resolved encoder for images of `image_size` with `in_channels` channels.
    pub fn resolve(&self, in_channels: usize, image_size: [usize; 2]) -> Result<EncoderConfig> {
        let config = EncoderConfig {
            in_channels,
            image_size,
            filters: self.filters,
            strides: self.strides.clone(),
            hidden: self.hidden,
            latent: self.latent,
        };
        let too_small = image_size.iter().any(|&n| n < 3) || config.conv_output_size().contains(&0);
        check(
            !too_small,
            "network.strides",
            format!("images of {image_size:?} are too small for the conv stack"),
        )?;
        Ok(config)
    }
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

/// Everything needed to train an inverse model (`configs/idm/*.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdmTrainConfig {
    /// Encoder sizes (the input is the 6-channel fused pair).
    pub network: EncoderSizes,
    /// Optimization.
    pub train: TrainConfig,
    /// The fixed mask (top_fraction 0 is the no-mask ablation).
    pub mask: MaskSpec,
    /// Random-shift augmentation.
    pub shift: ShiftSpec,
}

/// Everything needed to train a BC policy (`configs/bc/*.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcTrainConfig {
    /// Network sizes.
    pub network: BcSizes,
    /// Optimization.
    pub train: TrainConfig,
    /// The fixed mask; it must equal the inverse model's mask when training on labeled human data.
    pub mask: MaskSpec,
    /// Random-shift augmentation.
    pub shift: ShiftSpec,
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

impl IdmTrainConfig {
    /// Reads and validates a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        read_toml(path).and_then(Self::validated)
    }

    /// A shipped preset (the same text as `configs/idm/<name>.toml`).
    pub fn preset(preset: Preset) -> Result<Self> {
        let text = match preset {
            Preset::Paper => include_str!("../../../configs/idm/paper.toml"),
            Preset::Cpu => include_str!("../../../configs/idm/cpu.toml"),
        };
        parse_toml(text, Path::new("configs/idm (preset)")).and_then(Self::validated)
    }

    fn validated(self) -> Result<Self> {
        self.validate().map(|()| self)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        self.network.validate("network")?;
        self.train.validate()?;
        self.mask.validated()?;
        self.shift.validated()?;
        Ok(())
    }

    /// The resolved inverse model for the data's image size and action dimension.
    pub fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<InverseModelConfig> {
        Ok(InverseModelConfig {
            encoder: self.network.resolve(6, image_size)?,
            action_dim,
        })
    }
}

impl BcTrainConfig {
    /// Reads and validates a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        read_toml(path).and_then(Self::validated)
    }

    /// A shipped preset (the same text as `configs/bc/<name>.toml`).
    pub fn preset(preset: Preset) -> Result<Self> {
        let text = match preset {
            Preset::Paper => include_str!("../../../configs/bc/paper.toml"),
            Preset::Cpu => include_str!("../../../configs/bc/cpu.toml"),
        };
        parse_toml(text, Path::new("configs/bc (preset)")).and_then(Self::validated)
    }

    fn validated(self) -> Result<Self> {
        self.validate().map(|()| self)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        self.network.encoder.validate("network.encoder")?;
        check(self.network.head >= 1, "network.head", "must be at least 1")?;
        self.train.validate()?;
        self.mask.validated()?;
        self.shift.validated()?;
        Ok(())
    }

    /// The resolved policy network for the data's image size and action dimension.
    pub fn resolve(&self, image_size: [usize; 2], action_dim: usize) -> Result<BcPolicyConfig> {
        Ok(BcPolicyConfig {
            encoder: self.network.encoder.resolve(3, image_size)?,
            head: self.network.head,
            grasp_state: self.network.grasp_state,
            action_dim,
        })
    }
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
    }
}
