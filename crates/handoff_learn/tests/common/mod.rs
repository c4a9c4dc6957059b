//! Synthetic eye-in-hand data for the tests: a coloured square on a grey floor that moves by
//! exactly the commanded translation (2 px per unit) and turns green while the gripper is closed.
#![allow(dead_code)]
use handoff_core::{
    Action, ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, Frame,
    Observation, Step,
};
use handoff_learn::{
    BcSizes, BcTrainConfig, EncoderSizes, IdmTrainConfig, MaskSpec, ShiftSpec, TrainConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const SIZE: u32 = 24;

fn render(x: i32, y: i32, closed: bool) -> Frame {
    let mut f = Frame::new(SIZE, SIZE, vec![90; (SIZE * SIZE * 3) as usize]).unwrap();
    for yy in y..y + 5 {
        for xx in x..x + 5 {
            if (0..SIZE as i32).contains(&xx) && (0..SIZE as i32).contains(&yy) {
                f.set(
                    xx as u32,
                    yy as u32,
                    if closed { [40, 220, 40] } else { [220, 40, 40] },
                );
            }
        }
    }
    f
}

fn episode(rng: &mut ChaCha8Rng, steps: usize, with_truth: bool, with_action: bool) -> Episode {
    let (mut x, mut y) = (rng.random_range(4..14), rng.random_range(9..15));
    let mut closed = false;
    let mut previous: Option<Action> = None;
    let mut out = Vec::new();
    for _ in 0..steps {
        let levels = [-1.0f32, -0.5, 0.0, 0.5, 1.0];
        let dx = levels[rng.random_range(0..5)];
        let dy = levels[rng.random_range(0..5)];
        let dx = if (x + (2.0 * dx) as i32) < 0 || x + (2.0 * dx) as i32 > 19 {
            -dx
        } else {
            dx
        };
        let dy = if (y + (2.0 * dy) as i32) < 7 || y + (2.0 * dy) as i32 > 19 {
            -dy
        } else {
            dy
        };
        if rng.random::<f32>() < 0.15 {
            closed = !closed;
        }
        let action = Action::position([dx, dy, 0.0], if closed { -1.0 } else { 1.0 });
        let was_closed = previous.is_some_and(|a| a.closes());
        let observation = Observation {
            image: render(x, y, was_closed),
            grasp_state: handoff_core::grasp_state_from_previous(previous.as_ref()),
        };
        out.push(Step {
            observation,
            action: with_action.then_some(action),
            true_action: with_truth.then_some(action),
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

pub fn dataset(
    episodes: usize,
    steps: usize,
    seed: u64,
    embodiment: Embodiment,
    kind: EpisodeKind,
) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let human = embodiment == Embodiment::Human;
    let info = DatasetInfo {
        provenance: None,
        style_gap: None,
        after_subtask: None,
        fps: 10,
        action_space: ActionSpace::Position,
        embodiment,
        kind,
        task: "square".into(),
        variants: vec!["grey".into()],
        camera: CameraInfo {
            name: "test".into(),
            fov_deg: 60.0,
            width: SIZE,
            height: SIZE,
        },
    };
    let episodes = (0..episodes)
        .map(|_| episode(&mut rng, steps, human, !human))
        .collect();
    Dataset { info, episodes }
}

pub fn train_config(steps: usize) -> TrainConfig {
    TrainConfig {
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
    }
}

pub fn tiny_encoder() -> EncoderSizes {
    EncoderSizes {
        filters: 6,
        strides: vec![2, 1, 1, 1],
        hidden: 24,
        latent: 16,
    }
}

pub fn idm_config(steps: usize) -> IdmTrainConfig {
    IdmTrainConfig {
        network: tiny_encoder(),
        train: train_config(steps),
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

pub fn bc_config(steps: usize) -> BcTrainConfig {
    BcTrainConfig {
        network: BcSizes {
            encoder: tiny_encoder(),
            head: 16,
            grasp_state: true,
        },
        train: train_config(steps),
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
