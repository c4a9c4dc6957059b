//! The convolutional image encoder shared by the inverse model and the BC policy (paper A.1).
use super::batch_norm::{TorchBatchNorm, TorchBatchNormConfig};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d, Relu};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Kernel size of every conv layer (no padding: each layer shrinks its input by `KERNEL - 1`
/// before the stride).
pub const KERNEL: usize = 3;

/// Sizes of an [`Encoder`]: conv layers (kernel 3, padding 0) then two feed-forward layers,
/// each followed by batch normalization and ReLU.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderConfig {
    /// Input channels (3 for one RGB image, 6 for an early-fused pair).
    pub in_channels: usize,
    /// Input image height and width in pixels.
    pub image_size: [usize; 2],
    /// Filters of every conv layer (paper: 128 for the inverse model, 32 for the policy).
    pub filters: usize,
    /// Stride of each conv layer, one entry per layer (paper: `[2, 1, 1, 1]`).
    pub strides: Vec<usize>,
    /// Width of the first feed-forward layer.
    pub hidden: usize,
    /// Width of the second feed-forward layer: the latent embedding (paper: 200 / 50).
    pub latent: usize,
}

impl EncoderConfig {
    /// Spatial size `[h, w]` after the conv stack.
    pub fn conv_output_size(&self) -> [usize; 2] {
        let shrink = |n: usize, s: usize| (n.saturating_sub(KERNEL)) / s + 1;
        let fold = |n: usize| self.strides.iter().fold(n, |n, &s| shrink(n, s));
        [fold(self.image_size[0]), fold(self.image_size[1])]
    }

    /// Number of features entering the first feed-forward layer.
    pub fn flat_features(&self) -> usize {
        let [h, w] = self.conv_output_size();
        self.filters * h * w
    }

    /// Spatial size `[h, w]` after each conv layer, in order.
    pub fn conv_layer_sizes(&self) -> Vec<[usize; 2]> {
        let shrink = |n: usize, s: usize| (n.saturating_sub(KERNEL)) / s + 1;
        let mut size = self.image_size;
        self.strides
            .iter()
            .map(|&s| {
                size = size.map(|n| shrink(n, s));
                size
            })
            .collect()
    }

    /// Activations one training sample keeps for the backward pass (in floats): the input, and
    /// the conv / batch-norm / ReLU outputs of every layer.
    pub fn activation_floats_per_sample(&self) -> usize {
        let [h, w] = self.image_size;
        let convs: usize = self
            .conv_layer_sizes()
            .iter()
            .map(|[h, w]| 3 * self.filters * h * w)
            .sum();
        self.in_channels * h * w + convs + 3 * (self.hidden + self.latent)
    }

    /// Number of trainable parameters (weights and biases of conv, linear and batch-norm layers).
    pub fn parameter_count(&self) -> usize {
        let kernel = KERNEL * KERNEL;
        let first = self.in_channels * self.filters * kernel;
        let rest = (self.strides.len().saturating_sub(1)) * self.filters * self.filters * kernel;
        let conv_biases_and_norms = self.strides.len() * 3 * self.filters;
        let fc1 = self.flat_features() * self.hidden + 3 * self.hidden;
        let fc2 = self.hidden * self.latent + 3 * self.latent;
        first + rest + conv_biases_and_norms + fc1 + fc2
    }

    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> Encoder {
        let mut convs = Vec::new();
        let mut conv_norms = Vec::new();
        let mut channels = self.in_channels;
        for &stride in &self.strides {
            let conv = Conv2dConfig::new([channels, self.filters], [KERNEL, KERNEL])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Valid);
            convs.push(conv.init(device));
            conv_norms.push(TorchBatchNormConfig::new(self.filters).init(device));
            channels = self.filters;
        }
        Encoder {
            convs,
            conv_norms,
            fc1: LinearConfig::new(self.flat_features(), self.hidden).init(device),
            fc1_norm: TorchBatchNormConfig::new(self.hidden).init(device),
            fc2: LinearConfig::new(self.hidden, self.latent).init(device),
            fc2_norm: TorchBatchNormConfig::new(self.latent).init(device),
            relu: Relu::new(),
        }
    }
}

/// Conv stack + two feed-forward layers, every layer followed by batch norm and ReLU.
#[derive(Module, Debug)]
pub struct Encoder {
    /// Conv layers.
    pub convs: Vec<Conv2d>,
    /// One batch norm per conv layer.
    pub conv_norms: Vec<TorchBatchNorm>,
    /// First feed-forward layer.
    pub fc1: Linear,
    /// Batch norm of the first feed-forward layer.
    pub fc1_norm: TorchBatchNorm,
    /// Second feed-forward layer (the latent embedding).
    pub fc2: Linear,
    /// Batch norm of the latent embedding.
    pub fc2_norm: TorchBatchNorm,
    /// Activation.
    pub relu: Relu,
}

impl Encoder {
    /// Encodes normalized images into the latent embedding.
    ///
    /// # Shapes
    /// - `images`: `[batch, in_channels, 100, 100]` (paper sizes in the comments below)
    /// - output: `[batch, latent]`
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        let mut x = images; // [batch, 6, 100, 100]
        for (conv, norm) in self.convs.iter().zip(&self.conv_norms) {
            x = self.relu.forward(norm.forward(conv.forward(x))); // [batch, 128, 49, 49] .. [batch, 128, 43, 43]
        }
        let x: Tensor<2> = x.flatten(1, 3); // [batch, 128 * 43 * 43]
        let x = self
            .relu
            .forward(self.fc1_norm.forward(self.fc1.forward(x))); // [batch, hidden]
        self.relu
            .forward(self.fc2_norm.forward(self.fc2.forward(x))) // [batch, latent]
    }
}
