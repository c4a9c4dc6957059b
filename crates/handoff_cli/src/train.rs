//! `handoff train-idm`, `handoff train-bc` and `handoff train-cyclegan`: one training loop.
use anyhow::{bail, Context, Result};
use handoff_learn::{
    InputDataset, NetworkSizes, OnExisting, Preset, RunOptions, RunOutcome, TrainFileConfig,
};
use std::path::{Path, PathBuf};

/// Arguments shared by both training commands.
#[derive(clap::Args)]
pub struct Args {
    /// A training config TOML (see `configs/idm/`, `configs/bc/`, `configs/cyclegan/`).
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// A preset shipped in `configs/`: `paper` or `cpu`.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Dataset folders to train on (repeat or comma-separate; each folder once).
    #[arg(long = "data", required = true, value_delimiter = ',')]
    data: Vec<PathBuf>,
    /// The run folder to write.
    #[arg(long)]
    out: PathBuf,
    /// Train for this many steps instead of the config's.
    #[arg(long)]
    steps: Option<usize>,
    /// Replace an existing run folder (only one handoff wrote as a training run).
    #[arg(long, conflicts_with = "resume")]
    overwrite: bool,
    /// Continue an interrupted run from its last checkpoint (a finished run is left as it is).
    #[arg(long)]
    resume: bool,
    /// Where to train: `cpu` (default), `wgpu` (a build with `--features wgpu`) or `cuda`
    /// (`--features cuda`).
    #[arg(long, default_value = "cpu")]
    device: String,
}

impl Args {
    fn options(&self) -> Result<RunOptions> {
        handoff_learn::set_compute(handoff_learn::Compute::from_name(&self.device)?)?;
        let on_existing = match (self.overwrite, self.resume) {
            (true, _) => OnExisting::Overwrite,
            (false, true) => OnExisting::Resume,
            (false, false) => OnExisting::Refuse,
        };
        Ok(RunOptions {
            on_existing,
            steps_override: self.steps,
            progress: true,
        })
    }

    fn datasets(&self) -> Result<Vec<InputDataset>> {
        if self.data.is_empty() {
            bail!("give at least one --data folder");
        }
        self.data
            .iter()
            .map(|p| {
                InputDataset::read(p).with_context(|| format!("reading dataset {}", p.display()))
            })
            .collect()
    }
}

/// Trains the inverse dynamics model on robot play.
pub fn run_idm(args: Args) -> Result<()> {
    run(args, handoff_learn::train_idm)
}

/// Trains the BC policy on robot demos plus labeled human demos (or any labeled datasets).
pub fn run_bc(args: Args) -> Result<()> {
    run(args, handoff_learn::train_bc)
}

/// Trains a CycleGAN on robot frames (robot datasets) and human frames (human datasets).
pub fn run_cyclegan(args: Args) -> Result<()> {
    run(args, handoff_learn::train_cyclegan)
}

/// A training function of `handoff_learn`.
type Train<N> = fn(
    &TrainFileConfig<N>,
    &[InputDataset],
    &Path,
    RunOptions,
) -> handoff_learn::Result<RunOutcome>;

/// Reads the config (file or preset), chooses the device, reads the data, trains, prints.
fn run<N: NetworkSizes>(args: Args, train: Train<N>) -> Result<()> {
    let config = match &args.config {
        Some(path) => TrainFileConfig::<N>::from_toml_file(path)?,
        None => TrainFileConfig::<N>::preset(Preset::from_name(&args.preset)?)?,
    };
    let opts = args.options()?;
    let outcome = train(&config, &args.datasets()?, &args.out, opts)?;
    print_outcome(&outcome);
    Ok(())
}

fn print_outcome(outcome: &RunOutcome) {
    let s = outcome.summary();
    if let RunOutcome::AlreadyFinished(_) = outcome {
        println!(
            "{} already finished {} steps; nothing to resume (no file changed)",
            s.run_dir.display(),
            s.steps
        );
    }
    for warning in &s.warnings {
        eprintln!("warning: {warning}");
    }
    if s.skipped_episodes > 0 {
        println!(
            "skipped {} episode(s) without a usable sample (e.g. one frame)",
            s.skipped_episodes
        );
    }
    print_summary(s);
}

fn print_summary(s: &handoff_learn::RunSummary) {
    println!(
        "{}: {} steps, final train loss {:.4}, validation loss {}, {} train / {} validation samples, {:.0} samples/s, {:.0} s",
        s.run_dir.display(), s.steps, s.final_train_loss,
        s.final_val_loss.map(|v| format!("{v:.4}")).unwrap_or_else(|| "n/a".into()),
        s.train_samples, s.val_samples, s.samples_per_s, s.seconds
    );
}
