//! The networks: a PyTorch-compatible batch norm, the shared encoder, the inverse model and the policy.
pub mod batch_norm;
pub mod bc;
pub mod cyclegan;
pub mod encoder;
pub mod idm;

use burn::module::{Module, ModuleMapper, Param};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Re-initializes every conv and linear parameter from `seed` with PyTorch's default
/// distribution (`U(-1/sqrt(fan_in), 1/sqrt(fan_in))` for weights and biases); batch norms keep
/// weight 1, bias 0 and their running statistics.
///
/// burn's initializers draw from a process-wide RNG that any concurrent computation can advance;
/// this makes initialization a pure function of the seed.
pub fn seeded_init<M: Module>(model: M, seed: u64) -> M {
    let mut mapper = SeededInit {
        rng: ChaCha8Rng::seed_from_u64(seed),
        fan_in: 1,
        containers: Vec::new(),
    };
    model.map(&mut mapper)
}

struct SeededInit {
    rng: ChaCha8Rng,
    /// Fan-in of the last weight seen (a bias follows its weight).
    fan_in: usize,
    containers: Vec<String>,
}

impl ModuleMapper for SeededInit {
    fn enter_module(&mut self, _name: &str, container_type: &str) {
        self.containers.push(container_type.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.containers.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self
            .containers
            .iter()
            .any(|c| c.ends_with("TorchBatchNorm"))
        {
            return param;
        }
        param.map(|tensor| {
            let dims = tensor.dims();
            self.fan_in = match D {
                4 => dims[1] * dims[2] * dims[3], // conv [out, in, k, k]
                2 => dims[0],                     // linear [in, out]
                _ => self.fan_in,                 // bias: its layer's fan-in
            };
            let bound = 1.0 / (self.fan_in.max(1) as f32).sqrt();
            let count = dims.iter().product::<usize>();
            let values: Vec<f32> = (0..count)
                .map(|_| self.rng.random_range(-bound..bound))
                .collect();
            let require_grad = tensor.is_require_grad();
            Tensor::from_data(TensorData::new(values, dims), &tensor.device())
                .set_require_grad(require_grad)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::encoder::EncoderConfig;

    fn weights(seed: u64) -> Vec<f32> {
        let config = EncoderConfig {
            in_channels: 3,
            image_size: [12, 12],
            filters: 2,
            strides: vec![2, 1],
            hidden: 4,
            latent: 3,
        };
        let encoder = seeded_init(config.init(&crate::inference_device()), seed);
        let mut all = encoder.convs[0]
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        all.extend(
            encoder
                .fc2
                .bias
                .as_ref()
                .map(|b| b.val().into_data().try_to_vec::<f32>().unwrap_or_default())
                .unwrap_or_default(),
        );
        all.extend(
            encoder
                .fc2_norm
                .weight
                .val()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default(),
        );
        all
    }

    #[test]
    fn seeded_init_is_a_function_of_the_seed_with_torch_bounds() {
        let (a, b, c) = (weights(1), weights(1), weights(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let conv_bound = 1.0 / ((3 * 3 * 3) as f32).sqrt();
        assert!(a[..2 * 27].iter().all(|w| w.abs() <= conv_bound));
        assert_eq!(&a[a.len() - 3..], &[1.0, 1.0, 1.0]); // batch-norm weights untouched
    }
}
