//! An exponential moving average of a model's weights (Polyak averaging): after step `t`
//! (1-based), `ema = d · ema + (1 − d) · model` with `d = min(decay, (1 + t) / (10 + t))`, over
//! every float tensor the model holds (the parameters and the batch norms' running statistics
//! alike, as PyTorch's `AveragedModel` with `use_buffers=True` and timm's `ModelEmaV2` average
//! them). The warm-up (TensorFlow's `num_updates`) forgets the first steps' weights quickly:
//! without it, a decay of 0.998 kept 13 % of the initial weights in the average after 1,000
//! steps.
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::prelude::*;

/// The averaged weights of a model, on the inference device.
#[derive(Clone, Debug)]
pub struct Ema<M> {
    decay: f32,
    model: M,
}

impl<M: Module> Ema<M> {
    /// Starts the average at `model` (inference weights: `valid()` of the training model).
    pub fn new(model: M, decay: f32) -> Self {
        Ema { decay, model }
    }

    /// The decay applied after step `step` (1-based): the configured one, less while warming up.
    pub fn decay_at(&self, step: usize) -> f32 {
        let t = step as f32;
        self.decay.min((1.0 + t) / (10.0 + t))
    }

    /// Moves the average towards `current` (the same architecture, on the same device), the
    /// weights after step `step` (1-based).
    pub fn update(self, current: &M, step: usize) -> Self {
        let mut values = Flatten(Vec::new());
        current.visit(&mut values);
        let mut mix = Mix {
            decay: self.decay_at(step),
            values: values.0.into_iter(),
        };
        let model = self.model.map(&mut mix);
        assert!(mix.values.next().is_none(), "ema: models differ in size");
        Ema {
            decay: self.decay,
            model,
        }
    }

    /// The averaged model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The averaged model, by value.
    pub fn into_model(self) -> M {
        self.model
    }
}

/// Every float tensor of a model, flattened, in visiting order.
struct Flatten(Vec<Tensor<1>>);

impl ModuleVisitor for Flatten {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val();
        let count = value.dims().iter().product::<usize>();
        self.0.push(value.reshape([count]));
    }
}

/// Mixes each float tensor of the average with the next of the current model's.
struct Mix {
    decay: f32,
    values: std::vec::IntoIter<Tensor<1>>,
}

impl ModuleMapper for Mix {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let current = self.values.next().expect("ema: models differ in size");
        let decay = self.decay;
        param.map(|average| {
            let dims = average.dims();
            let current = current.reshape(dims);
            average
                .mul_scalar(decay)
                .add(current.mul_scalar(1.0 - decay))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    fn weights(model: &Linear) -> Vec<f32> {
        model.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_average_mixes_each_weight_with_the_warmed_up_decay() {
        let device = crate::inference_device();
        let a: Linear = LinearConfig::new(2, 3).init(&device);
        let b: Linear = LinearConfig::new(2, 3).init(&device);
        let ema = Ema::new(a.clone(), 0.5);
        // Step 1 warms up to (1 + 1) / (10 + 1) = 0.18; step 100 is capped at 0.5.
        assert!((ema.decay_at(1) - 2.0 / 11.0).abs() < 1e-7);
        assert_eq!(ema.decay_at(100), 0.5);
        let mixed = ema.update(&b, 100).into_model();
        let want: Vec<f32> = weights(&a)
            .iter()
            .zip(weights(&b))
            .map(|(x, y)| 0.5 * x + 0.5 * y)
            .collect();
        for (got, want) in weights(&mixed).iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
    }
}
