//! `handoff collect`: record episodes in the simulator into a LeRobot-format dataset.
use anyhow::{bail, Context, Result};
use handoff_core::{Dataset, DatasetInfo, Embodiment, Episode, EpisodeKind, WriteMode};
use handoff_sim::{Amount, Catalog, CollectRequest, StyleGap};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `handoff collect`.
#[derive(clap::Args)]
pub struct Args {
    /// Task name (see `configs/tasks/`), e.g. `cube_grasping`, or the path of a task file
    /// (`my_task.toml`): tasks are data, so a new one needs no rebuild.
    #[arg(long)]
    task: String,
    /// Variant(s) to collect in, comma-separated; episodes cycle through them. Default: all of the task's variants.
    #[arg(long, value_delimiter = ',')]
    variants: Vec<String>,
    /// Who holds the camera.
    #[arg(long, value_enum, default_value = "robot")]
    embodiment: EmbodimentArg,
    /// Expert demos or task-agnostic play.
    #[arg(long, value_enum, default_value = "demo")]
    kind: KindArg,
    /// Number of episodes.
    #[arg(long, conflicts_with = "steps")]
    episodes: Option<usize>,
    /// Number of steps (frames) in all. Play is cut into episodes of 200 steps and the last
    /// one is cut to fit, so play has exactly this many; demos are never cut: episodes are
    /// collected until the total reaches it, so demos usually hold a few more.
    #[arg(long)]
    steps: Option<usize>,
    /// Base seed; the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing dataset at `--out` (only a dataset handoff wrote).
    #[arg(long)]
    overwrite: bool,
    /// How far the simulated person's style is from the robot expert's, 0 to 1 (human demos):
    /// 0 demonstrates exactly as the scripted expert does, 1 (the default) is the full human
    /// style (slower bell-shaped moves, pauses, tremor, a diagonal descent, a higher, off-centre
    /// pinch and a longer squeeze); in between, each habit is interpolated.
    #[arg(long, value_parser = parse_style_gap)]
    style_gap: Option<StyleGap>,
    /// Demos that begin only once this subtask of the task is done (`grasp`: the person picks
    /// the object up, then records the rest), for the `--after-fraction` of the episodes.
    #[arg(long)]
    after_subtask: Option<String>,
    /// The fraction of episodes that `--after-subtask` cuts, 0 to 1 (spread evenly).
    #[arg(long, default_value_t = 1.0, requires = "after_subtask")]
    after_fraction: f32,
    /// Extra task TOML files to load besides the built-in ones.
    #[arg(long = "task-file")]
    task_files: Vec<PathBuf>,
}

/// Embodiment on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum EmbodimentArg {
    /// The robot gripper and wrist camera.
    Robot,
    /// The human hand and forearm camera.
    Human,
}

/// Episode kind on the command line.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum KindArg {
    /// Scripted expert demonstrations.
    Demo,
    /// Task-agnostic play.
    Play,
}

/// Collects, writes and summarizes.
pub fn run(args: Args) -> Result<()> {
    let mode = if args.overwrite {
        WriteMode::Overwrite
    } else {
        WriteMode::CreateNew
    };
    let mut inputs: Vec<&Path> = args.task_files.iter().map(PathBuf::as_path).collect();
    if handoff_sim::is_task_file(&args.task) {
        inputs.push(Path::new(&args.task));
    }
    // Checked again under the output lock when writing; here to fail before simulating.
    Dataset::check_target(&args.out, mode, &inputs)?;
    let mut catalog = Catalog::builtin()?;
    for file in &args.task_files {
        catalog.load_file(file)?;
    }
    let task_name = catalog.resolve(&args.task, Path::new(""))?;
    let task = catalog.task(&task_name)?;
    let variants: Vec<String> = if args.variants.is_empty() {
        task.variant_names().into_iter().map(String::from).collect()
    } else {
        args.variants.clone()
    };
    let embodiment = match args.embodiment {
        EmbodimentArg::Robot => Embodiment::Robot,
        EmbodimentArg::Human => Embodiment::Human,
    };
    let kind = match args.kind {
        KindArg::Demo => EpisodeKind::Demo,
        KindArg::Play => EpisodeKind::Play,
    };
    let amount = match (args.episodes, args.steps) {
        (Some(n), _) => Amount::Episodes(n),
        (None, Some(n)) => Amount::Steps(n),
        (None, None) => bail!("say how much to collect: --episodes N or --steps N"),
    };
    let names: Vec<&str> = variants.iter().map(String::as_str).collect();
    if args.style_gap.is_some() && (embodiment, kind) != (Embodiment::Human, EpisodeKind::Demo) {
        bail!("--style-gap is the simulated person's: it applies to `--embodiment human --kind demo` only");
    }
    let mut request = CollectRequest::new(&task_name, &names, embodiment, kind, amount, args.seed);
    let gap = args.style_gap.unwrap_or_default();
    request.style_gap = gap;
    request.after_subtask = args
        .after_subtask
        .clone()
        .map(|subtask| handoff_sim::AfterSubtask {
            subtask,
            fraction: args.after_fraction,
        });
    let started = Instant::now();
    let bar = progress(amount);
    let episodes = handoff_sim::collect(&catalog, &request, &|ep: &Episode| match amount {
        Amount::Episodes(_) => bar.inc(1),
        Amount::Steps(_) => bar.inc(ep.len() as u64),
    })?;
    bar.finish_and_clear();
    let simulated = started.elapsed();
    let info = DatasetInfo {
        provenance: None,
        style_gap: gap.recorded(),
        after_subtask: request
            .after_subtask
            .as_ref()
            .map(|a| handoff_core::AfterSubtaskInfo {
                subtask: a.subtask.clone(),
                fraction: a.fraction,
            }),
        fps: task.control_hz,
        action_space: task.action_space,
        embodiment,
        kind,
        task: task_name.clone(),
        variants,
        camera: handoff_sim::camera_info(embodiment),
    };
    let dataset = Dataset { info, episodes };
    dataset
        .write_with_inputs(&args.out, mode, &inputs)
        .with_context(|| format!("writing {}", args.out.display()))?;
    summarize(
        &dataset,
        &args.out,
        simulated.as_secs_f64(),
        started.elapsed().as_secs_f64(),
    );
    Ok(())
}

/// A `--style-gap` value: a number within [0, 1].
fn parse_style_gap(text: &str) -> std::result::Result<StyleGap, String> {
    text.parse::<f32>()
        .ok()
        .and_then(StyleGap::new)
        .ok_or_else(|| format!("`{text}` is not a number within [0, 1]"))
}

fn progress(amount: Amount) -> ProgressBar {
    let (n, unit) = match amount {
        Amount::Episodes(n) => (n, "episodes"),
        Amount::Steps(n) => (n, "steps"),
    };
    let bar = ProgressBar::new(n as u64);
    let template = format!(
        "{{spinner}} collecting [{{bar:40}}] {{pos}}/{{len}} {unit} ({{per_sec}}, eta {{eta}})"
    );
    bar.set_style(
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

fn summarize(ds: &Dataset, out: &std::path::Path, simulated_s: f64, total_s: f64) {
    let mut per_variant: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for ep in &ds.episodes {
        let entry = per_variant.entry(ep.variant.as_str()).or_default();
        entry.0 += 1;
        entry.1 += usize::from(ep.success == Some(true));
    }
    let frames = ds.num_frames();
    println!(
        "{}: {} {:?} {:?} episodes of {}, {} frames, in {:.1} s ({:.0} steps/s simulated, {:.1} s writing)",
        out.display(), ds.episodes.len(), ds.info.embodiment, ds.info.kind, ds.info.task, frames, total_s,
        frames as f64 / simulated_s.max(1e-9), total_s - simulated_s
    );
    if ds.info.kind == EpisodeKind::Demo {
        println!("{:<20} {:>8} {:>9}", "variant", "episodes", "success");
        for (variant, (n, ok)) in per_variant {
            println!(
                "{variant:<20} {n:>8} {:>8.1}%",
                100.0 * ok as f64 / n.max(1) as f64
            );
        }
    }
}
