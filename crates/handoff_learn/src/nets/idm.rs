//! The inverse dynamics model: early fusion of two masked frames → the action between them.
use super::encoder::{Encoder, EncoderConfig};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Resolved configuration of an [`InverseModel`] (sizes + the action dimension of the data).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InverseModelConfig {
    /// The image encoder; `in_channels` is 6 (two RGB frames stacked).
    pub encoder: EncoderConfig,
    /// Action components predicted (4 for 3-DoF + gripper, 7 for 6-DoF + gripper).
    pub action_dim: usize,
}

impl InverseModelConfig {
    /// Builds the network.
    pub fn init(&self, device: &Device) -> InverseModel {
        InverseModel {
            encoder: self.encoder.init(device),
            output: LinearConfig::new(self.encoder.latent, self.action_dim).init(device),
        }
    }
}

/// Predicts `a_t` from `(o_t, o_{t+1})`.
#[derive(Module, Debug)]
pub struct InverseModel {
    /// Encoder of the fused pair.
    pub encoder: Encoder,
    /// Linear action output.
    pub output: Linear,
}

impl InverseModel {
    /// Predicts actions.
    ///
    /// # Shapes
    /// - `pairs`: `[batch, 6, 100, 100]` (frame t in channels 0..3, frame t+1 in 3..6)
    /// - output: `[batch, action_dim]`
    pub fn forward(&self, pairs: Tensor<4>) -> Tensor<2> {
        let latent = self.encoder.forward(pairs); // [batch, 200]
        self.output.forward(latent) // [batch, action_dim]
    }
}
