//! `handoff show`: look at a dataset.
use anyhow::{bail, Context, Result};
use handoff_core::media::{contact_sheet, write_gif, write_png};
use handoff_core::{Dataset, Frame};
use handoff_vision::MaskSpec;
use std::path::PathBuf;

/// Arguments of `handoff show`.
#[derive(clap::Args)]
pub struct Args {
    /// The dataset folder.
    dataset: PathBuf,
    /// Episodes to show (comma-separated indices).
    #[arg(long, value_delimiter = ',', default_values_t = [0usize, 1])]
    episodes: Vec<usize>,
    /// Frames per row of the contact sheet (evenly spaced through each episode).
    #[arg(long, default_value_t = 10)]
    columns: usize,
    /// Fraction of rows masked at the top (the paper's 0.36).
    #[arg(long, default_value_t = 0.36)]
    mask_fraction: f32,
    /// Output folder (default: `show/<dataset name>`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes `sheet.png` (an unmasked and a masked row per episode) and one GIF per episode.
pub fn run(args: Args) -> Result<()> {
    let mask = MaskSpec {
        top_fraction: args.mask_fraction,
    }
    .validated()
    .context("--mask-fraction")?;
    let name = args
        .dataset
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "dataset".into());
    let out = args.out.unwrap_or_else(|| PathBuf::from("show").join(name));
    handoff_core::output::check_not_input(&out, &[&args.dataset])?;
    let ds = Dataset::read(&args.dataset)
        .with_context(|| format!("reading dataset {}", args.dataset.display()))?;
    let mut rows = Vec::new();
    for &e in &args.episodes {
        let Some(ep) = ds.episodes.get(e) else {
            bail!(
                "{} has {} episodes; there is no episode {e}",
                args.dataset.display(),
                ds.episodes.len()
            );
        };
        let frames: Vec<&Frame> = ep.steps.iter().map(|s| &s.observation.image).collect();
        let picked = evenly_spaced(&frames, args.columns);
        rows.push(picked.iter().map(|f| (*f).clone()).collect());
        rows.push(picked.iter().map(|f| mask.apply(f)).collect());
        let side_by_side: Vec<Frame> = frames
            .iter()
            .map(|f| pair(f, &mask.apply(f)))
            .collect::<Result<_>>()?;
        let gif = out.join(format!("episode_{e:06}.gif"));
        write_gif(&gif, &side_by_side, ds.info.fps, 3)
            .with_context(|| format!("writing {}", gif.display()))?;
        println!(
            "{}: episode {e} ({}, {} steps, success {:?}): unmasked | masked",
            gif.display(),
            ep.variant,
            ep.len(),
            ep.success
        );
    }
    let sheet_path = out.join("sheet.png");
    let sheet = contact_sheet(&rows, 2)?;
    write_png(&sheet_path, &handoff_core::media::upscale(&sheet, 2))
        .with_context(|| format!("writing {}", sheet_path.display()))?;
    println!(
        "{}: contact sheet, per episode one unmasked row and one masked row",
        sheet_path.display()
    );
    Ok(())
}

fn evenly_spaced<'a>(frames: &[&'a Frame], n: usize) -> Vec<&'a Frame> {
    let n = n.clamp(1, frames.len().max(1));
    (0..n)
        .filter_map(|i| frames.get(i * frames.len().saturating_sub(1) / (n - 1).max(1)))
        .copied()
        .collect()
}

fn pair(a: &Frame, b: &Frame) -> Result<Frame> {
    Ok(contact_sheet(&[vec![a.clone(), b.clone()]], 2)?)
}
