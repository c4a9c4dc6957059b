//! Writes a small trained inverse model and policy (cpu preset sizes, a few steps on synthetic
//! 100×100 frames) plus fixed inputs and burn's eval-mode outputs, for
//! `scripts/check_torch_parity.py`, which loads `model.safetensors` into the PyTorch networks of
//! `scripts/bench_torch.py` and compares outputs.
//!
//! `cargo run --profile dev -p handoff_learn --example torch_parity -- /tmp/handoff_parity`
use handoff_core::{
    Action, ActionSpace, CameraInfo, Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, Frame,
    Observation, Step,
};
use handoff_learn::data::{image_tensor, pair_tensor, tensor_rows};
use handoff_learn::{
    train_bc, train_idm, BcTrainConfig, IdmTrainConfig, InputDataset, OnExisting, Preset,
    RunOptions, TrainedPolicy,
};
use handoff_vision::Shift;
use std::path::PathBuf;

fn frame(t: usize) -> Frame {
    let mut f = Frame::black(100, 100);
    for (i, b) in f.pixels_mut().iter_mut().enumerate() {
        *b = ((i * 7 + t * 13) % 251) as u8;
    }
    f
}

fn dataset() -> Dataset {
    let steps = (0..40)
        .map(|t| Step {
            observation: Observation {
                image: frame(t),
                grasp_state: if t % 5 == 0 { -1.0 } else { 1.0 },
            },
            action: Some(Action::position(
                [0.1 * (t % 3) as f32, -0.2, 0.3],
                if t % 4 == 0 { -1.0 } else { 1.0 },
            )),
            true_action: None,
        })
        .collect();
    let episode = |_| Episode {
        task: "t".into(),
        variant: "v".into(),
        steps: Vec::clone(&steps),
        success: None,
    };
    Dataset {
        info: DatasetInfo {
            provenance: None,
            style_gap: None,
            after_subtask: None,
            fps: 10,
            action_space: ActionSpace::Position,
            embodiment: Embodiment::Robot,
            kind: EpisodeKind::Play,
            task: "t".into(),
            variants: vec!["v".into()],
            camera: CameraInfo {
                name: "c".into(),
                fov_deg: 60.0,
                width: 100,
                height: 100,
            },
        },
        episodes: (0..3).map(episode).collect(),
    }
}

fn write_f32(path: PathBuf, values: &[f32]) -> std::io::Result<()> {
    std::fs::write(
        path,
        values
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "/tmp/handoff_parity".into()),
    );
    let opts = RunOptions {
        on_existing: OnExisting::Overwrite,
        steps_override: Some(3),
        ..RunOptions::default()
    };
    let data = [InputDataset::new("memory/parity", dataset())];
    train_idm(
        &IdmTrainConfig::preset(Preset::Cpu)?,
        &data,
        &out.join("idm"),
        opts,
    )?;
    train_bc(
        &BcTrainConfig::preset(Preset::Cpu)?,
        &data,
        &out.join("bc"),
        opts,
    )?;
    let device = handoff_learn::inference_device();
    let frames: Vec<Frame> = (0..5).map(frame).collect();
    let mask = IdmTrainConfig::preset(Preset::Cpu)?.mask;
    let pairs: Vec<_> = (0..4).map(|i| (&frames[i], &frames[i + 1])).collect();
    let input = pair_tensor(&pairs, &mask, &[Shift::NONE; 4], &device);
    write_f32(
        out.join("idm_input.f32"),
        &input
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| format!("{e:?}"))?,
    )?;
    let labeler = handoff_learn::Labeler::load(&out.join("idm"))?;
    let idm_out: Vec<f32> = labeler
        .predict(&pairs)?
        .iter()
        .flat_map(|a| a.to_vec())
        .collect();
    write_f32(out.join("idm_output_clamped.f32"), &idm_out)?;
    let policy = TrainedPolicy::load(&out.join("bc"))?;
    let obs: Vec<Observation> = frames[..4]
        .iter()
        .map(|f| Observation {
            image: f.clone(),
            grasp_state: -1.0,
        })
        .collect();
    let refs: Vec<&Observation> = obs.iter().collect();
    let means: Vec<f32> = policy.means(&refs)?.concat();
    let images = image_tensor(
        &frames[..4].iter().collect::<Vec<_>>(),
        &mask,
        &[Shift::NONE; 4],
        &device,
    );
    write_f32(
        out.join("bc_input.f32"),
        &tensor_rows(images.flatten(1, 3))?.concat(),
    )?;
    write_f32(out.join("bc_mean.f32"), &means)?;
    println!("wrote {}", out.display());
    Ok(())
}
