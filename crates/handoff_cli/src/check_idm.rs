//! `handoff check-idm`: measure an inverse model against the actions a dataset recorded.
use crate::label::{print_report, write_report};
use anyhow::{bail, Context, Result};
use handoff_core::output::check_not_input;
use handoff_core::CoreError;
use handoff_learn::InputDataset;
use std::path::PathBuf;

/// Arguments of `handoff check-idm`.
#[derive(clap::Args)]
pub struct Args {
    /// The inverse-model run folder (from `handoff train-idm`).
    #[arg(long)]
    idm: PathBuf,
    /// A dataset that recorded its actions: robot demos, play the model did not train on, a real
    /// robot's logs (`handoff import`).
    #[arg(long)]
    data: PathBuf,
    /// A folder for `label_report.json` and the trace plots; without it the report is only printed.
    #[arg(long)]
    report: Option<PathBuf>,
}

/// Labels the dataset's frames with the inverse model and prints how the labels compare with the
/// recorded actions.
pub fn run(args: Args) -> Result<()> {
    if let Some(dir) = &args.report {
        match check_not_input(dir, &[&args.data, &args.idm]) {
            Err(CoreError::OutputIsInput { input, .. }) => bail!(
                "the report folder {} is (or contains, or lies inside) the input {}; choose another --report",
                dir.display(),
                input.display()
            ),
            other => other?,
        }
    }
    let data = InputDataset::read(&args.data)
        .with_context(|| format!("reading {}", args.data.display()))?;
    let check = handoff_learn::check_inverse_model(&args.idm, data).with_context(|| {
        format!(
            "checking {} against {}",
            args.idm.display(),
            args.data.display()
        )
    })?;
    let Some(report) = check.report else {
        bail!(
            "{} has no pair of consecutive frames to label (every episode has one frame)",
            args.data.display()
        );
    };
    if check.seen_episodes == check.episodes {
        println!(
            "note: {} trained on {}; these numbers say how well it fit that data, not how well it labels data it has not seen",
            args.idm.display(),
            args.data.display()
        );
    } else if check.seen_episodes > 0 {
        println!(
            "note: {} trained on {} of the {} episodes of {} (the same frames); for those, these numbers say how well it fit them, not how well it labels data it has not seen",
            args.idm.display(),
            check.seen_episodes,
            check.episodes,
            args.data.display()
        );
    }
    if let Some(tasks) = &check.other_tasks {
        println!(
            "note: {} trained on {} data, and {} is {}",
            args.idm.display(),
            tasks.join(", "),
            args.data.display(),
            check.labeled.info.task
        );
    }
    print_report(&report, "the actions the dataset recorded");
    if let Some(dir) = args.report {
        write_report(&dir, &report, &check.labeled)?;
    }
    Ok(())
}
