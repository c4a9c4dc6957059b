//! `handoff eval`: closed-loop rollouts of a trained policy in simulated task variants.
use anyhow::{Context, Result};
use handoff_experiment::report::{task_table, terminal_text, Report};
use handoff_experiment::{Method, TaskSpec};
use handoff_sim::Catalog;
use std::path::PathBuf;

/// Arguments of `handoff eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The BC run folder (from `handoff train-bc`).
    #[arg(long)]
    policy: PathBuf,
    /// Task name.
    #[arg(long)]
    task: String,
    /// Variants to evaluate in (comma-separated; default: all of the task's).
    #[arg(long, value_delimiter = ',')]
    variants: Vec<String>,
    /// Trials per variant.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder for `rollouts.json` and GIFs (default: `<policy>/eval`).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Rolls out, writes records and GIFs, prints success rate ± standard error per variant.
pub fn run(args: Args) -> Result<()> {
    let catalog = Catalog::builtin()?;
    let task = catalog.task(&args.task)?;
    let variants = if args.variants.is_empty() {
        task.variant_names().into_iter().map(String::from).collect()
    } else {
        args.variants.clone()
    };
    let spec = TaskSpec {
        task: args.task.clone(),
        robot_variant: variants[0].clone(),
        robot_demos: 1,
        human_variants: vec![],
        human_demos_per_variant: 0,
        play_variants: vec![],
        play_steps: 0,
        eval_variants: variants.clone(),
        trials: args.trials,
    };
    let out = args.out.unwrap_or_else(|| args.policy.join("eval"));
    let root = out.parent().map(PathBuf::from).unwrap_or_default();
    let records = handoff_experiment::rollouts(
        &catalog,
        &spec,
        Method::Ours,
        &args.policy,
        &out,
        &root,
        args.seed,
    )?;
    let path = out.join("rollouts.json");
    handoff_experiment::write_json(&path, &records)
        .with_context(|| format!("writing {}", path.display()))?;
    let table = task_table(
        &args.task,
        &variants[0],
        &variants,
        &[Method::Ours],
        &records,
    );
    let report = Report {
        name: args.policy.display().to_string(),
        tables: vec![table],
        labels: vec![],
        loss_curves: vec![],
        gifs: vec![],
        seconds: 0.0,
    };
    println!("{}", terminal_text(&report).replace("ours", "policy"));
    println!("rollouts: {}; GIFs in {}", path.display(), out.display());
    Ok(())
}
