//! The preprocessing a network was trained with (mask, normalization, their order), recorded
//! in every run folder (`preprocessing.json`) and applied identically by the [`crate::Labeler`]
//! and the [`crate::TrainedPolicy`].
use crate::data::{image_tensor, pair_tensor};
use crate::error::{LearnError, Result};
use burn::prelude::*;
use handoff_core::Frame;
use handoff_vision::{MaskSpec, Shift};
use serde::{Deserialize, Serialize};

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

/// One stage of the preprocessing, in the order they are applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PreprocessStep {
    /// Zero the top rows of the image ([`MaskSpec`]).
    MaskTopRows,
    /// Training only: pad by edge replication and crop back at a random shift.
    RandomShiftWhileTraining,
    /// `x * scale + offset` ([`Normalization`]).
    Normalize,
    /// Lay the pixels out channels first (CHW; a fused pair stacks the two frames' channels).
    ChannelsFirst,
}

/// What is done to every image before the network sees it (`preprocessing.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocessing {
    /// The fixed mask.
    pub mask: MaskSpec,
    /// The pixel normalization.
    pub normalization: Normalization,
    /// The stages in the order they are applied.
    pub order: Vec<PreprocessStep>,
}

/// The order handoff applies its stages in.
const ORDER: [PreprocessStep; 4] = [
    PreprocessStep::MaskTopRows,
    PreprocessStep::RandomShiftWhileTraining,
    PreprocessStep::Normalize,
    PreprocessStep::ChannelsFirst,
];

impl Preprocessing {
    /// handoff's preprocessing with `mask`.
    pub fn handoff(mask: MaskSpec) -> Self {
        Preprocessing {
            mask,
            normalization: Normalization::handoff(),
            order: ORDER.to_vec(),
        }
    }

    /// Checks that this build applies exactly this preprocessing (`origin` names the file the
    /// values came from).
    pub fn validated(self, origin: &str) -> Result<Self> {
        self.mask.validated()?;
        if self.normalization != Normalization::handoff() || self.order != ORDER {
            return Err(LearnError::config(
                "normalization",
                format!(
                    "{origin} records {:?} in the order {:?}; this build applies x/255 - 0.5 in the order {ORDER:?}",
                    self.normalization, self.order
                ),
            ));
        }
        Ok(self)
    }

    /// Masked, normalized, early-fused pairs for inference (no shift).
    ///
    /// # Shapes
    /// - output: `[pairs, 6, h, w]`
    pub fn pairs(&self, pairs: &[(&Frame, &Frame)], device: &Device) -> Tensor<4> {
        let shifts = vec![Shift::NONE; pairs.len()];
        pair_tensor(pairs, &self.mask, &shifts, device)
    }

    /// Masked, normalized single images for inference (no shift).
    ///
    /// # Shapes
    /// - output: `[frames, 3, h, w]`
    pub fn images(&self, frames: &[&Frame], device: &Device) -> Tensor<4> {
        let shifts = vec![Shift::NONE; frames.len()];
        image_tensor(frames, &self.mask, &shifts, device)
    }
}
