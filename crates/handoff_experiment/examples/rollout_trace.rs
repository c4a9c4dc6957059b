//! Where a trained policy fails: rolls a BC run out in one variant with the evaluation's seeds
//! and, for each failure (or every rollout with `ALL=1`), prints per step the fingertips', the
//! target's positions, the fingers' opening and the commanded action. The last line counts the
//! rollouts by how far they got: never closed, closed away from the target (over 1.5 cm),
//! closed near it but never lifted it, lifted it but not high enough (or dropped it), success.
//!
//! `cargo run --profile dev -p handoff_experiment --example rollout_trace -- <bc run> <task> <variant> [trials] [eval seed]`
use handoff_core::{Embodiment, Env, Policy, GRIPPER_CLOSE};
use handoff_experiment::eval::EvalSpec;
use handoff_learn::TrainedPolicy;
use handoff_sim::{Catalog, SimEnv};
use std::collections::BTreeMap;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [run, task, variant, rest @ ..] = args.as_slice() else {
        return Err("usage: rollout_trace <bc run> <task> <variant> [trials] [eval seed]".into());
    };
    let number = |i: usize, default: u64| -> Result<u64, String> {
        rest.get(i).map_or(Ok(default), |s| {
            s.parse()
                .map_err(|e| format!("'{s}': {e} (a whole number)"))
        })
    };
    let trials = number(0, 100)?;
    let eval_seed = number(1, 0)?;
    let catalog = Catalog::builtin()?;
    let spec = catalog.task(task)?;
    let mut env = SimEnv::new(spec, variant, Embodiment::Robot)?;
    let mut policy = TrainedPolicy::load(Path::new(run))?;
    let all = std::env::var("ALL").is_ok();
    let mut kinds: BTreeMap<&str, usize> = BTreeMap::new();
    // The seeds `handoff eval` and the experiment's evaluation use.
    let seeds = EvalSpec {
        task: task.clone(),
        variants: vec![variant.clone()],
        trials: trials as usize,
        seed: eval_seed,
    }
    .seeds();
    for (trial, seed) in seeds.into_iter().enumerate() {
        let mut observation = env.reset(seed)?;
        policy.reset();
        let mut lines = Vec::new();
        let mut success = false;
        let mut closed_near = false;
        let mut lifted_with = false;
        let mut ever_closed = false;
        for step in 0..spec.horizon {
            let state = env.state();
            let action = policy.act(&observation)?;
            let target = &state.objects[state.target];
            let tcp = state.tcp_in_world_m;
            let p = target.position_m;
            let d = ((tcp[0] - p[0]).powi(2) + (tcp[1] - p[1]).powi(2)).sqrt();
            if action.gripper == GRIPPER_CLOSE {
                ever_closed = true;
                closed_near |= d < 0.015;
            }
            lifted_with |= p[2] > target.rest_height_m + 0.01;
            let f = |v: [f32; 3]| format!("({:+.3} {:+.3} {:+.3})", v[0], v[1], v[2]);
            lines.push(format!(
                "  {step:>3} tcp {} target {} fingers {:.3} grasp {:+.0} act {} {:+.0}",
                f(tcp),
                f(p),
                state.finger_offset_m,
                observation.grasp_state,
                f(action.delta_position),
                action.gripper,
            ));
            let outcome = env.step(&action)?;
            observation = outcome.observation;
            if outcome.success {
                success = true;
                break;
            }
        }
        if success && !all {
            continue;
        }
        let kind = match (success, ever_closed, closed_near, lifted_with) {
            (true, ..) => "success",
            (_, false, ..) => "never closed",
            (_, _, false, _) => "closed away from the target",
            (_, _, _, false) => "closed near it, never lifted it",
            _ => "lifted it, not high enough or dropped",
        };
        *kinds.entry(kind).or_default() += 1;
        println!("trial {trial} (seed {seed}): {kind}");
        for line in &lines {
            println!("{line}");
        }
    }
    println!("{kinds:?} of {trials}");
    Ok(())
}
