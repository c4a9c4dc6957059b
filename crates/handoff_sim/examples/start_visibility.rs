//! How often the policy can see its target when an episode starts: per variant, the share of
//! starts whose first frame shows the task's target object below the mask line (the paper
//! zeroes the top 36 rows), under it only, or nowhere in the image. The starts are the
//! evaluation trials' (`SeedStream::EvaluationTrial` of the experiment seed), so the seeds it
//! lists with `--hidden` split an evaluation's `rollouts.json` by what the first frame showed.
//!
//! ```text
//! cargo run --profile dev -p handoff_sim --example start_visibility -- reaching
//!     [--starts 100] [--experiment-seed 0] [--embodiment robot|human] [--hidden]
//! ```
//!
//! The task is a builtin name or a task file's path.
use handoff_core::seed::{derive_seed, SeedStream};
use handoff_core::{Embodiment, Env, IMAGE_SIZE};
use handoff_sim::{is_task_file, Catalog, SimEnv, SimError};
use std::path::Path;

/// Rows the paper's mask zeroes in a 100-row image.
const MASKED_ROWS: usize = 36;
/// Fewest target pixels that count as seeing it (a 5 cm cube at the start covers 100-300).
const MIN_PIXELS: usize = 10;

/// What the first frames showed of the target over a variant's starts.
#[derive(Default)]
struct Counts {
    visible: usize,
    under_mask_only: usize,
    out_of_view: usize,
    hidden_seeds: Vec<u64>,
}

struct Args {
    task: String,
    starts: u64,
    experiment_seed: u64,
    embodiment: Embodiment,
    list_hidden: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let mut args = Args {
        task: String::new(),
        starts: 100,
        experiment_seed: 0,
        embodiment: Embodiment::Robot,
        list_hidden: false,
    };
    let number = |flag: &str, value: Option<String>| -> Result<u64, String> {
        let value = value.ok_or(format!("{flag} needs a value"))?;
        value
            .parse()
            .map_err(|_| format!("{flag}: `{value}` is not a whole number"))
    };
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--starts" => args.starts = number("--starts", it.next())?,
            "--experiment-seed" => args.experiment_seed = number("--experiment-seed", it.next())?,
            "--embodiment" => {
                args.embodiment = match it.next().as_deref() {
                    Some("robot") => Embodiment::Robot,
                    Some("human") => Embodiment::Human,
                    other => return Err(format!("--embodiment robot|human, got {other:?}")),
                }
            }
            "--hidden" => args.list_hidden = true,
            flag if flag.starts_with("--") => return Err(format!("unknown option {flag}")),
            task => args.task = task.to_string(),
        }
    }
    if args.task.is_empty() {
        return Err("usage: start_visibility TASK [--starts N] [--experiment-seed S] [--embodiment robot|human] [--hidden]".into());
    }
    Ok(args)
}

fn count(env: &mut SimEnv, args: &Args) -> Result<Counts, SimError> {
    let n = IMAGE_SIZE as usize;
    let mut counts = Counts::default();
    for trial in 0..args.starts {
        let seed = derive_seed(args.experiment_seed, SeedStream::EvaluationTrial { trial });
        env.reset(seed)?;
        let mask = env.target_mask();
        let below = mask[MASKED_ROWS * n..].iter().filter(|m| **m).count();
        let all = mask.iter().filter(|m| **m).count();
        if below >= MIN_PIXELS {
            counts.visible += 1;
            continue;
        }
        counts.hidden_seeds.push(seed);
        match all >= MIN_PIXELS {
            true => counts.under_mask_only += 1,
            false => counts.out_of_view += 1,
        }
    }
    Ok(counts)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let mut catalog = Catalog::builtin()?;
    let name = match is_task_file(&args.task) {
        true => catalog.load_file(Path::new(&args.task))?,
        false => args.task.clone(),
    };
    let task = catalog.task(&name)?;
    let share = |k: usize| 100.0 * k as f64 / args.starts.max(1) as f64;
    println!(
        "{name}, {:?} camera, {} evaluation starts of experiment seed {}: the target object in the first frame",
        args.embodiment, args.starts, args.experiment_seed
    );
    for variant in task.variant_names() {
        let mut env = SimEnv::new(task, variant, args.embodiment)?;
        let c = count(&mut env, &args)?;
        println!(
            "  {variant:<24} below the mask line {:5.1} %, under the mask only {:5.1} %, out of view {:5.1} %",
            share(c.visible),
            share(c.under_mask_only),
            share(c.out_of_view)
        );
        if args.list_hidden {
            let seeds: Vec<String> = c.hidden_seeds.iter().map(u64::to_string).collect();
            println!("    hidden at: {}", seeds.join(" "));
        }
    }
    Ok(())
}
