//! The BC policy: image encoder, grasp state, a two-layer head and a Gaussian over actions.
use super::batch_norm::{TorchBatchNorm, TorchBatchNormConfig};
use super::encoder::{Encoder, EncoderConfig};
use burn::nn::{Linear, LinearConfig, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Bounds of the predicted log standard deviation.
pub const LOG_STD_RANGE: (f32, f32) = (-5.0, 2.0);

/// Resolved configuration of a [`BcPolicyNet`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcPolicyConfig {
    /// The image encoder; `in_channels` is 3 (one RGB frame).
    pub encoder: EncoderConfig,
    /// Width of both head layers (paper: 64).
    pub head: usize,
    /// Whether the grasp state is concatenated to the latent (false: the no-grasp-state ablation).
    pub grasp_state: bool,
    /// Action components (4 or 7).
    pub action_dim: usize,
}

impl BcPolicyConfig {
    /// Builds the network.
    pub fn init(&self, device: &Device) -> BcPolicyNet {
        let head_in = self.encoder.latent + usize::from(self.grasp_state);
        BcPolicyNet {
            encoder: self.encoder.init(device),
            head1: LinearConfig::new(head_in, self.head).init(device),
            head1_norm: TorchBatchNormConfig::new(self.head).init(device),
            head2: LinearConfig::new(self.head, self.head).init(device),
            head2_norm: TorchBatchNormConfig::new(self.head).init(device),
            output: LinearConfig::new(self.head, 2 * self.action_dim).init(device),
            relu: Relu::new(),
            grasp_state: self.grasp_state,
            action_dim: self.action_dim,
        }
    }
}

/// A diagonal Gaussian over actions.
#[derive(Clone, Debug)]
pub struct Gaussian {
    /// Means, `[batch, action_dim]`.
    pub mean: Tensor<2>,
    /// Log standard deviations (clamped to [`LOG_STD_RANGE`]), `[batch, action_dim]`.
    pub log_std: Tensor<2>,
}

impl Gaussian {
    /// Mean negative log-likelihood of `actions` (summed over components, averaged over the batch).
    ///
    /// # Shapes
    /// - `actions`: `[batch, action_dim]`
    /// - output: `[1]`
    pub fn nll(&self, actions: Tensor<2>) -> Tensor<1> {
        let half_log_two_pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let z = (actions - self.mean.clone()) / self.log_std.clone().exp(); // [batch, dim]
        let per_dim = z.powf_scalar(2.0).mul_scalar(0.5) + self.log_std.clone() + half_log_two_pi; // [batch, dim]
        per_dim.sum_dim(1).mean() // [1]
    }

    /// Mean squared error of the means against `actions` (summed over components, averaged
    /// over the batch); the standard deviations play no part.
    ///
    /// # Shapes
    /// - `actions`: `[batch, action_dim]`
    /// - output: `[1]`
    pub fn squared_error(&self, actions: Tensor<2>) -> Tensor<1> {
        (self.mean.clone() - actions)
            .powf_scalar(2.0)
            .sum_dim(1)
            .mean() // [1]
    }
}

/// The BC policy network.
#[derive(Module, Debug)]
pub struct BcPolicyNet {
    /// Image encoder.
    pub encoder: Encoder,
    /// First head layer.
    pub head1: Linear,
    /// Its batch norm.
    pub head1_norm: TorchBatchNorm,
    /// Second head layer.
    pub head2: Linear,
    /// Its batch norm.
    pub head2_norm: TorchBatchNorm,
    /// Output: means then log standard deviations.
    pub output: Linear,
    /// Activation.
    pub relu: Relu,
    /// Whether the grasp state is an input.
    pub grasp_state: bool,
    /// Action components.
    pub action_dim: usize,
}

impl BcPolicyNet {
    /// The action distribution.
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, 100, 100]`
    /// - `grasp`: `[batch, 1]` (ignored when the grasp state is off)
    /// - output: mean and log-std, each `[batch, action_dim]`
    pub fn forward(&self, images: Tensor<4>, grasp: Tensor<2>) -> Gaussian {
        let latent = self.encoder.forward(images); // [batch, 50]
        let x = match self.grasp_state {
            true => Tensor::cat(vec![latent, grasp], 1), // [batch, 51]
            false => latent,                             // [batch, 50]
        };
        let x = self
            .relu
            .forward(self.head1_norm.forward(self.head1.forward(x))); // [batch, 64]
        let x = self
            .relu
            .forward(self.head2_norm.forward(self.head2.forward(x))); // [batch, 64]
        let out = self.output.forward(x); // [batch, 2 * action_dim]
        let mean = out.clone().narrow(1, 0, self.action_dim); // [batch, action_dim]
        let log_std = out.narrow(1, self.action_dim, self.action_dim); // [batch, action_dim]
        Gaussian {
            mean,
            log_std: log_std.clamp(LOG_STD_RANGE.0, LOG_STD_RANGE.1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(values: Vec<f32>, rows: usize) -> Tensor<2> {
        let cols = values.len() / rows;
        Tensor::from_data(
            TensorData::new(values, [rows, cols]),
            &crate::inference_device(),
        )
    }

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().unwrap()[0]
    }

    #[test]
    fn squared_error_sums_components_and_ignores_the_spread() {
        let actions = tensor(vec![1.0, -1.0, 0.0, 0.5], 2);
        let mean = tensor(vec![0.5, -1.0, 0.0, -0.5], 2);
        let narrow = Gaussian {
            mean: mean.clone(),
            log_std: tensor(vec![-5.0; 4], 2),
        };
        let wide = Gaussian {
            mean,
            log_std: tensor(vec![1.0; 4], 2),
        };
        // rows: 0.25 + 0 and 0 + 1, averaged over the batch
        assert!((scalar(narrow.squared_error(actions.clone())) - 0.625).abs() < 1e-6);
        assert!((scalar(wide.squared_error(actions.clone())) - 0.625).abs() < 1e-6);
        // the likelihood does depend on the spread
        assert!(scalar(narrow.nll(actions.clone())) != scalar(wide.nll(actions)));
    }
}
