//! `handoff label`: give unlabeled human videos actions with a trained inverse model.
use anyhow::{bail, Context, Result};
use handoff_core::output::check_not_input;
use handoff_core::{Dataset, WriteMode};
use std::path::{Path, PathBuf};

/// Arguments of `handoff label`.
#[derive(clap::Args)]
pub struct Args {
    /// The inverse-model run folder (from `handoff train-idm`).
    #[arg(long)]
    idm: PathBuf,
    /// The human dataset to label.
    #[arg(long)]
    human: PathBuf,
    /// The labeled dataset to write.
    #[arg(long)]
    out: PathBuf,
    /// Where the label-quality report goes (default: `<out>_report`); written only when the
    /// human data carries simulator ground truth.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Replace an existing output dataset.
    #[arg(long)]
    overwrite: bool,
}

/// How a command writes the dataset `out`: refused when it is or lies inside one of `inputs`,
/// or exists without `overwrite` (checked before any work).
pub(crate) fn output_mode(out: &Path, inputs: &[&Path], overwrite: bool) -> Result<WriteMode> {
    check_not_input(out, inputs)?;
    match (out.exists(), overwrite) {
        (_, true) => Ok(WriteMode::Overwrite),
        (false, false) => Ok(WriteMode::CreateNew),
        (true, false) => bail!(
            "{} already exists; pass --overwrite to replace it",
            out.display()
        ),
    }
}

/// Labels, writes, and prints the label quality where it can be measured.
pub fn run(args: Args) -> Result<()> {
    let mode = output_mode(&args.out, &[&args.human, &args.idm], args.overwrite)?;
    let human =
        Dataset::read(&args.human).with_context(|| format!("reading {}", args.human.display()))?;
    let handoff_learn::Labeling {
        labeled,
        report,
        skipped_one_frame_episodes,
    } = handoff_learn::label(&args.idm, &human)
        .with_context(|| format!("labeling {}", args.human.display()))?;
    labeled
        .write(&args.out, mode)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "{}: {} episodes, {} frames labeled by {}",
        args.out.display(),
        labeled.episodes.len(),
        labeled.num_frames(),
        args.idm.display()
    );
    if skipped_one_frame_episodes > 0 {
        println!("skipped {skipped_one_frame_episodes} one-frame episode(s) (no pair to label)");
    }
    if let Some(report) = report {
        let dir = args
            .report
            .unwrap_or_else(|| PathBuf::from(format!("{}_report", args.out.display())));
        print_report(&report, "true actions from the simulator");
        write_report(&dir, &report, &labeled)?;
    }
    Ok(())
}

/// Prints a label-quality report; `truth` says what the labels were compared with.
pub(crate) fn print_report(report: &handoff_learn::LabelReport, truth: &str) {
    println!(
        "label quality over {} episodes, {} steps ({truth}):",
        report.episodes, report.steps
    );
    println!(
        "  gripper accuracy {:.1}%, mean L1 {:.3}",
        100.0 * report.gripper_accuracy,
        report.mean_l1
    );
    for (dim, l1) in report.dims.iter().zip(&report.l1_per_dim) {
        println!("  L1 {dim:<12} {l1:.3}");
    }
    for a in &report.sign_agreement {
        let pct = a
            .agreement
            .map(|v| format!("{:.1}%", 100.0 * v))
            .unwrap_or_else(|| "n/a".into());
        let slope = a
            .slope
            .map(|v| format!("{v:.2}"))
            .unwrap_or_else(|| "n/a".into());
        println!(
            "  sign agreement {:<8} {pct} over {} steps with |true| >= 0.2; slope of labels on truth {slope}",
            a.axis, a.steps
        );
    }
    for v in &report.by_variant {
        println!(
            "  gripper accuracy {:<16} {:.1}% over {} steps",
            v.variant,
            100.0 * v.gripper_accuracy,
            v.steps
        );
    }
    if let Some(lag) = report.mean_close_lag_steps {
        println!("  first close labeled {lag:+.2} steps after the true one (mean over episodes)");
    }
}

/// Writes the report's files into `dir` and lists them.
pub(crate) fn write_report(
    dir: &Path,
    report: &handoff_learn::LabelReport,
    labeled: &Dataset,
) -> Result<()> {
    let files = handoff_learn::write_label_report(dir, report, labeled)
        .with_context(|| format!("writing the label report into {}", dir.display()))?;
    for f in files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
