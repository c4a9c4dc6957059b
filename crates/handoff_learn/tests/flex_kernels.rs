//! The patched Flex kernels (vendor/burn-flex: conv2d forward and gradients, batch norm) against
//! direct references: a convolution written as its definition, gradients as finite differences
//! of a loss, batch norm computed in f64.
use burn::prelude::*;
use burn::tensor::module::{batch_norm, batch_norm_train, conv2d};
use burn::tensor::ops::ConvOptions;
use burn::tensor::{DType, FloatDType};
use handoff_learn::{inference_device, training_device};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Copy, Debug)]
struct Conv {
    batch: usize,
    c_in: usize,
    hw: [usize; 2],
    c_out: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [(usize, usize); 2],
    dilation: [usize; 2],
    groups: usize,
}

impl Conv {
    /// Stride 1, no padding or dilation, one group.
    fn new(batch: usize, c_in: usize, hw: [usize; 2], c_out: usize, kernel: [usize; 2]) -> Self {
        Conv {
            batch,
            c_in,
            hw,
            c_out,
            kernel,
            stride: [1, 1],
            padding: [(0, 0), (0, 0)],
            dilation: [1, 1],
            groups: 1,
        }
    }

    fn stride(self, stride: [usize; 2]) -> Self {
        Conv { stride, ..self }
    }

    fn padding(self, padding: [(usize, usize); 2]) -> Self {
        Conv { padding, ..self }
    }

    fn dilation(self, dilation: [usize; 2]) -> Self {
        Conv { dilation, ..self }
    }

    fn out(&self) -> [usize; 2] {
        let f = |i: usize| {
            let (b, e) = self.padding[i];
            (self.hw[i] + b + e - self.dilation[i] * (self.kernel[i] - 1) - 1) / self.stride[i] + 1
        };
        [f(0), f(1)]
    }

    fn options(&self) -> ConvOptions<2> {
        ConvOptions::new_with_padding(self.stride, self.padding, self.dilation, self.groups)
    }

    fn weight_shape(&self) -> [usize; 4] {
        let [kh, kw] = self.kernel;
        [self.c_out, self.c_in / self.groups, kh, kw]
    }

    fn x_len(&self) -> usize {
        self.batch * self.c_in * self.hw[0] * self.hw[1]
    }

    fn w_len(&self) -> usize {
        self.weight_shape().iter().product()
    }

    fn y_len(&self) -> usize {
        let [oh, ow] = self.out();
        self.batch * self.c_out * oh * ow
    }

    /// The convolution by its definition, in f64.
    fn reference(&self, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f64> {
        let mut y: Vec<f64> = (0..self.y_len())
            .map(|i| b[i / self.plane_out() % self.c_out] as f64)
            .collect();
        self.for_each_tap(|xi, wi, yi| y[yi] += x[xi] as f64 * w[wi] as f64);
        y
    }

    /// The gradients of `Σ r · conv(x, w)` with respect to `x` and `w`, in f64, from the
    /// definition (each tap `y += x · w` passes `r` back to both factors).
    fn reference_gradients(&self, x: &[f32], w: &[f32], r: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let (mut dx, mut dw) = (vec![0.0; x.len()], vec![0.0; w.len()]);
        self.for_each_tap(|xi, wi, yi| {
            dx[xi] += r[yi] as f64 * w[wi] as f64;
            dw[wi] += r[yi] as f64 * x[xi] as f64;
        });
        (dx, dw)
    }

    fn plane_out(&self) -> usize {
        let [oh, ow] = self.out();
        oh * ow
    }

    /// Calls `tap(x index, weight index, y index)` for every product the convolution sums.
    fn for_each_tap(&self, mut tap: impl FnMut(usize, usize, usize)) {
        let ([h, wd], [oh, ow], [kh, kw]) = (self.hw, self.out(), self.kernel);
        let (cig, cog) = (self.c_in / self.groups, self.c_out / self.groups);
        for n in 0..self.batch {
            for co in 0..self.c_out {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let yi = ((n * self.c_out + co) * oh + oy) * ow + ox;
                        for cj in 0..cig {
                            let ci = co / cog * cig + cj;
                            for ky in 0..kh {
                                for kx in 0..kw {
                                    let iy = (oy * self.stride[0] + ky * self.dilation[0]) as isize
                                        - self.padding[0].0 as isize;
                                    let ix = (ox * self.stride[1] + kx * self.dilation[1]) as isize
                                        - self.padding[1].0 as isize;
                                    if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                        continue;
                                    }
                                    let xi =
                                        ((n * self.c_in + ci) * h + iy as usize) * wd + ix as usize;
                                    let wi = ((co * cig + cj) * kh + ky) * kw + kx;
                                    tap(xi, wi, yi);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

fn random(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// Random input, weight, bias and loss weights `r` (the tests' loss is `Σ r · y`) for `case`.
fn random_problem(case: &Conv, rng: &mut ChaCha8Rng) -> [Vec<f32>; 4] {
    [
        random(case.x_len(), rng),
        random(case.w_len(), rng),
        random(case.c_out, rng),
        random(case.y_len(), rng),
    ]
}

fn tensor<const D: usize>(values: &[f32], shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values.to_vec(), shape), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

fn assert_close(got: &[f32], want: &[f64], tolerance: f64, what: &str) {
    let got: Vec<f64> = got.iter().map(|&g| g as f64).collect();
    assert_close_f64(&got, want, tolerance, what);
}

fn assert_close_f64(got: &[f64], want: &[f64], tolerance: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        assert!(
            err <= tolerance * (1.0 + w.abs()),
            "{what}[{i}]: {g} vs {w}"
        );
    }
}

fn cases() -> Vec<Conv> {
    vec![
        // The encoder's layers: kernel 3, no padding, stride 2 then 1.
        Conv::new(3, 6, [13, 11], 5, [3, 3]).stride([2, 2]),
        Conv::new(2, 4, [9, 9], 4, [3, 3]),
        // Asymmetric padding, a rectangular kernel, mixed strides and dilation.
        Conv::new(2, 4, [9, 10], 3, [3, 2])
            .stride([1, 2])
            .padding([(1, 2), (0, 1)])
            .dilation([1, 2]),
        Conv::new(1, 3, [8, 8], 2, [3, 3])
            .stride([3, 1])
            .padding([(2, 2), (2, 2)])
            .dilation([2, 1]),
        // A width stride other than 1 and 2 (the strided gather's general path).
        Conv::new(2, 3, [7, 11], 2, [2, 3])
            .stride([2, 3])
            .padding([(0, 0), (1, 1)]),
        // Groups.
        Conv {
            groups: 2,
            ..Conv::new(2, 6, [9, 8], 4, [3, 3])
                .stride([2, 1])
                .padding([(1, 1), (0, 2)])
        },
    ]
}

/// Single samples large enough (over 2^20 multiply-adds) that the forward pass splits them into
/// bands of output rows across threads.
fn single_sample_cases() -> Vec<Conv> {
    vec![
        Conv::new(1, 8, [34, 64], 16, [3, 3]).stride([1, 2]),
        Conv {
            groups: 2,
            ..Conv::new(1, 8, [48, 48], 16, [3, 3]).padding([(1, 2), (0, 1)])
        },
    ]
}

#[test]
fn conv2d_forward_matches_the_definition_on_both_devices() {
    // The cases run one after another on the same threads, so each reuses the im2col scratch
    // buffers an earlier (often larger, padded differently) case left behind.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for case in cases().into_iter().chain(single_sample_cases()) {
        let (x, w, b) = (
            random(case.x_len(), &mut rng),
            random(case.w_len(), &mut rng),
            random(case.c_out, &mut rng),
        );
        let want = case.reference(&x, &w, &b);
        for device in [inference_device(), training_device()] {
            let [h, wd] = case.hw;
            let y = conv2d(
                tensor(&x, [case.batch, case.c_in, h, wd], &device),
                tensor(&w, case.weight_shape(), &device),
                Some(tensor(&b, [case.c_out], &device)),
                case.options(),
            );
            let [oh, ow] = case.out();
            assert_eq!(y.dims(), [case.batch, case.c_out, oh, ow], "{case:?}");
            assert_close(&values(y), &want, 1e-5, &format!("{case:?}"));
        }
    }
}

#[test]
fn conv2d_gradients_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let device = training_device();
    for case in cases() {
        let [x, w, b, r] = random_problem(&case, &mut rng);
        let [h, wd] = case.hw;
        let [oh, ow] = case.out();
        let xt = tensor(&x, [case.batch, case.c_in, h, wd], &device).require_grad();
        let wt = tensor(&w, case.weight_shape(), &device).require_grad();
        let bt = tensor(&b, [case.c_out], &device).require_grad();
        let y = conv2d(xt.clone(), wt.clone(), Some(bt.clone()), case.options());
        let loss = (y * tensor(&r, [case.batch, case.c_out, oh, ow], &device)).sum();
        let grads = loss.backward();
        // loss = Σ r · conv(x, w) + b is linear in each of x, w, b: a unit step is exact.
        let loss_of = |x: &[f32], w: &[f32], b: &[f32]| -> f64 {
            case.reference(x, w, b)
                .iter()
                .zip(&r)
                .map(|(y, r)| y * *r as f64)
                .sum()
        };
        let base = loss_of(&x, &w, &b);
        let step = |v: &[f32], i: usize| {
            let mut v = v.to_vec();
            v[i] += 1.0;
            v
        };
        let dx: Vec<f64> = (0..x.len())
            .map(|i| loss_of(&step(&x, i), &w, &b) - base)
            .collect();
        let dw: Vec<f64> = (0..w.len())
            .map(|i| loss_of(&x, &step(&w, i), &b) - base)
            .collect();
        let db: Vec<f64> = (0..b.len())
            .map(|i| loss_of(&x, &w, &step(&b, i)) - base)
            .collect();
        let grad = |t: &Tensor<4>| values(t.grad(&grads).expect("gradient"));
        assert_close(&grad(&xt), &dx, 1e-4, &format!("dx {case:?}"));
        assert_close(&grad(&wt), &dw, 1e-4, &format!("dw {case:?}"));
        assert_close(
            &values(bt.grad(&grads).expect("bias gradient")),
            &db,
            1e-4,
            &format!("db {case:?}"),
        );
    }
}

/// Convolutions of 16 or more input and output channels over more than one sample run as shifted
/// GEMMs on phase planes of the input (no im2col): the encoders' stride-1 and stride-2 layers,
/// padded, rectangular, stride-3 and uneven ones whose phases differ in size, and stride-1 ones
/// padded by more than the kernel reaches (their input gradient is gathered from the padded
/// output gradient).
#[test]
fn shifted_gemm_convolutions_and_their_gradients_match_the_definition() {
    let cases = [
        Conv::new(3, 16, [24, 24], 16, [3, 3]),
        Conv::new(2, 16, [49, 49], 18, [3, 3]).stride([2, 2]),
        Conv::new(2, 17, [12, 15], 16, [3, 2])
            .stride([1, 2])
            .padding([(1, 2), (0, 1)]),
        Conv::new(3, 16, [13, 11], 19, [4, 5])
            .stride([3, 2])
            .padding([(2, 0), (2, 2)]),
        Conv::new(2, 20, [10, 9], 16, [1, 1]).stride([2, 1]),
        Conv::new(3, 16, [9, 12], 17, [3, 4]).padding([(4, 1), (0, 3)]),
        Conv::new(2, 18, [7, 8], 16, [2, 3]).padding([(1, 0), (2, 2)]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for case in cases {
        check_against_definition(&case, &mut rng, FloatDType::F32, 1e-4);
    }
}

/// The output and both gradients of `case` on random data, on the training device in `dtype`,
/// against the definition (relative tolerance `tolerance`).
fn check_against_definition(case: &Conv, rng: &mut ChaCha8Rng, dtype: FloatDType, tolerance: f64) {
    let device = training_device();
    let [x, w, b, r] = random_problem(case, rng);
    let [h, wd] = case.hw;
    let [oh, ow] = case.out();
    let typed = |values: &[f32], shape: [usize; 4]| tensor(values, shape, &device).cast(dtype);
    let xt = typed(&x, [case.batch, case.c_in, h, wd]).require_grad();
    let wt = typed(&w, case.weight_shape()).require_grad();
    let bias = tensor(&b, [case.c_out], &device).cast(dtype);
    let y = conv2d(xt.clone(), wt.clone(), Some(bias), case.options());
    assert_eq!(y.dims(), [case.batch, case.c_out, oh, ow], "{case:?}");
    assert_eq!(y.dtype(), DType::from(dtype), "{case:?}");
    let as_f64 = |t: Tensor<4>| {
        t.into_data()
            .convert::<f64>()
            .try_to_vec::<f64>()
            .expect("float tensor")
    };
    assert_close_f64(
        &as_f64(y.clone()),
        &case.reference(&x, &w, &b),
        tolerance,
        &format!("y {case:?}"),
    );
    let loss = (y * typed(&r, [case.batch, case.c_out, oh, ow])).sum();
    let grads = loss.backward();
    let (dx, dw) = case.reference_gradients(&x, &w, &r);
    let grad = |t: &Tensor<4>| as_f64(t.grad(&grads).expect("gradient"));
    assert_close_f64(&grad(&xt), &dx, tolerance, &format!("dx {case:?}"));
    assert_close_f64(&grad(&wt), &dw, tolerance, &format!("dw {case:?}"));
}

/// Stride-1 convolutions with fewer than 16 input or output channels run directly on the NCHW
/// planes (register blocks of 4 rows × 16 columns, the last block of a side overlapping): the
/// CycleGAN's 7 × 7 layers from and to RGB at 100 × 100, padded and rectangular ones whose sides
/// are not multiples of the block, one output channel, and batch 1.
#[test]
fn direct_convolutions_and_their_gradients_match_the_definition() {
    let cases = [
        Conv::new(2, 3, [106, 106], 8, [7, 7]),
        Conv::new(2, 8, [106, 106], 3, [7, 7]),
        Conv::new(2, 8, [40, 37], 3, [7, 7]).padding([(3, 2), (1, 6)]),
        Conv::new(3, 5, [21, 18], 12, [4, 5]).padding([(0, 3), (4, 0)]),
        Conv::new(1, 20, [20, 30], 1, [3, 3]),
        Conv::new(2, 4, [6, 17], 9, [1, 1]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for case in cases {
        check_against_definition(&case, &mut rng, FloatDType::F32, 1e-4);
    }
}

/// The direct convolutions' portable loop (taken for `f64`, and for `f32` on a machine without
/// AVX2 and FMA) against the definition, output and both gradients.
#[test]
fn direct_convolutions_in_f64_match_the_definition() {
    let cases = [
        Conv::new(2, 8, [40, 37], 3, [7, 7]).padding([(3, 2), (1, 6)]),
        Conv::new(3, 5, [21, 18], 12, [4, 5]).padding([(0, 3), (4, 0)]),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for case in cases {
        check_against_definition(&case, &mut rng, FloatDType::F64, 1e-9);
    }
}

/// Convolutions whose im2col matrix is over 2^20 elements run one band of output rows at a
/// time: a CycleGAN-like 7 × 7 layer at 100 × 100 with a column stride of 2, and a padded,
/// strided, grouped one whose last band is short.
#[test]
fn banded_convolutions_and_their_gradients_match_the_definition() {
    let cases = [
        Conv::new(2, 8, [106, 106], 3, [7, 7]).stride([1, 2]),
        Conv {
            groups: 2,
            ..Conv::new(1, 8, [200, 110], 4, [5, 5])
                .stride([1, 2])
                .padding([(2, 2), (1, 3)])
        },
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in cases {
        let [kh, kw] = case.kernel;
        assert!(case.c_in / case.groups * kh * kw * case.plane_out() > 1 << 20);
        check_against_definition(&case, &mut rng, FloatDType::F32, 1e-4);
    }
}

/// Batch norm with batch statistics, in f64: `[batch, channels, plane]`.
fn batch_norm_reference(
    x: &[f32],
    dims: [usize; 3],
    gamma: &[f32],
    beta: &[f32],
    eps: f64,
) -> Vec<f64> {
    let [n, c, p] = dims;
    let at = |i: usize, ch: usize, j: usize| (i * c + ch) * p + j;
    let mut y = vec![0.0; x.len()];
    for ch in 0..c {
        let items: Vec<usize> = (0..n)
            .flat_map(|i| (0..p).map(move |j| at(i, ch, j)))
            .collect();
        let mean = items.iter().map(|&k| x[k] as f64).sum::<f64>() / items.len() as f64;
        let var = items
            .iter()
            .map(|&k| (x[k] as f64 - mean).powi(2))
            .sum::<f64>()
            / items.len() as f64;
        for &k in &items {
            y[k] = (x[k] as f64 - mean) / (var + eps).sqrt() * gamma[ch] as f64 + beta[ch] as f64;
        }
    }
    y
}

#[test]
fn batch_norm_train_and_its_gradients_match_an_f64_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let device = training_device();
    let eps = 1e-5;
    for dims in [[4, 3, 50], [32, 16, 1], [8, 5, 900]] {
        let [n, c, p] = dims;
        let x: Vec<f32> = random(n * c * p, &mut rng)
            .iter()
            .map(|v| v * 3.0 + 1.0)
            .collect();
        let (gamma, beta) = (random(c, &mut rng), random(c, &mut rng));
        let r = random(x.len(), &mut rng);
        let xt = tensor(&x, [n, c, p], &device).require_grad();
        let gt = tensor(&gamma, [c], &device).require_grad();
        let bt = tensor(&beta, [c], &device).require_grad();
        let out = batch_norm_train(xt.clone(), gt.clone(), bt.clone(), eps);
        assert_close(
            &values(out.output.clone()),
            &batch_norm_reference(&x, dims, &gamma, &beta, eps),
            1e-5,
            "output",
        );
        let grads = (out.output * tensor(&r, [n, c, p], &device))
            .sum()
            .backward();
        let loss_of = |x: &[f32], g: &[f32], b: &[f32]| -> f64 {
            batch_norm_reference(x, dims, g, b, eps)
                .iter()
                .zip(&r)
                .map(|(y, r)| y * *r as f64)
                .sum()
        };
        let h = 1e-2;
        let central = |f: &dyn Fn(f32) -> f64| (f(h) - f(-h)) / (2.0 * h as f64);
        let shifted = |v: &[f32], i: usize, d: f32| {
            let mut v = v.to_vec();
            v[i] += d;
            v
        };
        let dx = values(xt.grad(&grads).expect("x gradient"));
        for i in (0..x.len()).step_by(x.len() / 40 + 1) {
            let want = central(&|d| loss_of(&shifted(&x, i, d), &gamma, &beta));
            assert_close(&dx[i..i + 1], &[want], 2e-3, &format!("dx {dims:?}"));
        }
        let dg = values(gt.grad(&grads).expect("gamma gradient"));
        let db = values(bt.grad(&grads).expect("beta gradient"));
        for ch in 0..c {
            let want = central(&|d| loss_of(&x, &shifted(&gamma, ch, d), &beta));
            assert_close(&dg[ch..ch + 1], &[want], 2e-3, &format!("dgamma {dims:?}"));
            let want = central(&|d| loss_of(&x, &gamma, &shifted(&beta, ch, d)));
            assert_close(&db[ch..ch + 1], &[want], 2e-3, &format!("dbeta {dims:?}"));
        }
    }
}

#[test]
fn batch_norm_with_given_statistics_normalizes_by_them() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let device = inference_device();
    let (n, c, p) = (3, 4, 6);
    let x = random(n * c * p, &mut rng);
    let (gamma, beta, mean) = (
        random(c, &mut rng),
        random(c, &mut rng),
        random(c, &mut rng),
    );
    let var: Vec<f32> = random(c, &mut rng).iter().map(|v| v.abs() + 0.1).collect();
    let y = batch_norm(
        tensor(&x, [n, c, p], &device),
        tensor(&gamma, [c], &device),
        tensor(&beta, [c], &device),
        tensor(&mean, [c], &device),
        tensor(&var, [c], &device),
        1e-5,
    );
    let want: Vec<f64> = (0..x.len())
        .map(|k| {
            let ch = k / p % c;
            (x[k] as f64 - mean[ch] as f64) / (var[ch] as f64 + 1e-5).sqrt() * gamma[ch] as f64
                + beta[ch] as f64
        })
        .collect();
    assert_close(&values(y), &want, 1e-5, "eval batch norm");
}

#[test]
fn few_rows_against_a_long_inner_dimension_match_an_f64_product() {
    // Batch-1 inference through a wide feed-forward layer: the product is split along its inner
    // dimension across threads.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (k, n) = (20_003, 7);
    for m in [1, 3] {
        let (a, b) = (random(m * k, &mut rng), random(k * n, &mut rng));
        let want: Vec<f64> = (0..m * n)
            .map(|i| {
                let (r, c) = (i / n, i % n);
                (0..k)
                    .map(|j| f64::from(a[r * k + j]) * f64::from(b[j * n + c]))
                    .sum()
            })
            .collect();
        let device = inference_device();
        let got = tensor(&a, [m, k], &device).matmul(tensor(&b, [k, n], &device));
        assert_close(&values(got), &want, 1e-3, &format!("{m} x {k} x {n}"));
    }
}
