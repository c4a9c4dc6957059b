//! `handoff eval`: closed-loop rollouts of a trained policy in simulated task variants.
use anyhow::Result;
use handoff_experiment::eval::{run_eval, EvalSpec};
use handoff_sim::Catalog;
use std::path::{Path, PathBuf};

/// Arguments of `handoff eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The BC run folder (from `handoff train-bc`).
    #[arg(long)]
    policy: PathBuf,
    /// Task name, or the path of a task file (`my_task.toml`).
    #[arg(long)]
    task: String,
    /// Variants to evaluate in (comma-separated; default: all of the task's).
    #[arg(long, value_delimiter = ',')]
    variants: Vec<String>,
    /// Trials per variant (at least 1).
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder for `rollouts.json`, GIFs and action traces (default: `<policy>/eval`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace an earlier evaluation in the output folder.
    #[arg(long)]
    overwrite: bool,
}

/// Rolls out, writes records, GIFs and action traces, prints success rate ± standard error per variant.
pub fn run(args: Args) -> Result<()> {
    let mut catalog = Catalog::builtin()?;
    let task_name = catalog.resolve(&args.task, Path::new(""))?;
    let variants = if args.variants.is_empty() {
        let task = catalog.task(&task_name)?;
        task.variant_names().into_iter().map(String::from).collect()
    } else {
        args.variants
    };
    let spec = EvalSpec {
        task: task_name,
        variants,
        trials: args.trials,
        seed: args.seed,
    };
    let out = args.out.unwrap_or_else(|| args.policy.join("eval"));
    let outcome = run_eval(&catalog, &spec, &args.policy, &out, args.overwrite)?;
    println!("\n{}: {}", args.policy.display(), outcome.summary.text());
    println!(
        "rollouts: {}; GIFs and action traces (PNG) of each variant's first success and failure in {}",
        outcome.rollouts_path.display(),
        out.display()
    );
    Ok(())
}
