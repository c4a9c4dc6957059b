//! Training the inverse dynamics model: L1 loss on `(o_t, o_{t+1}) -> a_t` from robot play.
use crate::config::IdmTrainConfig;
use crate::data::{batch_shifts, idm_samples, pair_tensor, rows_tensor, IdmSample};
use crate::error::Result;
use crate::nets::idm::InverseModel;
use crate::preprocessing::Normalization;
use crate::run::{self, ModelCard, ModelKind, RunOptions, RunOutcome};
use crate::train::TrainTask;
use crate::training_data::{check_same_rate, InputDataset};
use burn::prelude::*;
use handoff_vision::{MaskSpec, ShiftSpec};
use rand_chacha::ChaCha8Rng;
use std::marker::PhantomData;
use std::path::Path;

/// The inverse model's batch loss: mean absolute error over batch and action components.
pub struct IdmTask<'a> {
    /// Mask applied to both frames.
    pub mask: MaskSpec,
    /// Augmentation (the same shift on both frames of a pair).
    pub shift: ShiftSpec,
    /// Ties the task to the samples' borrow.
    pub samples: PhantomData<&'a ()>,
}

impl<'a> TrainTask for IdmTask<'a> {
    type Model = InverseModel;
    type Sample = IdmSample<'a>;

    fn batch_loss(
        &self,
        model: &InverseModel,
        batch: &[&IdmSample<'a>],
        augment: Option<&mut ChaCha8Rng>,
        device: &Device,
    ) -> Tensor<1> {
        let shifts = batch_shifts(&self.shift, batch.len(), augment);
        let pairs: Vec<_> = batch.iter().map(|s| (s.first, s.second)).collect();
        let input = pair_tensor(&pairs, &self.mask, &shifts, device); // [batch, 6, h, w]
        let rows: Vec<&[f32]> = batch.iter().map(|s| s.action.as_slice()).collect();
        let target = rows_tensor(&rows, rows.first().map_or(0, |r| r.len()), device); // [batch, dim]
        (model.forward(input) - target).abs().mean() // [1]
    }
}

/// Trains an inverse model on robot play and writes the run folder `out_dir`.
///
/// Transitions are consecutive steps of every episode whose first step has an action;
/// `train.validation_fraction` of the episodes are held out. Everything is checked (inputs
/// distinct and apart from `out_dir`, layer sizes, batch size) before anything is written.
pub fn train_idm(
    config: &IdmTrainConfig,
    play: &[InputDataset],
    out_dir: &Path,
    opts: RunOptions,
) -> Result<RunOutcome> {
    check_same_rate(play)?;
    let run::Prepared {
        config,
        splits,
        shape,
        network,
    } = run::prepare(config, play, out_dir, &opts, idm_samples)?;
    let card = ModelCard {
        kind: ModelKind::InverseModel,
        action_space: shape.action_space,
        mask: config.mask,
        normalization: Normalization::handoff(),
        inverse_model: Some(network.clone()),
        policy: None,
        cyclegan: None,
    };
    let task = IdmTask {
        mask: config.mask,
        shift: config.shift,
        samples: PhantomData,
    };
    let plan = run::RunPlan {
        config: &config,
        card,
        data: play,
    };
    run::execute(
        plan,
        &task,
        |device| network.init(device),
        &splits,
        out_dir,
        &opts,
    )
}
