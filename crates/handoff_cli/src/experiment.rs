//! `handoff experiment`: the paper's comparison, from one spec file, cached stage by stage.
use anyhow::Result;
use handoff_experiment::{
    recordings, report::terminal_text, run_experiment, ExperimentDir, ExperimentSpec,
    RecordingsSpec,
};
use handoff_sim::Catalog;
use std::path::PathBuf;

/// Arguments of `handoff experiment`.
#[derive(clap::Args)]
pub struct Args {
    /// The experiment spec (see `configs/experiments/`).
    spec: PathBuf,
    /// The experiment folder (default: `experiments/<spec name>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where the networks train and run: `cpu` (default), `wgpu` or `cuda` (builds with that
    /// feature). Stages cached on another device are reused as they are.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Plans (validating everything before any work), runs or resumes, and prints the report.
pub fn run(args: Args) -> Result<()> {
    handoff_learn::set_compute(handoff_learn::Compute::from_name(&args.device)?)?;
    if RecordingsSpec::is_recordings_spec(&args.spec)? {
        return run_recordings(args);
    }
    let mut catalog = Catalog::builtin()?;
    let spec = ExperimentSpec::from_file(&args.spec)?;
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("experiments").join(&spec.name));
    let plan = spec.plan(&args.spec, &mut catalog)?;
    let outcome = run_experiment(&plan, &catalog, &out)?;
    let dir = ExperimentDir::new(&out);
    println!("{}", terminal_text(&outcome.report));
    println!(
        "\n{} stages ran, {} came from the cache, in {:.0} s (the stages' own time, summed \
         whichever run computed them: {:.0} s). Report: {}, {}",
        outcome.ran.len(),
        outcome.cached.len(),
        outcome.report.seconds,
        outcome.report.stage_seconds,
        dir.file("report.md").display(),
        dir.file("report.html").display()
    );
    Ok(())
}

/// An experiment on imported recordings (`[[recordings]]` instead of `[[tasks]]`): trained,
/// labeled and judged offline, no simulator.
fn run_recordings(args: Args) -> Result<()> {
    let spec = RecordingsSpec::from_file(&args.spec)?;
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("experiments").join(&spec.name));
    let outcome = handoff_experiment::run_recordings(&spec, &args.spec, &out)?;
    let dir = ExperimentDir::new(&out);
    println!("{}", recordings::markdown(&outcome.report));
    println!(
        "{} stages ran, {} came from the cache, in {:.0} s. Report: {}",
        outcome.ran.len(),
        outcome.cached.len(),
        outcome.report.seconds,
        dir.file("report.md").display()
    );
    Ok(())
}
