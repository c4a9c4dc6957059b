//! Writes sample renders (unmasked) to /tmp/sim_samples: a few frames of one demonstration per
//! embodiment and variant, plus a montage. Ignored; run with
//! `cargo test -p handoff_sim --test samples -- --ignored`.
use handoff_core::{Embodiment, Frame};
use handoff_sim::{record_demo, record_play, Catalog, SimEnv};

/// Tiles frames (upscaled `k` times) into rows of `per_row`.
fn montage(frames: &[Frame], per_row: usize, k: u32) -> Frame {
    let (w, h) = (frames[0].width() * k, frames[0].height() * k);
    let rows = frames.len().div_ceil(per_row) as u32;
    let mut out = Frame::black(w * per_row as u32, h * rows);
    for (i, f) in frames.iter().enumerate() {
        let (ox, oy) = ((i % per_row) as u32 * w, (i / per_row) as u32 * h);
        for y in 0..h {
            for x in 0..w {
                out.set(ox + x, oy + y, f.get(x / k, y / k));
            }
        }
    }
    out
}

#[test]
#[ignore]
fn write_samples() {
    let catalog = Catalog::builtin().unwrap();
    let dir = std::path::Path::new("/tmp/sim_samples");
    std::fs::create_dir_all(dir).unwrap();
    let mut all = Vec::new();
    let scenes = [
        ("cube_grasping", "white"),
        ("cube_grasping", "rainbow_floral"),
        ("cube_grasping", "orange_plate"),
        ("reaching", "both_distractors"),
    ];
    for (task, variant) in scenes {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let mut env = SimEnv::new(catalog.task(task).unwrap(), variant, embodiment).unwrap();
            let episode = record_demo(&mut env, 5).unwrap();
            let n = episode.len();
            for (label, i) in [
                ("start", 0),
                ("middle", n / 2),
                ("late", n.saturating_sub(2)),
                ("last", n - 1),
            ] {
                let frame = &episode.steps[i].observation.image;
                let name = format!("{task}_{variant}_{embodiment:?}_{label}.png").to_lowercase();
                std::fs::write(dir.join(name), frame.to_png().unwrap()).unwrap();
                all.push(frame.clone());
            }
        }
    }
    std::fs::write(
        dir.join("montage.png"),
        montage(&all, 8, 2).to_png().unwrap(),
    )
    .unwrap();
    let mut env = SimEnv::new(
        catalog.task("reaching").unwrap(),
        "both_distractors",
        Embodiment::Robot,
    )
    .unwrap();
    let play = record_play(&mut env, 96, 3).unwrap();
    let frames: Vec<Frame> = play
        .steps
        .iter()
        .step_by(6)
        .map(|s| s.observation.image.clone())
        .collect();
    std::fs::write(
        dir.join("play_montage.png"),
        montage(&frames, 8, 2).to_png().unwrap(),
    )
    .unwrap();
}
