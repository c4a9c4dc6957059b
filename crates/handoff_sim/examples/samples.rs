//! Writes sample renders (unmasked) to a folder (default `/tmp/sim_samples`): a few frames of one
//! demonstration per embodiment and variant, a montage of them, and a montage of play.
//!
//! Run with `cargo run -p handoff_sim --example samples [-- OUT_DIR]`.
use handoff_core::{Embodiment, Frame};
use handoff_sim::{record_demo, record_play, Catalog, SimEnv, StyleGap};
use std::path::PathBuf;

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

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("/tmp/sim_samples"), PathBuf::from);
    std::fs::create_dir_all(&dir)?;
    let catalog = Catalog::builtin()?;
    let all = demo_frames(&catalog, &dir)?;
    std::fs::write(dir.join("montage.png"), montage(&all, 8, 2).to_png()?)?;
    let mut env = SimEnv::new(
        catalog.task("reaching")?,
        "both_distractors",
        Embodiment::Robot,
    )?;
    let play = record_play(&mut env, 96, 3)?;
    let frames: Vec<Frame> = play
        .steps
        .iter()
        .step_by(6)
        .map(|s| s.observation.image.clone())
        .collect();
    std::fs::write(
        dir.join("play_montage.png"),
        montage(&frames, 8, 2).to_png()?,
    )?;
    println!("sample renders written to {}", dir.display());
    Ok(())
}

/// Writes four frames of one demonstration per scene and embodiment; returns them in order.
fn demo_frames(
    catalog: &Catalog,
    dir: &std::path::Path,
) -> Result<Vec<Frame>, Box<dyn std::error::Error>> {
    let mut all = Vec::new();
    let scenes = [
        ("cube_grasping", "white"),
        ("cube_grasping", "rainbow_floral"),
        ("cube_grasping", "orange_plate"),
        ("reaching", "both_distractors"),
    ];
    for (task, variant) in scenes {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let mut env = SimEnv::new(catalog.task(task)?, variant, embodiment)?;
            let episode = record_demo(&mut env, 5, StyleGap::FULL)?;
            let n = episode.len();
            for (label, i) in [
                ("start", 0),
                ("middle", n / 2),
                ("late", n.saturating_sub(2)),
                ("last", n - 1),
            ] {
                let frame = &episode.steps[i].observation.image;
                let name = format!("{task}_{variant}_{embodiment:?}_{label}.png").to_lowercase();
                std::fs::write(dir.join(name), frame.to_png()?)?;
                all.push(frame.clone());
            }
        }
    }
    Ok(all)
}
