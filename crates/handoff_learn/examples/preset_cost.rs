//! What the `cpu` presets cost against the `paper` sizes: the same synthetic eye-in-hand data
//! (a camera window sliding over a textured table by the commanded translation, a red object
//! "locking" into the bottom of the view while the gripper is closed), the same steps and batch
//! size, validation loss on held-out episodes and wall time.
//!
//! `cargo run --profile dev -p handoff_learn --example preset_cost -- <out_dir> <idm_steps> <bc_steps> [cpu|paper]`
use handoff_core::{
    grasp_state_from_previous, Action, ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment,
    Episode, EpisodeKind, Frame, Observation, Step,
};
use handoff_learn::{
    train_bc, train_idm, BcTrainConfig, IdmTrainConfig, InputDataset, OnExisting, Preset,
    RunOptions,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

const WORLD: usize = 400;

fn world(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let blobs: Vec<(f32, f32, [f32; 3])> = (0..60)
        .map(|_| {
            (
                rng.random_range(0.0..WORLD as f32),
                rng.random_range(0.0..WORLD as f32),
                [rng.random(), rng.random(), rng.random()],
            )
        })
        .collect();
    let mut px = vec![0u8; WORLD * WORLD * 3];
    for y in 0..WORLD {
        for x in 0..WORLD {
            let (bx, by, c) = blobs
                .iter()
                .min_by(|a, b| dist(a, x, y).total_cmp(&dist(b, x, y)))
                .copied()
                .unwrap_or((0.0, 0.0, [0.5; 3]));
            let shade =
                0.7 + 0.3 * (((x as f32 - bx).abs() + (y as f32 - by).abs()) / 40.0).fract();
            for k in 0..3 {
                px[(y * WORLD + x) * 3 + k] = (255.0 * c[k] * shade) as u8;
            }
        }
    }
    px
}

fn dist(b: &(f32, f32, [f32; 3]), x: usize, y: usize) -> f32 {
    (b.0 - x as f32).powi(2) + (b.1 - y as f32).powi(2)
}

fn view(world: &[u8], cx: i32, cy: i32, holding: bool) -> Frame {
    let mut f = Frame::black(100, 100);
    for y in 0..100 {
        for x in 0..100 {
            let (wx, wy) = (
                (cx + x).clamp(0, WORLD as i32 - 1) as usize,
                (cy + y).clamp(0, WORLD as i32 - 1) as usize,
            );
            let i = (wy * WORLD + wx) * 3;
            f.set(x as u32, y as u32, [world[i], world[i + 1], world[i + 2]]);
            if holding && (40..60).contains(&x) && y >= 80 {
                f.set(x as u32, y as u32, [220, 30, 30]);
            }
        }
    }
    f
}

fn episode(world: &[u8], rng: &mut ChaCha8Rng, steps: usize) -> Episode {
    let (mut cx, mut cy) = (rng.random_range(50..250), rng.random_range(50..250));
    let mut closed = false;
    let mut previous: Option<Action> = None;
    let mut out = Vec::new();
    for _ in 0..steps {
        let (dx, dy) = (
            rng.random_range(-1.0f32..1.0),
            rng.random_range(-1.0f32..1.0),
        );
        if rng.random::<f32>() < 0.1 {
            closed = !closed;
        }
        let action = Action::position([dx, dy, 0.0], if closed { -1.0 } else { 1.0 });
        let holding = previous.is_some_and(|a| a.closes());
        let observation = Observation {
            image: view(world, cx, cy, holding),
            grasp_state: grasp_state_from_previous(previous.as_ref()),
        };
        out.push(Step {
            observation,
            action: Some(action),
            true_action: None,
        });
        cx = (cx + (4.0 * dx).round() as i32).clamp(0, 300);
        cy = (cy + (4.0 * dy).round() as i32).clamp(0, 300);
        previous = Some(action);
    }
    Episode {
        task: "synthetic".into(),
        variant: "texture".into(),
        steps: out,
        success: None,
    }
}

fn dataset(episodes: usize, steps: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w = world(&mut rng);
    Dataset {
        info: DatasetInfo {
            provenance: None,
            style_gap: None,
            after_subtask: None,
            fps: 10,
            action_space: ActionSpace::Position,
            embodiment: Embodiment::Robot,
            kind: EpisodeKind::Play,
            task: "synthetic".into(),
            variants: vec!["texture".into()],
            camera: CameraInfo {
                name: "synthetic".into(),
                fov_deg: 60.0,
                width: 100,
                height: 100,
            },
        },
        episodes: (0..episodes)
            .map(|_| episode(&w, &mut rng, steps))
            .collect(),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(
        args.get(1)
            .cloned()
            .unwrap_or_else(|| "/tmp/handoff_preset_cost".into()),
    );
    let idm_steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60);
    let bc_steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(300);
    let only = args.get(4).cloned().unwrap_or_default();
    let data = [InputDataset::new("memory/preset_cost", dataset(20, 50, 1))];
    let opts = RunOptions {
        on_existing: OnExisting::Overwrite,
        ..RunOptions::default()
    };
    for (name, preset) in [("cpu", Preset::Cpu), ("paper", Preset::Paper)] {
        if !only.is_empty() && only != name {
            continue;
        }
        let mut idm = IdmTrainConfig::preset(preset)?;
        (
            idm.train.steps,
            idm.train.batch_size,
            idm.train.validate_every,
            idm.train.checkpoint_every,
        ) = (idm_steps, 32, idm_steps, idm_steps);
        idm.train.validation_fraction = 0.2;
        let s = train_idm(&idm, &data, &out.join(format!("idm_{name}")), opts)?.into_summary();
        println!(
            "idm {name}: steps {} val_l1 {:?} train_l1 {:.4} seconds {:.1} samples_per_s {:.1}",
            s.steps, s.final_val_loss, s.final_train_loss, s.seconds, s.samples_per_s
        );
        let mut bc = BcTrainConfig::preset(preset)?;
        (
            bc.train.steps,
            bc.train.batch_size,
            bc.train.validate_every,
            bc.train.checkpoint_every,
        ) = (bc_steps, 32, bc_steps, bc_steps);
        bc.train.validation_fraction = 0.2;
        let s = train_bc(&bc, &data, &out.join(format!("bc_{name}")), opts)?.into_summary();
        println!(
            "bc {name}: steps {} val_nll {:?} train_nll {:.4} seconds {:.1} samples_per_s {:.1}",
            s.steps, s.final_val_loss, s.final_train_loss, s.seconds, s.samples_per_s
        );
    }
    Ok(())
}
