//! A trained BC policy loaded from its run folder, as a [`handoff_core::Policy`].
use crate::data::{image_tensor, rows_tensor, tensor_rows};
use crate::error::{LearnError, Result};
use crate::nets::bc::BcPolicyNet;
use crate::run::{load_weights, ModelCard, ModelKind};
use burn::prelude::*;
use handoff_core::{Action, Observation, Policy, GRIPPER_CLOSE, GRIPPER_OPEN};
use handoff_vision::Shift;
use std::path::Path;

/// A BC policy: masks the image exactly as in training, feeds the observation's grasp state,
/// and acts with the Gaussian mean (clamped to [-1, 1], gripper binarized to ±1).
pub struct TrainedPolicy {
    model: BcPolicyNet,
    card: ModelCard,
    device: Device,
}

impl TrainedPolicy {
    /// Loads `run_dir/model.toml` and `run_dir/model.safetensors`.
    pub fn load(run_dir: &Path) -> Result<Self> {
        let card = ModelCard::read(run_dir, ModelKind::BcPolicy)?;
        let network = card
            .policy
            .clone()
            .ok_or_else(|| LearnError::MissingRunFile {
                run: run_dir.to_path_buf(),
                file: "model.toml: [policy]".into(),
            })?;
        let device = crate::inference_device();
        let model = load_weights(network.init(&device), &run_dir.join("model.safetensors"))?;
        Ok(TrainedPolicy {
            model,
            card,
            device,
        })
    }

    /// The run's model card (action space, mask, network).
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The Gaussian means for a batch of observations (no clamping, no binarization).
    pub fn means(&self, observations: &[&Observation]) -> Result<Vec<Vec<f32>>> {
        let frames: Vec<_> = observations.iter().map(|o| &o.image).collect();
        let shifts = vec![Shift::NONE; frames.len()];
        let images = image_tensor(&frames, &self.card.mask, &shifts, &self.device); // [batch, 3, h, w]
        let grasp: Vec<[f32; 1]> = observations.iter().map(|o| [o.grasp_state]).collect();
        let rows: Vec<&[f32]> = grasp.iter().map(|g| g.as_slice()).collect();
        let grasp = rows_tensor(&rows, 1, &self.device); // [batch, 1]
        tensor_rows(self.model.forward(images, grasp).mean)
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
