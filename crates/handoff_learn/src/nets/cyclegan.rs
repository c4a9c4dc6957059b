//! CycleGAN (Zhu et al. 2017) at 100 × 100: ResNet-block generators (reflection padding,
//! instance norm) and PatchGAN discriminators, as in the authors' reference implementation.
//!
//! Generator: `c7s1-g, d2g, d4g, R4g × blocks, u2g, ug, c7s1-3` with `tanh`; a 100 × 100 image
//! goes 100 → 50 → 25 through the downsampling and back. Discriminator (`layers = 3`): 4 × 4
//! convs, stride 2 for the first three, then two of stride 1, instance norm after every conv but
//! the first and the last, leaky ReLU 0.2; it scores overlapping patches (a 10 × 10 map at 100 × 100).
use burn::module::{Module, ModuleMapper, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::ops::PadMode;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The resolved CycleGAN (written into the run's `model.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CycleGanConfig {
    /// Input and output image height and width in pixels (both divisible by 4).
    pub image_size: [usize; 2],
    /// Filters of the generators' first layer (the reference: 64).
    pub generator_filters: usize,
    /// Residual blocks of each generator (the reference: 6 at 128 px, 9 at 256 px).
    pub residual_blocks: usize,
    /// Filters of the discriminators' first layer (the reference: 64).
    pub discriminator_filters: usize,
    /// Stride-2 layers of each discriminator (the reference: 3, a 70 × 70 receptive field).
    pub discriminator_layers: usize,
}

impl CycleGanConfig {
    /// Builds the two generators and the two discriminators.
    pub fn init(&self, device: &Device) -> CycleGan {
        CycleGan {
            human_to_robot: self.generator(device),
            robot_to_human: self.generator(device),
            robot_critic: self.discriminator(device),
            human_critic: self.discriminator(device),
        }
    }

    fn generator(&self, device: &Device) -> Generator {
        let g = self.generator_filters;
        let conv = |c: [usize; 2], k: usize, stride: usize, pad: usize| {
            Conv2dConfig::new(c, [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .init(device)
        };
        let up = |c: [usize; 2]| {
            ConvTranspose2dConfig::new(c, [3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1])
                .with_padding_out([1, 1])
                .init(device)
        };
        let blocks = (0..self.residual_blocks)
            .map(|_| ResidualBlock {
                first: conv([4 * g, 4 * g], 3, 1, 0),
                second: conv([4 * g, 4 * g], 3, 1, 0),
            })
            .collect();
        Generator {
            stem: conv([3, g], 7, 1, 0),
            down: vec![conv([g, 2 * g], 3, 2, 1), conv([2 * g, 4 * g], 3, 2, 1)],
            blocks,
            up: vec![up([4 * g, 2 * g]), up([2 * g, g])],
            head: conv([g, 3], 7, 1, 0),
        }
    }

    fn discriminator(&self, device: &Device) -> Discriminator {
        let conv = |c: [usize; 2], stride: usize| {
            Conv2dConfig::new(c, [4, 4])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device)
        };
        let d = self.discriminator_filters;
        let width = |layer: usize| d * (1 << layer.min(3));
        let mut convs = vec![conv([3, d], 2)];
        for layer in 1..self.discriminator_layers {
            convs.push(conv([width(layer - 1), width(layer)], 2));
        }
        let last = self.discriminator_layers;
        convs.push(conv([width(last - 1), width(last)], 1));
        convs.push(conv([width(last), 1], 1));
        Discriminator { convs }
    }

    /// Side of the discriminators' patch map for an input of `size` pixels.
    pub fn patch_map_size(&self, size: usize) -> usize {
        let strided = (0..self.discriminator_layers).fold(size, |n, _| (n + 2 - 4) / 2 + 1);
        strided - 1 - 1
    }

    /// Trainable parameters of the two generators and two discriminators.
    pub fn parameter_count(&self) -> usize {
        let g = self.generator_filters;
        let conv = |i: usize, o: usize, k: usize| i * o * k * k + o;
        let generator = conv(3, g, 7)
            + conv(g, 2 * g, 3)
            + conv(2 * g, 4 * g, 3)
            + self.residual_blocks * 2 * conv(4 * g, 4 * g, 3)
            + conv(4 * g, 2 * g, 3)
            + conv(2 * g, g, 3)
            + conv(g, 3, 7);
        let d = self.discriminator_filters;
        let width = |layer: usize| d * (1 << layer.min(3));
        let mut critic = conv(3, d, 4);
        for layer in 1..=self.discriminator_layers {
            critic += conv(width(layer - 1), width(layer), 4);
        }
        critic += conv(width(self.discriminator_layers), 1, 4);
        2 * (generator + critic)
    }

    /// Floats one training pair keeps for the backward pass (a generous estimate: six
    /// generator passes, four discriminator passes, three tensors per layer).
    pub fn activation_floats_per_sample(&self) -> usize {
        let [h, w] = self.image_size;
        let g = self.generator_filters;
        let full = h * w;
        let generator = 3 * (2 * g * full + 2 * g * full / 4 + 4 * g * full / 16)
            + 3 * self.residual_blocks * 2 * 4 * g * full / 16;
        let critic = 3 * 2 * self.discriminator_filters * full / 4;
        6 * generator + 4 * critic
    }
}

/// Two generators and their discriminators. The robot critic judges robot-domain images (real
/// robot frames against human frames translated into the robot domain), the human critic the other way.
#[derive(Module, Debug)]
pub struct CycleGan {
    /// G: human frames to robot frames (the one `handoff translate` uses).
    pub human_to_robot: Generator,
    /// F: robot frames to human frames.
    pub robot_to_human: Generator,
    /// D_robot.
    pub robot_critic: Discriminator,
    /// D_human.
    pub human_critic: Discriminator,
}

/// A ResNet-block generator.
#[derive(Module, Debug)]
pub struct Generator {
    /// 7 × 7 conv after a reflection pad of 3.
    pub stem: Conv2d,
    /// Two 3 × 3 stride-2 convs.
    pub down: Vec<Conv2d>,
    /// Residual blocks at a quarter of the resolution.
    pub blocks: Vec<ResidualBlock>,
    /// Two 3 × 3 stride-2 transposed convs.
    pub up: Vec<ConvTranspose2d>,
    /// 7 × 7 conv to RGB after a reflection pad of 3.
    pub head: Conv2d,
}

/// `x + IN(conv(pad(ReLU(IN(conv(pad(x)))))))`.
#[derive(Module, Debug)]
pub struct ResidualBlock {
    /// First 3 × 3 conv.
    pub first: Conv2d,
    /// Second 3 × 3 conv.
    pub second: Conv2d,
}

/// A PatchGAN discriminator.
#[derive(Module, Debug)]
pub struct Discriminator {
    /// 4 × 4 convs, the last to one channel.
    pub convs: Vec<Conv2d>,
}

/// Reflection padding of the two spatial dimensions.
fn reflect(x: Tensor<4>, pad: usize) -> Tensor<4> {
    x.pad([(0, 0), (0, 0), (pad, pad), (pad, pad)], PadMode::Reflect)
}

/// Instance normalization without affine parameters (each image and channel to zero mean and
/// unit variance over its pixels, biased variance, epsilon 1e-5, as PyTorch's `InstanceNorm2d`).
pub fn instance_norm(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let flat: Tensor<3> = x.reshape([b, c, h * w]);
    let centered = flat.clone() - flat.mean_dim(2);
    let var = centered.clone().powi_scalar(2).mean_dim(2);
    (centered / var.add_scalar(1e-5).sqrt()).reshape([b, c, h, w])
}

impl Generator {
    /// Translates images in [-1, 1].
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, h, w]`, h and w divisible by 4
    /// - output: `[batch, 3, h, w]`, in (-1, 1)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = relu(instance_norm(self.stem.forward(reflect(images, 3)))); // [b, g, h, w]
        for conv in &self.down {
            x = relu(instance_norm(conv.forward(x))); // [b, 2g, h/2, w/2], [b, 4g, h/4, w/4]
        }
        for block in &self.blocks {
            x = block.forward(x); // [b, 4g, h/4, w/4]
        }
        for conv in &self.up {
            x = relu(instance_norm(conv.forward(x))); // [b, 2g, h/2, w/2], [b, g, h, w]
        }
        self.head.forward(reflect(x, 3)).tanh() // [b, 3, h, w]
    }
}

impl ResidualBlock {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = relu(instance_norm(self.first.forward(reflect(x.clone(), 1))));
        x + instance_norm(self.second.forward(reflect(y, 1)))
    }
}

impl Discriminator {
    /// Scores every patch of images in [-1, 1] (real: near 1, translated: near 0).
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, h, w]`
    /// - output: `[batch, 1, p, p]` (p = 10 at 100 px with 3 layers)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let last = self.convs.len() - 1;
        let mut x = images;
        for (i, conv) in self.convs.iter().enumerate() {
            x = conv.forward(x);
            if i == last {
                break;
            }
            if i > 0 {
                x = instance_norm(x);
            }
            x = leaky_relu(x, 0.2);
        }
        x
    }
}

/// Re-initializes every weight from `seed` as the reference implementation does: conv weights
/// `N(0, 0.02)`, biases zero. A pure function of the seed.
pub fn gan_init<M: Module>(model: M, seed: u64) -> M {
    let mut mapper = GanInit {
        rng: ChaCha8Rng::seed_from_u64(seed),
    };
    model.map(&mut mapper)
}

struct GanInit {
    rng: ChaCha8Rng,
}

impl ModuleMapper for GanInit {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|tensor| {
            let dims = tensor.dims();
            let count = dims.iter().product::<usize>();
            let values: Vec<f32> = match D {
                1 => vec![0.0; count],
                _ => (0..count)
                    .map(|_| 0.02 * standard_normal(&mut self.rng))
                    .collect(),
            };
            let require_grad = tensor.is_require_grad();
            Tensor::from_data(TensorData::new(values, dims), &tensor.device())
                .set_require_grad(require_grad)
        })
    }
}

/// A standard normal draw (Box–Muller).
fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy() -> CycleGanConfig {
        CycleGanConfig {
            image_size: [20, 20],
            generator_filters: 2,
            residual_blocks: 1,
            discriminator_filters: 2,
            discriminator_layers: 2,
        }
    }

    #[test]
    fn generators_keep_the_image_shape_and_critics_score_patches() {
        let device = crate::inference_device();
        for config in [
            toy(),
            CycleGanConfig {
                image_size: [100, 100],
                discriminator_layers: 3,
                ..toy()
            },
        ] {
            let [h, w] = config.image_size;
            let model = gan_init(config.init(&device), 1);
            let x = Tensor::<4>::zeros([2, 3, h, w], &device);
            let y = model.human_to_robot.forward(x.clone());
            assert_eq!(y.dims(), [2, 3, h, w]);
            let values = y.into_data().try_to_vec::<f32>().unwrap();
            assert!(values.iter().all(|v| v.abs() < 1.0));
            let p = config.patch_map_size(h);
            assert_eq!(model.robot_critic.forward(x).dims(), [2, 1, p, p]);
        }
        let paper = CycleGanConfig {
            image_size: [100, 100],
            discriminator_layers: 3,
            ..toy()
        };
        assert_eq!(paper.patch_map_size(100), 10);
    }

    #[test]
    fn parameter_count_matches_the_built_model() {
        let config = toy();
        let model = config.init(&crate::inference_device());
        assert_eq!(model.num_params(), config.parameter_count());
    }

    #[test]
    fn instance_norm_gives_zero_mean_unit_variance_per_channel() {
        let device = crate::inference_device();
        let values: Vec<f32> = (0..2 * 2 * 9).map(|i| (i * i % 7) as f32).collect();
        let x = Tensor::<4>::from_data(TensorData::new(values, [2, 2, 3, 3]), &device);
        let y = instance_norm(x).into_data().try_to_vec::<f32>().unwrap();
        for chunk in y.chunks(9) {
            let mean: f32 = chunk.iter().sum::<f32>() / 9.0;
            let var: f32 = chunk.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 9.0;
            assert!(
                mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-3,
                "{mean} {var}"
            );
        }
    }
}
