//! Where a scripted demonstrator fails: runs `episodes` first-attempt demonstrations of one
//! variant (the seeds `collect` and the demonstrator measurement use) and, for each failure,
//! prints the fingertips', target's and support's positions every few steps.
//!
//! `cargo run --profile dev -p handoff_sim --example demo_failures -- <task> <variant> <robot|human> [episodes]`
//! (`<task>` a builtin task's name or the path of a task file)
use handoff_core::hash::{fnv1a_extend, FNV1A_START};
use handoff_core::{Embodiment, Env};
use handoff_sim::{measurement_seed, Catalog, DemoStyle, Demonstrator, SimEnv, StyleGap};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [task, variant, who, rest @ ..] = args.as_slice() else {
        return Err("usage: demo_failures <task> <variant> <robot|human> [episodes]".into());
    };
    let episodes: u64 = match rest.first() {
        Some(s) => s
            .parse()
            .map_err(|e| format!("episodes '{s}': {e} (a whole number)"))?,
        None => 40,
    };
    let embodiment = match who.as_str() {
        "robot" => Embodiment::Robot,
        "human" => Embodiment::Human,
        other => return Err(format!("embodiment {other:?}: robot or human").into()),
    };
    let mut catalog = Catalog::builtin()?;
    let name = catalog.resolve(task, std::path::Path::new("."))?;
    let spec = catalog.task(&name)?;
    let salt = spec
        .variant_names()
        .iter()
        .position(|v| v == variant)
        .ok_or_else(|| format!("no variant {variant:?} in {task}"))?;
    let mut env = SimEnv::new(spec, variant, embodiment)?;
    let mut failures = 0;
    // FNV-1a over every action's bits: a demonstrator change meant to leave this variant's
    // demonstrations as they were must leave it as it was.
    let mut actions_hash = FNV1A_START;
    for i in 0..episodes {
        let seed = measurement_seed(salt, i);
        let style = DemoStyle::of(embodiment, StyleGap::FULL);
        let mut expert = Demonstrator::new(style, &spec.success, seed);
        env.reset(seed)?;
        let mut trace = Vec::new();
        let mut success = false;
        for step in 0..spec.horizon {
            let state = env.state();
            let action = expert.act(&state);
            for v in action.delta_position.iter().chain([&action.gripper]) {
                actions_hash = fnv1a_extend(actions_hash, &v.to_bits().to_le_bytes());
            }
            let f = |p: [f32; 3]| format!("({:+.3} {:+.3} {:+.3})", p[0], p[1], p[2]);
            let support = state.onto.map(|o| f(state.objects[o].position_m));
            trace.push(format!(
                "  {step:>3} tcp {} target {} onto {} grip {:+.2} fingers {:.3}",
                f(state.tcp_in_world_m),
                f(state.objects[state.target].position_m),
                support.unwrap_or_default(),
                action.gripper,
                state.finger_offset_m
            ));
            if env.step(&action)?.success {
                success = true;
                break;
            }
        }
        if !success {
            failures += 1;
            println!(
                "episode {i} (seed {seed}) failed; subtasks {:?}",
                env.subtasks_done()
            );
            for line in trace
                .iter()
                .step_by(if std::env::var("EVERY").is_ok() { 1 } else { 2 })
            {
                println!("{line}");
            }
        }
    }
    println!("{failures} of {episodes} failed; actions hash {actions_hash:016x}");
    Ok(())
}
