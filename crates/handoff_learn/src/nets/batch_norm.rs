//! Batch normalization with PyTorch's running statistics (momentum 0.1, unbiased running variance).
//!
//! burn's `BatchNorm` keeps the biased batch variance in its running estimate; PyTorch keeps the
//! unbiased one (`var * n / (n - 1)`). This layer matches PyTorch so that weights exported to
//! PyTorch behave the same in eval mode, and names its parameters as PyTorch does
//! (`weight`, `bias`, `running_mean`, `running_var`).
use burn::module::{Param, RunningState};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Configuration of a [`TorchBatchNorm`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TorchBatchNormConfig {
    /// Number of channels (features).
    pub num_features: usize,
    /// Momentum of the running statistics (PyTorch: 0.1).
    pub momentum: f64,
    /// Added to the variance (PyTorch: 1e-5).
    pub epsilon: f64,
}

impl TorchBatchNormConfig {
    /// PyTorch's defaults for `num_features` channels.
    pub fn new(num_features: usize) -> Self {
        TorchBatchNormConfig {
            num_features,
            momentum: 0.1,
            epsilon: 1e-5,
        }
    }

    /// Builds the layer: weight 1, bias 0, running mean 0, running variance 1.
    pub fn init(&self, device: &Device) -> TorchBatchNorm {
        TorchBatchNorm {
            weight: Param::from_tensor(Tensor::ones([self.num_features], device)),
            bias: Param::from_tensor(Tensor::zeros([self.num_features], device)),
            running_mean: RunningState::new(Tensor::zeros([self.num_features], device)),
            running_var: RunningState::new(Tensor::ones([self.num_features], device)),
            momentum: self.momentum,
            epsilon: self.epsilon,
        }
    }
}

/// Batch normalization over `[batch, channels, ...]` with PyTorch semantics.
#[derive(Module, Debug)]
pub struct TorchBatchNorm {
    /// Scale (gamma).
    pub weight: Param<Tensor<1>>,
    /// Shift (beta).
    pub bias: Param<Tensor<1>>,
    /// Running mean.
    pub running_mean: RunningState<Tensor<1>>,
    /// Running (unbiased) variance.
    pub running_var: RunningState<Tensor<1>>,
    /// Momentum of the running statistics.
    pub momentum: f64,
    /// Added to the variance.
    pub epsilon: f64,
}

impl TorchBatchNorm {
    /// Normalizes with batch statistics on an autodiff device (training), running ones otherwise.
    ///
    /// # Shapes
    /// - `input`: `[batch, channels, ...]`
    /// - output: same as `input`
    pub fn forward<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        match input.device().is_autodiff() {
            true => self.forward_train(input),
            false => self.forward_inference(input),
        }
    }

    fn forward_inference<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        let device = input.device();
        let mean = self.running_mean.value().to_device(&device);
        let var = self.running_var.value().to_device(&device);
        burn::tensor::module::batch_norm(
            input,
            self.weight.val(),
            self.bias.val(),
            mean,
            var,
            self.epsilon,
        )
    }

    fn forward_train<const D: usize>(&self, input: Tensor<D>) -> Tensor<D> {
        let device = input.device();
        let dims = input.dims();
        let per_channel = dims.iter().product::<usize>() / dims[1].max(1);
        let unbias = per_channel as f64 / (per_channel.max(2) - 1) as f64;
        let result = burn::tensor::module::batch_norm_train(
            input,
            self.weight.val(),
            self.bias.val(),
            self.epsilon,
        );
        let m = self.momentum;
        let mean = self.running_mean.value_sync().to_device(&device);
        let var = self.running_var.value_sync().to_device(&device);
        let mean = mean
            .mul_scalar(1.0 - m)
            .add(result.mean.detach().mul_scalar(m));
        let var = var
            .mul_scalar(1.0 - m)
            .add(result.variance.detach().mul_scalar(m * unbias));
        self.running_mean.update(mean.detach());
        self.running_var.update(var.detach());
        result.output
    }
}
