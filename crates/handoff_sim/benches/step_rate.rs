//! Control steps per second on one core for cube-grasping and toy-packing scenes: each step is
//! the physics of one control period (at 5 Hz 20 rapier steps of 10 ms; toy packing runs at 4 Hz,
//! 25) plus one rendered 100×100 frame.
//!
//! Run with `cargo bench --profile dev -p handoff_sim`. Besides wall-clock time it reports the
//! thread's CPU time (from `/proc/thread-self/stat`), which stays meaningful when other work
//! shares the machine's cores. On a shared virtual machine both still vary by 10 % from run to
//! run; to compare two builds of the renderer or the physics, count instructions instead, which
//! do not vary: `valgrind --tool=callgrind target/debug/deps/step_rate-<hash> toy_packing/black`
//! (about 90 s), then `callgrind_annotate --inclusive=yes` on its output for `Renderer::render`
//! and `Physics::advance`.
use handoff_core::hash::{fnv1a_extend, FNV1A_START};
use handoff_core::{Embodiment, Env, EpisodeKind};
use handoff_sim::{
    collect, Amount, Catalog, CollectRequest, DemoStyle, Demonstrator, SimEnv, SimError, TaskSpec,
};
use std::time::{Duration, Instant};

/// Steps timed per scene.
const STEPS: usize = 2000;

fn main() -> Result<(), SimError> {
    let catalog = Catalog::builtin()?;
    let scenes = [
        ("cube_grasping", "white", Embodiment::Robot),
        ("cube_grasping", "rainbow_floral", Embodiment::Robot),
        ("cube_grasping", "blue_plate", Embodiment::Robot),
        ("cube_grasping", "white", Embodiment::Human),
        ("cube_grasping", "blue_plate", Embodiment::Human),
        // 6-DoF, the wall, the open box (five parts) and a compound toy.
        ("toy_packing", "black_suit_vampire", Embodiment::Robot),
        ("toy_packing", "green_christmas_tree", Embodiment::Human),
    ];
    // `cargo bench ... -- rainbow` runs only the scenes whose name contains "rainbow".
    let filters: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    for (task, variant, embodiment) in scenes {
        let name = format!("{task}/{variant} {embodiment:?}");
        let task = catalog.task(task)?;
        if !filters.is_empty() && !filters.iter().any(|f| name.contains(f.as_str())) {
            continue;
        }
        let mut env = SimEnv::new(task, variant, embodiment)?;
        let timing = run(&mut env, task, STEPS)?;
        let rate = |d: Duration| timing.steps as f64 / d.as_secs_f64();
        let cpu = timing
            .cpu
            .map(|c| format!(", {:>5.0} by thread CPU time", rate(c)))
            .unwrap_or_default();
        println!(
            "{name:<36}: {:>5.0} control steps/s wall clock{cpu}; per episode median {:>5.0}, best {:>5.0} (one core, {} steps; frames hash {:016x})",
            rate(timing.wall),
            timing.median_episode_rate(),
            timing.best_episode_rate(),
            timing.steps,
            timing.frames_hash
        );
    }
    if filters.is_empty() || filters.iter().any(|f| f == "collect") {
        collect_play(&catalog)?;
    }
    Ok(())
}

/// Times `collect` of 20,000 play steps across the seven cube-grasping variants on all cores.
fn collect_play(catalog: &Catalog) -> Result<(), SimError> {
    let variants = catalog.task("cube_grasping")?.variant_names();
    let req = CollectRequest::new(
        "cube_grasping",
        &variants,
        Embodiment::Robot,
        EpisodeKind::Play,
        Amount::Steps(20_000),
        7,
    );
    let start = Instant::now();
    let episodes = collect(catalog, &req, &|_| {})?;
    let steps: usize = episodes.iter().map(|e| e.len()).sum();
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    println!(
        "collect: {steps} play steps ({} episodes) in {:.1} s on {threads} threads",
        episodes.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

struct Timing {
    steps: usize,
    wall: Duration,
    cpu: Option<Duration>,
    /// Steps per second of each episode (wall clock), to see through interference from other work.
    episode_rates: Vec<f64>,
    /// FNV-1a hash of every rendered frame: a renderer change that claims to leave the images
    /// as they were must leave it as it was.
    frames_hash: u64,
}

impl Timing {
    fn median_episode_rate(&self) -> f64 {
        let mut rates = self.episode_rates.clone();
        rates.sort_by(f64::total_cmp);
        rates.get(rates.len() / 2).copied().unwrap_or(0.0)
    }

    fn best_episode_rate(&self) -> f64 {
        self.episode_rates.iter().copied().fold(0.0, f64::max)
    }
}

/// Runs expert episodes (the task's horizon each) for `steps` steps, timing the expert and
/// `Env::step` (frames are hashed after each episode, outside the timing).
fn run(env: &mut SimEnv, task: &TaskSpec, steps: usize) -> Result<Timing, SimError> {
    let mut wall = Duration::ZERO;
    let mut cpu = Some(Duration::ZERO);
    let mut done = 0;
    let mut episode = 0u64;
    let mut episode_rates = Vec::new();
    let mut frames_hash = FNV1A_START;
    while done < steps {
        env.reset(episode)?;
        let mut expert = Demonstrator::new(DemoStyle::Robot, &task.success, episode);
        let mut frames = Vec::with_capacity(task.horizon);
        let (wall_start, cpu_start) = (Instant::now(), thread_cpu_time());
        for _ in 0..task.horizon {
            let action = expert.act(&env.state());
            frames.push(env.step(&action)?.observation.image);
            done += 1;
        }
        let elapsed = wall_start.elapsed();
        wall += elapsed;
        episode_rates.push(task.horizon as f64 / elapsed.as_secs_f64());
        cpu = match (cpu, cpu_start, thread_cpu_time()) {
            (Some(total), Some(a), Some(b)) => Some(total + b.saturating_sub(a)),
            _ => None,
        };
        for frame in &frames {
            frames_hash = fnv1a_extend(frames_hash, frame.pixels());
        }
        episode += 1;
    }
    Ok(Timing {
        steps: done,
        wall,
        cpu,
        episode_rates,
        frames_hash,
    })
}

/// CPU time of the calling thread (user + system), where Linux exposes it.
fn thread_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let after_name = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}
