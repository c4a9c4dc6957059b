//! A trained BC policy loaded from its run folder, as a [`handoff_core::Policy`].
use crate::data::{rows_tensor, tensor_rows};
use crate::error::{LearnError, Result};
use crate::json::read_json;
use crate::nets::bc::BcPolicyNet;
use crate::preprocessing::Preprocessing;
use crate::run::{ModelCard, ModelKind};
use crate::run_dir::RunDir;
use crate::training_data::TrainingData;
use crate::weights::load_weights;
use burn::prelude::*;
use handoff_core::{Action, Observation, Policy, GRIPPER_CLOSE, GRIPPER_OPEN};
use std::path::Path;

/// A BC policy: masks the image exactly as in training, feeds the observation's grasp state,
/// and acts with the Gaussian mean (clamped to [-1, 1], gripper binarized to ±1).
pub struct TrainedPolicy {
    model: BcPolicyNet,
    card: ModelCard,
    preprocessing: Preprocessing,
    trained_on: Option<TrainingData>,
    device: Device,
}

impl TrainedPolicy {
    /// Loads `model.toml`, `model.safetensors` and (where the run recorded it)
    /// `training_data.json` of the run folder `run_dir`.
    pub fn load(run_dir: &Path) -> Result<Self> {
        let run = RunDir::new(run_dir);
        let card = ModelCard::read(run_dir, ModelKind::BcPolicy)?;
        let preprocessing = card.preprocessing(&run.model_card())?;
        let network = card
            .policy
            .clone()
            .ok_or_else(|| LearnError::MissingRunFile {
                run: run_dir.to_path_buf(),
                file: "model.toml: [policy]".into(),
            })?;
        let device = crate::inference_device();
        let model = load_weights(network.init(&device), &run.weights())?;
        Ok(TrainedPolicy {
            model,
            card,
            preprocessing,
            trained_on: read_training_data(&run)?,
            device,
        })
    }

    /// The run's model card (action space, mask, network).
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The preprocessing applied to every image.
    pub fn preprocessing(&self) -> &Preprocessing {
        &self.preprocessing
    }

    /// The tasks the policy was trained on, in order; `None` for a run folder written before
    /// runs recorded their data (`training_data.json`).
    pub fn trained_tasks(&self) -> Option<Vec<&str>> {
        self.trained_on.as_ref().map(TrainingData::tasks)
    }

    /// What the policy was trained on (`None` as for [`TrainedPolicy::trained_tasks`]).
    pub fn training_data(&self) -> Option<&TrainingData> {
        self.trained_on.as_ref()
    }

    /// The Gaussian means for a batch of observations (no clamping, no binarization).
    pub fn means(&self, observations: &[&Observation]) -> Result<Vec<Vec<f32>>> {
        let frames: Vec<_> = observations.iter().map(|o| &o.image).collect();
        let images = self.preprocessing.images(&frames, &self.device); // [batch, 3, h, w]
        let grasp: Vec<[f32; 1]> = observations.iter().map(|o| [o.grasp_state]).collect();
        let rows: Vec<&[f32]> = grasp.iter().map(|g| g.as_slice()).collect();
        let grasp = rows_tensor(&rows, 1, &self.device); // [batch, 1]
        tensor_rows(self.model.forward(images, grasp).mean)
    }
}

/// The run's `training_data.json`; `None` when the run predates it.
pub(crate) fn read_training_data(run: &RunDir) -> Result<Option<TrainingData>> {
    match run.training_data().is_file() {
        true => read_json(&run.training_data()).map(Some),
        false => Ok(None),
    }
}

impl Policy for TrainedPolicy {
    type Error = LearnError;

    fn reset(&mut self) {}

    fn act(&mut self, observation: &Observation) -> Result<Action> {
        let mean = self
            .means(&[observation])?
            .pop()
            .ok_or_else(|| LearnError::Output {
                what: "policy mean".into(),
                reason: "empty batch".into(),
            })?;
        let mut action: Vec<f32> = mean.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        if let Some(g) = action.last_mut() {
            *g = if *g < 0.0 {
                GRIPPER_CLOSE
            } else {
                GRIPPER_OPEN
            };
        }
        Ok(Action::from_slice(self.card.action_space, &action)?)
    }
}
