//! `handoff translate`: a human dataset translated into the robot domain by a trained CycleGAN.
use anyhow::{Context, Result};
use handoff_core::Dataset;
use handoff_learn::cyclegan::translation_sheet;
use handoff_learn::{MaskSpec, Translator};
use std::path::PathBuf;

/// Arguments of `handoff translate`.
#[derive(clap::Args)]
pub struct Args {
    /// The CycleGAN run folder (from `handoff train-cyclegan`).
    #[arg(long)]
    cyclegan: PathBuf,
    /// The human dataset to translate.
    #[arg(long)]
    human: PathBuf,
    /// The translated dataset to write (a dataset like any other; label it with an unmasked
    /// inverse model).
    #[arg(long)]
    out: PathBuf,
    /// The contact sheet of human | translated | masked frames (default: `<out>_translations.png`).
    #[arg(long)]
    sheet: Option<PathBuf>,
    /// Rows of the contact sheet.
    #[arg(long, default_value_t = 8)]
    rows: usize,
    /// Replace an existing output dataset.
    #[arg(long)]
    overwrite: bool,
}

/// Translates, writes the dataset and the contact sheet.
pub fn run(args: Args) -> Result<()> {
    let inputs = [args.human.as_path(), args.cyclegan.as_path()];
    let mode = crate::label::output_mode(&args.out, &inputs, args.overwrite)?;
    let translator = Translator::load(&args.cyclegan)
        .with_context(|| format!("loading {}", args.cyclegan.display()))?;
    let human =
        Dataset::read(&args.human).with_context(|| format!("reading {}", args.human.display()))?;
    let translated = translator
        .translate_dataset(&human)
        .with_context(|| format!("translating {}", args.human.display()))?;
    translated
        .write(&args.out, mode)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let sheet_path = args
        .sheet
        .unwrap_or_else(|| PathBuf::from(format!("{}_translations.png", args.out.display())));
    let sheet = translation_sheet(&human, &translated, &MaskSpec::paper(), args.rows)?;
    handoff_core::media::write_png(&sheet_path, &sheet)?;
    println!(
        "{}: {} episodes, {} frames translated by {}",
        args.out.display(),
        translated.episodes.len(),
        translated.num_frames(),
        args.cyclegan.display()
    );
    println!(
        "  wrote {} (human | translated | masked)",
        sheet_path.display()
    );
    Ok(())
}
