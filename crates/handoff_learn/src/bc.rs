//! Training the BC policy on robot and labeled human demos: the Gaussian's negative
//! log-likelihood or its mean's squared error ([`BcObjective`]).
use crate::config::{BcObjective, BcTrainConfig};
use crate::data::{batch_shifts, bc_samples_paced, image_tensor, rows_tensor, BcSample};
use crate::error::Result;
use crate::nets::bc::BcPolicyNet;
use crate::preprocessing::Normalization;
use crate::run::{self, ModelCard, ModelKind, RunOptions, RunOutcome};
use crate::train::TrainTask;
use crate::training_data::{check_same_rate, InputDataset};
use burn::prelude::*;
use handoff_vision::{MaskSpec, ShiftSpec};
use rand_chacha::ChaCha8Rng;
use std::marker::PhantomData;
use std::path::Path;

/// The policy's batch loss on the recorded (or inferred) actions, averaged over the batch.
pub struct BcTask<'a> {
    /// What the loss measures.
    pub objective: BcObjective,
    /// The share of robot samples in a batch, on average (`None`: every sample alike).
    pub robot_share: Option<f32>,
    /// Mask applied to every image.
    pub mask: MaskSpec,
    /// Augmentation.
    pub shift: ShiftSpec,
    /// Ties the task to the samples' borrow.
    pub samples: PhantomData<&'a ()>,
}

impl<'a> TrainTask for BcTask<'a> {
    type Model = BcPolicyNet;
    type Sample = BcSample<'a>;

    /// With a robot share and both robot and human samples: each robot sample weighs
    /// `share / robot samples`, each human one `(1 - share) / human samples`.
    fn sampling_weights(&self, samples: &[BcSample<'a>]) -> Option<Vec<f64>> {
        let share = f64::from(self.robot_share?);
        let humans = samples.iter().filter(|s| s.human).count();
        let robots = samples.len() - humans;
        if humans == 0 || robots == 0 {
            return None;
        }
        let (robot, human) = (share / robots as f64, (1.0 - share) / humans as f64);
        Some(
            samples
                .iter()
                .map(|s| if s.human { human } else { robot })
                .collect(),
        )
    }

    fn batch_loss(
        &self,
        model: &BcPolicyNet,
        batch: &[&BcSample<'a>],
        augment: Option<&mut ChaCha8Rng>,
        device: &Device,
    ) -> Tensor<1> {
        let shifts = batch_shifts(&self.shift, batch.len(), augment);
        let frames: Vec<_> = batch.iter().map(|s| s.image).collect();
        let images = image_tensor(&frames, &self.mask, &shifts, device); // [batch, 3, h, w]
        let grasp: Vec<[f32; 1]> = batch.iter().map(|s| [s.grasp_state]).collect();
        let grasp_rows: Vec<&[f32]> = grasp.iter().map(|g| g.as_slice()).collect();
        let grasp = rows_tensor(&grasp_rows, 1, device); // [batch, 1]
        let rows: Vec<&[f32]> = batch.iter().map(|s| s.action.as_slice()).collect();
        let actions = rows_tensor(&rows, rows.first().map_or(0, |r| r.len()), device); // [batch, dim]
        let policy = model.forward(images, grasp);
        match self.objective {
            BcObjective::GaussianNll => policy.nll(actions), // [1]
            BcObjective::MeanSquaredError => policy.squared_error(actions), // [1]
        }
    }
}

/// Trains a BC policy on `datasets` (robot demos and/or labeled human demos; steps without an
/// action are skipped) and writes the run folder `out_dir`. Everything is checked (inputs
/// distinct and apart from `out_dir`, layer sizes, batch size) before anything is written.
pub fn train_bc(
    config: &BcTrainConfig,
    datasets: &[InputDataset],
    out_dir: &Path,
    opts: RunOptions,
) -> Result<RunOutcome> {
    check_same_rate(datasets)?;
    let run::Prepared {
        config,
        splits,
        shape,
        network,
    } = run::prepare(config, datasets, out_dir, &opts, |ds, fraction, seed| {
        bc_samples_paced(ds, fraction, seed, config.human_pace)
    })?;
    let card = ModelCard {
        kind: ModelKind::BcPolicy,
        action_space: shape.action_space,
        mask: config.mask,
        normalization: Normalization::handoff(),
        inverse_model: None,
        policy: Some(network.clone()),
        cyclegan: None,
    };
    let task = BcTask {
        objective: config.objective,
        robot_share: config.robot_share,
        mask: config.mask,
        shift: config.shift,
        samples: PhantomData,
    };
    let plan = run::RunPlan {
        config: &config,
        card,
        data: datasets,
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
