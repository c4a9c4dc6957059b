//! Per-op timing of the Flex kernels on the paper-size BC policy's layer shapes (conv, the
//! first feed-forward matmul, batch norm, ReLU), inference device.
//!
//! `cargo run --profile dev -p handoff_learn --example op_timing` (env `B`: batch, default 1;
//! `RAYON_NUM_THREADS`: threads).
use burn::prelude::*;
use burn::tensor::module::conv2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::Distribution;
use std::time::Instant;

fn time<F: FnMut()>(name: &str, mut f: F) {
    f();
    let n = 50;
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    println!(
        "{name:40} {:8.3} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}

fn main() {
    let d = handoff_learn::inference_device();
    let b: usize = std::env::var("B")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let shapes = [
        (3usize, 100usize, 2usize),
        (32, 49, 1),
        (32, 47, 1),
        (32, 45, 1),
    ];
    for (ci, hw, s) in shapes {
        let x: Tensor<4> = Tensor::random([b, ci, hw, hw], Distribution::Default, &d);
        let w: Tensor<4> = Tensor::random([32, ci, 3, 3], Distribution::Default, &d);
        let bias: Tensor<1> = Tensor::random([32], Distribution::Default, &d);
        time(&format!("conv b{b} {ci}x{hw} s{s}"), || {
            let y = conv2d(
                x.clone(),
                w.clone(),
                Some(bias.clone()),
                ConvOptions::new([s, s], [0, 0], [1, 1], 1),
            );
            let _ = y.into_data();
        });
    }
    let x: Tensor<2> = Tensor::random([b, 32 * 43 * 43], Distribution::Default, &d);
    let w: Tensor<2> = Tensor::random([32 * 43 * 43, 50], Distribution::Default, &d);
    time(&format!("matmul b{b} 59168x50"), || {
        let _ = x.clone().matmul(w.clone()).into_data();
    });
    let x: Tensor<4> = Tensor::random([b, 32, 43, 43], Distribution::Default, &d);
    let g: Tensor<1> = Tensor::ones([32], &d);
    time(&format!("batch_norm b{b} 32x43x43"), || {
        let _ = burn::tensor::module::batch_norm(
            x.clone(),
            g.clone(),
            g.clone(),
            g.clone(),
            g.clone(),
            1e-5,
        )
        .into_data();
    });
    time(&format!("relu b{b} 32x43x43"), || {
        let _ = burn::tensor::activation::relu(x.clone()).into_data();
    });
}
