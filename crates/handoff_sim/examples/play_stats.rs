//! Play statistics over 2,000 steps of three scenes (steps with an object lifted, lifts, drops)
//! and the time `collect` takes for 20,000 play steps across the cube-grasping variants.
//!
//! Run with `cargo run --release -p handoff_sim --example play_stats`.
use handoff_core::{Embodiment, Env, EpisodeKind};
use handoff_sim::{collect, Amount, Catalog, CollectRequest, PlayGenerator, SimEnv, SimError};

/// Steps with an object lifted, lifts and drops over `steps` of play from `seed`.
struct PlayStats {
    lifted_steps: usize,
    lifts: usize,
    drops: usize,
}

fn play_stats(
    catalog: &Catalog,
    task: &str,
    variant: &str,
    steps: usize,
    seed: u64,
) -> Result<PlayStats, SimError> {
    let mut env = SimEnv::new(catalog.task(task)?, variant, Embodiment::Robot)?;
    env.reset(seed)?;
    let mut play = PlayGenerator::new(seed);
    let mut stats = PlayStats {
        lifted_steps: 0,
        lifts: 0,
        drops: 0,
    };
    let mut was_lifted = false;
    for _ in 0..steps {
        let action = play.act(&env.state());
        env.step(&action)?;
        let lifted = env
            .state()
            .objects
            .iter()
            .any(|o| o.position_m[2] > o.rest_height_m + 0.03);
        stats.lifted_steps += usize::from(lifted);
        stats.lifts += usize::from(lifted && !was_lifted);
        stats.drops += usize::from(!lifted && was_lifted);
        was_lifted = lifted;
    }
    Ok(stats)
}

fn main() -> Result<(), SimError> {
    let catalog = Catalog::builtin()?;
    for (task, variant) in [
        ("reaching", "both_distractors"),
        ("cube_grasping", "white"),
        ("cube_grasping", "green_plate"),
    ] {
        let s = play_stats(&catalog, task, variant, 2000, 1)?;
        println!(
            "{task}/{variant}: 2000 play steps, {} with an object lifted, {} lifts, {} drops",
            s.lifted_steps, s.lifts, s.drops
        );
    }
    let variants = catalog.task("cube_grasping")?.variant_names();
    let req = CollectRequest::new(
        "cube_grasping",
        &variants,
        Embodiment::Robot,
        EpisodeKind::Play,
        Amount::Steps(20_000),
        7,
    );
    let start = std::time::Instant::now();
    let episodes = collect(&catalog, &req, &|_| {})?;
    let steps: usize = episodes.iter().map(|e| e.len()).sum();
    println!(
        "collect: {steps} play steps in {} episodes, {:.1} s",
        episodes.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
