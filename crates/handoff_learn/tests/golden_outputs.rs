//! Golden outputs: the shipped `cpu`-preset inverse model and policy, initialized from a fixed
//! seed, give the stored outputs on a fixed input. A change to the layers, the initialization, the
//! batch norm or burn itself shows up here first.
//!
//! Regenerate after an intended change with `HANDOFF_UPDATE_GOLDEN=1 cargo test -p handoff_learn --test golden_outputs`.
use burn::prelude::*;
use handoff_learn::nets::seeded_init;
use handoff_learn::{inference_device, BcTrainConfig, IdmTrainConfig, Preset};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

const BATCH: usize = 2;
const TOLERANCE: f32 = 1e-4;

#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Golden {
    idm_actions: Vec<f32>,
    bc_mean: Vec<f32>,
    bc_log_std: Vec<f32>,
}

/// Pixels already normalized to [-0.5, 0.5], from a fixed stream.
fn input(channels: usize, seed: u64) -> Tensor<4> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let values: Vec<f32> = (0..BATCH * channels * 100 * 100)
        .map(|_| rng.random_range(-0.5..0.5))
        .collect();
    Tensor::from_data(
        TensorData::new(values, [BATCH, channels, 100, 100]),
        &inference_device(),
    )
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

fn compute() -> Golden {
    let device = inference_device();
    let idm = IdmTrainConfig::preset(Preset::Cpu)
        .unwrap()
        .resolve([100, 100], 4)
        .unwrap();
    let idm = seeded_init(idm.init(&device), 7);
    let bc = BcTrainConfig::preset(Preset::Cpu)
        .unwrap()
        .resolve([100, 100], 4)
        .unwrap();
    let bc = seeded_init(bc.init(&device), 7);
    let grasp = Tensor::from_data(TensorData::new(vec![1.0f32, -1.0], [BATCH, 1]), &device);
    let dist = bc.forward(input(3, 2), grasp);
    Golden {
        idm_actions: values(idm.forward(input(6, 1))),
        bc_mean: values(dist.mean),
        bc_log_std: values(dist.log_std),
    }
}

fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= TOLERANCE * (1.0 + y.abs()))
}

#[test]
fn seeded_networks_give_the_stored_outputs() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/net_outputs.json");
    let got = compute();
    assert!(
        got.idm_actions
            .iter()
            .chain(&got.bc_mean)
            .all(|v| v.is_finite()),
        "{got:?}"
    );
    if std::env::var_os("HANDOFF_UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap()).unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (regenerate with HANDOFF_UPDATE_GOLDEN=1)",
            path.display()
        )
    });
    let want: Golden = serde_json::from_str(&text).unwrap();
    assert!(
        close(&got.idm_actions, &want.idm_actions),
        "inverse model: got {:?}, stored {:?}",
        got.idm_actions,
        want.idm_actions
    );
    assert!(
        close(&got.bc_mean, &want.bc_mean),
        "policy mean: got {:?}, stored {:?}",
        got.bc_mean,
        want.bc_mean
    );
    assert!(
        close(&got.bc_log_std, &want.bc_log_std),
        "policy log-std: got {:?}, stored {:?}",
        got.bc_log_std,
        want.bc_log_std
    );
}
