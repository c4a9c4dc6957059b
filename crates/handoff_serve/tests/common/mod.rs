//! A tiny BC run trained from synthetic eye-in-hand data (the approach of handoff_learn's
//! tests): a coloured square on a grey floor that moves by the commanded translation and turns
//! green while the gripper is closed.
#![allow(dead_code)]
use handoff_core::{
    Action, ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, Frame,
    Observation, Step,
};
use handoff_learn::{
    train_bc, BcSizes, BcTrainConfig, EncoderSizes, InputDataset, MaskSpec, RunOptions, ShiftSpec,
    TrainConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

pub const SIZE: u32 = 24;

fn render(x: i32, y: i32, closed: bool) -> Frame {
    let mut f = Frame::new(SIZE, SIZE, vec![90; (SIZE * SIZE * 3) as usize]).unwrap();
    let colour = if closed { [40, 220, 40] } else { [220, 40, 40] };
    for yy in y.max(0)..(y + 5).min(SIZE as i32) {
        for xx in x.max(0)..(x + 5).min(SIZE as i32) {
            f.set(xx as u32, yy as u32, colour);
        }
    }
    f
}

fn episode(rng: &mut ChaCha8Rng, steps: usize) -> Episode {
    let (mut x, mut y) = (rng.random_range(4..14), rng.random_range(9..15));
    let mut closed = false;
    let mut previous: Option<Action> = None;
    let mut out = Vec::new();
    for _ in 0..steps {
        let levels = [-1.0f32, -0.5, 0.0, 0.5, 1.0];
        let dx = levels[rng.random_range(0..5)];
        let dy = levels[rng.random_range(0..5)];
        let dx = if !(0..=19).contains(&(x + (2.0 * dx) as i32)) {
            -dx
        } else {
            dx
        };
        let dy = if !(7..=19).contains(&(y + (2.0 * dy) as i32)) {
            -dy
        } else {
            dy
        };
        if rng.random::<f32>() < 0.15 {
            closed = !closed;
        }
        let action = Action::position([dx, dy, 0.0], if closed { -1.0 } else { 1.0 });
        let observation = Observation {
            image: render(x, y, previous.is_some_and(|a| a.closes())),
            grasp_state: handoff_core::grasp_state_from_previous(previous.as_ref()),
        };
        out.push(Step {
            observation,
            action: Some(action),
            true_action: None,
        });
        x += (2.0 * dx) as i32;
        y += (2.0 * dy) as i32;
        previous = Some(action);
    }
    Episode {
        task: "square".into(),
        variant: "grey".into(),
        steps: out,
        success: Some(true),
    }
}

/// Robot demos of the toy task.
pub fn demos(episodes: usize, steps: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let info = DatasetInfo {
        provenance: None,
        style_gap: None,
        after_subtask: None,
        fps: 10,
        action_space: ActionSpace::Position,
        embodiment: Embodiment::Robot,
        kind: EpisodeKind::Demo,
        task: "square".into(),
        variants: vec!["grey".into()],
        camera: CameraInfo {
            name: "test".into(),
            fov_deg: 60.0,
            width: SIZE,
            height: SIZE,
        },
    };
    let episodes = (0..episodes).map(|_| episode(&mut rng, steps)).collect();
    Dataset { info, episodes }
}

pub fn bc_config(steps: usize) -> BcTrainConfig {
    BcTrainConfig {
        network: BcSizes {
            encoder: EncoderSizes {
                filters: 6,
                strides: vec![2, 1, 1, 1],
                hidden: 24,
                latent: 16,
            },
            head: 16,
            grasp_state: true,
        },
        train: TrainConfig {
            learning_rate: 3e-3,
            batch_size: 16,
            steps,
            validation_fraction: 0.2,
            validate_every: 10,
            checkpoint_every: 10,
            seed: 3,
            adam_beta1: None,
            decay_fraction: None,
            ema_decay: None,
        },
        mask: MaskSpec { top_fraction: 0.25 },
        shift: ShiftSpec {
            pad: 1,
            probability: 0.8,
        },
        human_pace: Default::default(),
        objective: Default::default(),
        robot_share: None,
    }
}

/// Trains a tiny BC run under `dir`; returns the run folder and the demos it was trained on.
pub fn tiny_run(dir: &Path) -> (PathBuf, Dataset) {
    let run = dir.join("bc");
    let data = demos(6, 20, 2);
    let inputs = [InputDataset::new("memory/demos", data.clone())];
    train_bc(&bc_config(40), &inputs, &run, RunOptions::default()).unwrap();
    (run, data)
}

/// The observations of the demos, in order.
pub fn observations(data: &Dataset) -> Vec<Observation> {
    data.episodes
        .iter()
        .flat_map(|e| e.steps.iter().map(|s| s.observation.clone()))
        .collect()
}
