//! Networks, the one training loop, human-video labeling, the trained policy and evaluation for
//! handoff, on burn (Flex CPU backend by default; [`set_compute`] for wgpu or CUDA builds).
//!
//! The pipeline of the paper ("Giving Robots a Hand", CoRL 2023):
//! 1. [`train_idm`]: an inverse dynamics model on robot play, `(o_t, o_{t+1}) -> a_t`, L1 loss.
//! 2. [`label`]: the inverse model labels human demos; the grasp state of each labeled
//!    observation is the previous predicted gripper action. [`write_label_report`] writes the
//!    label quality (where simulated humans carry true actions).
//! 3. [`train_bc`]: a BC policy (Gaussian NLL) on robot demos plus labeled human demos.
//! 4. [`TrainedPolicy::load`] + [`evaluate`]: roll the policy out in any [`handoff_core::Env`].
//!
//! Both networks are trained by the same loop ([`train::train`], one [`train::TrainTask`] impl
//! each); every run writes a run folder whose layout [`run_dir::RunDir`] owns (see [`run`] for
//! how one is started, replaced or resumed).
//!
//! ```no_run
//! use handoff_learn::{label, train_bc, train_idm, BcTrainConfig, IdmTrainConfig, InputDataset, Preset, RunOptions, TrainedPolicy};
//! use handoff_core::output::OnExisting;
//! # fn main() -> handoff_learn::Result<()> {
//! use std::path::Path;
//! let play = InputDataset::read("data/play")?;
//! let robot_demos = InputDataset::read("data/robot_demos")?;
//! let human_demos = InputDataset::read("data/human_demos")?;
//! let opts = RunOptions { progress: true, on_existing: OnExisting::Refuse, ..RunOptions::default() };
//! train_idm(&IdmTrainConfig::preset(Preset::Cpu)?, &[play], Path::new("runs/idm"), opts)?;
//! let labeling = label(Path::new("runs/idm"), &human_demos.dataset)?;
//! let labeled = InputDataset::new("data/human_demos_labeled", labeling.labeled);
//! train_bc(&BcTrainConfig::preset(Preset::Cpu)?, &[robot_demos, labeled], Path::new("runs/bc"), opts)?;
//! let policy = TrainedPolicy::load(Path::new("runs/bc"))?;
//! # let _ = policy; Ok(()) }
//! ```
#![deny(missing_docs)]

pub mod bc;
pub mod checkpoint;
pub mod config;
pub mod cyclegan;
pub mod data;
pub mod ema;
mod error;
pub mod eval;
pub mod idm;
mod json;
pub mod label;
pub mod metrics;
pub mod nets;
pub mod offline;
pub mod plot;
pub mod policy;
pub mod preprocessing;
pub mod run;
pub mod run_dir;
pub mod train;
pub mod training_data;
pub mod weights;

/// The revision of what this crate computes from given inputs and configs: the networks'
/// weights after training (kernels, loss, sampling, augmentation, optimizer), the labels and
/// translations they produce and the actions a trained policy takes. Bumped whenever a change
/// alters those bits, so that cached experiment stages keyed on it are computed again (stage
/// keys hash their inputs, not the code that runs them).
///
/// 1: the first keyed revision (2026-12-21).
pub const LEARN_REVISION: u32 = 1;

/// Makes mimalloc, the global allocator of the `handoff` binary and the benchmarks, keep the
/// memory a training step frees for the next step instead of returning it to the OS after 1 s
/// (its default; a paper-size policy step at batch 64 takes longer than that): otherwise every
/// step page-faults and zeroes its tens of MB of activations again, about 600 faults a step.
#[cfg(feature = "mimalloc")]
pub fn keep_freed_memory() {
    /// `mi_option_purge_delay` in the `mimalloc.h` of mimalloc v3, which libmimalloc-sys 0.1.49
    /// (pinned in Cargo.lock) builds.
    const PURGE_DELAY: core::ffi::c_int = 15;
    extern "C" {
        fn mi_option_set(option: core::ffi::c_int, value: core::ffi::c_long);
    }
    // SAFETY: mi_option_set stores one option value (-1: never purge); mimalloc is linked in
    // whenever this feature is on.
    unsafe { mi_option_set(PURGE_DELAY, -1) }
}

pub use bc::train_bc;
pub use config::{
    BcObjective, BcSizes, BcTrainConfig, EncoderSizes, IdmTrainConfig, Memory, NetworkSizes,
    Preset, TrainConfig, TrainFileConfig,
};
pub use cyclegan::{train_cyclegan, CycleGanSizes, CycleGanTrainConfig, Translator};
pub use error::{LearnError, Result};
pub use eval::{evaluate, Rollout};
pub use handoff_core::output::OnExisting;
pub use handoff_vision::{MaskSpec, ShiftSpec};
pub use idm::train_idm;
pub use label::{
    check_inverse_model, label, write_label_report, IdmCheck, LabelReport, LabelReportFiles,
    Labeler, Labeling,
};
pub use offline::{offline_error, OfflineError};
pub use policy::TrainedPolicy;
pub use preprocessing::{Normalization, Preprocessing};
pub use run::{ModelCard, RunOptions, RunOutcome, RunSummary};
pub use run_dir::{RunDir, RunState};
pub use training_data::{InputDataset, TrainingData};

use burn::prelude::Device;
use std::sync::atomic::{AtomicU8, Ordering};

/// Where the networks run, chosen once per process ([`set_compute`]; `--device` on the
/// training commands).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Compute {
    /// burn's Flex backend on the CPU, pure Rust (the default; handoff's training kernels).
    #[default]
    Cpu,
    /// wgpu on the best adapter found: Vulkan, Metal or DirectX 12 (build with
    /// `--features wgpu`; no build-time download).
    Wgpu,
    /// CUDA device 0 (build with `--features cuda`, which needs network access at build time:
    /// see `crates/handoff_learn/Cargo.toml`).
    Cuda,
}

impl Compute {
    /// Parses `cpu`, `wgpu` or `cuda`.
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "cpu" => Ok(Compute::Cpu),
            "wgpu" => Ok(Compute::Wgpu),
            "cuda" => Ok(Compute::Cuda),
            other => Err(LearnError::config(
                "device",
                format!("unknown device `{other}` (cpu, wgpu, cuda)"),
            )),
        }
    }

    /// Whether this build can run on it.
    pub fn is_built(self) -> bool {
        match self {
            Compute::Cpu => true,
            Compute::Wgpu => cfg!(feature = "wgpu"),
            Compute::Cuda => cfg!(feature = "cuda"),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Compute::Cpu => "cpu",
            Compute::Wgpu => "wgpu",
            Compute::Cuda => "cuda",
        }
    }
}

static COMPUTE: AtomicU8 = AtomicU8::new(0);

/// Chooses where every network of this process runs from now on (set it before building any);
/// a device this build lacks is an error naming the feature to build with.
pub fn set_compute(compute: Compute) -> Result<()> {
    if !compute.is_built() {
        let name = compute.name();
        return Err(LearnError::config(
            "device",
            format!(
                "this handoff was built without `{name}`; rebuild with `cargo build --release \
                 --features {name}`"
            ),
        ));
    }
    COMPUTE.store(compute as u8, Ordering::SeqCst);
    Ok(())
}

/// Where the networks run now.
pub fn compute() -> Compute {
    match COMPUTE.load(Ordering::SeqCst) {
        1 => Compute::Wgpu,
        2 => Compute::Cuda,
        _ => Compute::Cpu,
    }
}

/// The device networks run on for inference ([`compute`]).
pub fn inference_device() -> Device {
    match compute() {
        #[cfg(feature = "wgpu")]
        Compute::Wgpu => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        #[cfg(feature = "cuda")]
        Compute::Cuda => Device::cuda(0),
        _ => Device::flex(),
    }
}

/// The training device: [`inference_device`] with autodiff.
pub fn training_device() -> Device {
    inference_device().autodiff()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_and_an_unbuilt_one_is_refused_by_name() {
        assert_eq!(Compute::from_name("cpu").unwrap(), Compute::Cpu);
        assert!(Compute::from_name("tpu").is_err());
        for c in [Compute::Wgpu, Compute::Cuda] {
            assert_eq!(Compute::from_name(c.name()).unwrap(), c);
            if !c.is_built() {
                let err = set_compute(c).unwrap_err().to_string();
                assert!(err.contains(&format!("--features {}", c.name())), "{err}");
            }
        }
        assert_eq!(compute(), Compute::Cpu);
    }
}
