//! Checkpoints: weights, optimizer state, step and RNG state, written so that a kill at any
//! moment leaves the previous complete checkpoint in place.
use crate::error::{LearnError, Result};
use crate::json::{read_json, write_json};
use crate::run_dir::RunDir;
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Optimizer step, RNG state and the open metrics window, as stored in `checkpoint/state.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopState {
    /// Optimizer steps done.
    pub step: usize,
    rng_seed: Vec<u8>,
    rng_stream: u64,
    rng_word_pos: String,
    /// Loss sum of the metrics window open at the checkpoint.
    pub window_loss_sum: f64,
    /// Steps of the metrics window open at the checkpoint.
    pub window_steps: usize,
}

impl LoopState {
    /// The state after `step` steps with the batch RNG `rng` and an open window of
    /// `window_steps` steps summing to `window_loss_sum`.
    pub fn capture(
        step: usize,
        rng: &ChaCha8Rng,
        window_loss_sum: f64,
        window_steps: usize,
    ) -> Self {
        LoopState {
            step,
            rng_seed: rng.get_seed().to_vec(),
            rng_stream: rng.get_stream(),
            rng_word_pos: rng.get_word_pos().to_string(),
            window_loss_sum,
            window_steps,
        }
    }

    /// The batch RNG in the captured state (`path`: where the state was read, for errors).
    pub fn rng(&self, path: &Path) -> Result<ChaCha8Rng> {
        let seed: [u8; 32] = self
            .rng_seed
            .as_slice()
            .try_into()
            .map_err(|_| LearnError::weights(path, "rng_seed must be 32 bytes"))?;
        let pos: u128 = self
            .rng_word_pos
            .parse()
            .map_err(|_| LearnError::weights(path, "rng_word_pos is not an integer"))?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.rng_stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Writes the checkpoint into `checkpoint.tmp`, then swaps it in (a kill leaves the old one);
/// `extra` writes whatever else belongs to it into the staging folder.
pub fn save<M: Module>(
    run: &RunDir,
    model: &M,
    optim: &ModuleOptimizer,
    state: &LoopState,
    extra: &dyn Fn(&Path) -> Result<()>,
) -> Result<()> {
    let staging = run.checkpoint_staging();
    let tmp = staging.dir();
    let old = run.checkpoint_retired();
    let _ = std::fs::remove_dir_all(tmp);
    std::fs::create_dir_all(tmp).map_err(|e| LearnError::io(tmp, e))?;
    let model_path = staging.model();
    // `valid()` first: burn's `RunningState` (batch-norm statistics) is one update stale until
    // synced, and saving the raw module would checkpoint stale statistics (resume would differ).
    model
        .valid()
        .save_file(&model_path)
        .map_err(|e| LearnError::weights(&model_path, e))?;
    let optim_path = staging.optimizer();
    optim
        .save(&optim_path)
        .map_err(|e| LearnError::weights(&optim_path, e))?;
    write_json(&staging.state(), state)?;
    extra(tmp)?;
    let current = run.checkpoint();
    let dir = current.dir();
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| LearnError::io(dir, e))?;
    }
    std::fs::rename(tmp, dir).map_err(|e| LearnError::io(dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Loads the checkpoint of `run` into `model` and the fresh optimizer `optim`.
pub fn load<M: Module>(
    run: &RunDir,
    model: M,
    optim: ModuleOptimizer,
) -> Result<(M, ModuleOptimizer, LoopState)> {
    let files = run.checkpoint();
    let state: LoopState = read_json(&files.state())?;
    let model_path = files.model();
    let model = model
        .try_load_file(&model_path)
        .map_err(|e| LearnError::weights(&model_path, e))?;
    let optim_path = files.optimizer();
    let optim = optim
        .load(&optim_path)
        .map_err(|e| LearnError::weights(&optim_path, e))?;
    Ok((model, optim, state))
}

/// The weight average's file in a checkpoint folder (runs with `train.ema_decay`).
const AVERAGE_FILE: &str = "ema.bpk";

/// Writes the weight average into the checkpoint folder being staged.
pub fn save_average<M: Module>(dir: &Path, average: &M) -> Result<()> {
    let path = dir.join(AVERAGE_FILE);
    average
        .clone()
        .save_file(&path)
        .map_err(|e| LearnError::weights(&path, e))
}

/// Loads the weight average of `run`'s checkpoint into `model` (inference weights).
pub fn load_average<M: Module>(run: &RunDir, model: M) -> Result<M> {
    let path = run.checkpoint().dir().join(AVERAGE_FILE);
    model
        .try_load_file(&path)
        .map_err(|e| LearnError::weights(&path, e))
}
