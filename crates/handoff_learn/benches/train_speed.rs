//! Training throughput (forward + backward + Adam, batch 64 unless `BENCH_BATCH` says otherwise) of the paper-size inverse model
//! and BC policy, plus batch-1 policy inference latency, on the Flex CPU backend.
//!
//! `cargo bench --profile dev -p handoff_learn --bench train_speed --features mimalloc` (the allocator
//! the `handoff` binary ships with; leave the feature out to measure glibc malloc).
//! Environment: `BENCH_STEPS` (timed steps, default 3), `BENCH_PRESET` (`paper` or `cpu`, default
//! both), `BENCH_BATCH` (batch size, default 64), `BENCH_NETS` (`idm`, `bc` or both, default
//! both; for profiling one network), `RAYON_NUM_THREADS` (threads of the Flex kernels).
//! The PyTorch side is `scripts/bench_torch.py`; `scripts/bench_train.sh` runs both.
use burn::module::Module;
use burn::optim::GradientsParams;
use handoff_core::Frame;
use handoff_learn::bc::BcTask;
use handoff_learn::data::{BcSample, IdmSample};
use handoff_learn::idm::IdmTask;
use handoff_learn::train::{adam, TrainTask};
use handoff_learn::{inference_device, training_device, BcTrainConfig, IdmTrainConfig, Preset};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::marker::PhantomData;
use std::time::Instant;

#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Batch size of the timed training steps (`BENCH_BATCH`, default 64).
fn batch_size() -> usize {
    std::env::var("BENCH_BATCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(64)
}

fn frames(n: usize, rng: &mut ChaCha8Rng) -> Vec<Frame> {
    (0..n)
        .map(|_| {
            Frame::new(100, 100, (0..30000).map(|_| rng.random()).collect())
                .unwrap_or_else(|_| Frame::black(100, 100))
        })
        .collect()
}

/// Times `steps` training steps after one warm-up step; returns samples/s.
fn time_steps<T: TrainTask>(
    task: &T,
    mut model: T::Model,
    batch: &[&T::Sample],
    steps: usize,
    rng: &mut ChaCha8Rng,
) -> f64 {
    let device = training_device();
    let defaults = handoff_learn::IdmTrainConfig::preset(handoff_learn::Preset::Cpu)
        .expect("the cpu preset parses");
    let mut optim = adam(&defaults.train);
    let mut run = |model: T::Model, rng: &mut ChaCha8Rng| {
        let loss = task.batch_loss(&model, batch, Some(rng), &device);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        optim.step(1e-3, model, grads)
    };
    model = run(model, rng);
    let start = Instant::now();
    for _ in 0..steps {
        model = run(model, rng);
    }
    let _ = model;
    (steps * batch.len()) as f64 / start.elapsed().as_secs_f64()
}

fn bench_preset(preset: Preset, name: &str, steps: usize) {
    let batch = batch_size();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let images = frames(batch + 1, &mut rng);
    let action = vec![0.1, -0.2, 0.3, 1.0];
    let Ok(idm) = IdmTrainConfig::preset(preset) else {
        return eprintln!("idm preset {name} failed to load");
    };
    let Ok(bc) = BcTrainConfig::preset(preset) else {
        return eprintln!("bc preset {name} failed to load");
    };
    let device = training_device();

    let pairs: Vec<IdmSample> = (0..batch)
        .map(|i| IdmSample {
            first: &images[i],
            second: &images[i + 1],
            action: action.clone(),
        })
        .collect();
    let pair_refs: Vec<&IdmSample> = pairs.iter().collect();
    let Ok(net) = idm.resolve([100, 100], 4) else {
        return;
    };
    let task = IdmTask {
        mask: idm.mask,
        shift: idm.shift,
        samples: PhantomData,
    };
    if wanted("idm") {
        let rate = time_steps(&task, net.init(&device), &pair_refs, steps, &mut rng);
        println!("handoff {name} idm train samples_per_s {rate:.2}");
    }
    if !wanted("bc") {
        return;
    }

    let samples: Vec<BcSample> = (0..batch)
        .map(|i| BcSample {
            image: &images[i],
            grasp_state: 1.0,
            action: action.clone(),
            human: false,
        })
        .collect();
    let refs: Vec<&BcSample> = samples.iter().collect();
    let Ok(net) = bc.resolve([100, 100], 4) else {
        return;
    };
    let task = BcTask {
        objective: bc.objective,
        robot_share: None,
        mask: bc.mask,
        shift: bc.shift,
        samples: PhantomData,
    };
    let rate = time_steps(&task, net.init(&device), &refs, steps, &mut rng);
    println!("handoff {name} bc train samples_per_s {rate:.2}");

    let policy = net.init(&inference_device()).valid();
    let one = [refs[0]];
    let infer = |p: &handoff_learn::nets::bc::BcPolicyNet| {
        let loss = task.batch_loss(p, &one, None, &inference_device());
        let _: f32 = loss.into_scalar();
    };
    infer(&policy);
    let n = 20;
    let start = Instant::now();
    (0..n).for_each(|_| infer(&policy));
    println!(
        "handoff {name} bc infer_batch1_ms {:.2}",
        start.elapsed().as_secs_f64() * 1000.0 / n as f64
    );
}

/// Whether `BENCH_NETS` (default: every network) names `net`.
fn wanted(net: &str) -> bool {
    std::env::var("BENCH_NETS").map_or(true, |nets| nets.split(',').any(|n| n.trim() == net))
}

fn main() {
    #[cfg(feature = "mimalloc")]
    handoff_learn::keep_freed_memory();
    let steps = std::env::var("BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let which = std::env::var("BENCH_PRESET").unwrap_or_default();
    if which.is_empty() || which == "cpu" {
        bench_preset(Preset::Cpu, "cpu", steps);
    }
    if which.is_empty() || which == "paper" {
        bench_preset(Preset::Paper, "paper", steps);
    }
}
