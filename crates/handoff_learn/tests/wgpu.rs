//! The wgpu backend trains the same networks as the CPU: 20 toy inverse-model and BC steps on
//! each, the same seed, the losses compared. Built only with `--features wgpu`; on a machine
//! without a GPU, Mesa's software Vulkan (lavapipe) runs it.
#![cfg(feature = "wgpu")]
mod common;

use common::*;
use handoff_core::{Embodiment, EpisodeKind};
use handoff_learn::*;
use std::path::Path;

fn losses(run: &Path) -> Vec<(f32, Option<f32>)> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].parse().unwrap(), f[2].parse().ok())
        })
        .collect()
}

fn close(a: f32, b: f32, tolerance: f32) -> bool {
    (a - b).abs() <= tolerance * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn wgpu_trains_the_inverse_model_and_the_policy_as_the_cpu_does() {
    let tmp = tempfile::tempdir().unwrap();
    let play = dataset(4, 12, 1, Embodiment::Robot, EpisodeKind::Play);
    let demos = dataset(4, 12, 2, Embodiment::Robot, EpisodeKind::Demo);
    let (play_dir, demo_dir) = (tmp.path().join("play"), tmp.path().join("demos"));
    play.write(&play_dir, handoff_core::WriteMode::CreateNew)
        .unwrap();
    demos
        .write(&demo_dir, handoff_core::WriteMode::CreateNew)
        .unwrap();
    let play = [InputDataset::read(&play_dir).unwrap()];
    let demos = [InputDataset::read(&demo_dir).unwrap()];
    let opts = RunOptions::default();
    let mut runs = vec![];
    for compute in [Compute::Cpu, Compute::Wgpu] {
        set_compute(compute).unwrap();
        let idm = tmp.path().join(format!("idm_{compute:?}"));
        let bc = tmp.path().join(format!("bc_{compute:?}"));
        train_idm(&idm_config(20), &play, &idm, opts).unwrap();
        train_bc(&bc_config(20), &demos, &bc, opts).unwrap();
        runs.push((losses(&idm), losses(&bc)));
    }
    set_compute(Compute::Cpu).unwrap();
    let (cpu, gpu) = (&runs[0], &runs[1]);
    for (a, b) in [(&cpu.0, &gpu.0), (&cpu.1, &gpu.1)] {
        assert_eq!(a.len(), b.len());
        // Sums in another order drift apart step by step: 1e-3 after the first 10 steps
        // (measured 2e-4), 2 % after 20 (measured 0.7 % for the policy's NLL).
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            let tolerance = if i == 0 { 1e-3 } else { 2e-2 };
            assert!(
                close(x.0, y.0, tolerance),
                "train loss cpu {a:?} vs wgpu {b:?}"
            );
            let val = x.1.zip(y.1).is_none_or(|(p, q)| close(p, q, tolerance));
            assert!(val, "validation loss cpu {a:?} vs wgpu {b:?}");
        }
    }
}
