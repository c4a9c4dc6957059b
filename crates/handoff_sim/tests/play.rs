//! Play covers the behaviours of appendix A.4 (longer statistics and the time to collect 20,000
//! play steps: `cargo run --release -p handoff_sim --example play_stats`).
use handoff_core::{Embodiment, Env};
use handoff_sim::{Catalog, PlayGenerator, SimEnv};

/// Counts, over `steps` of play, the steps with an object lifted, the lifts and the drops.
fn play_stats(task: &str, variant: &str, steps: usize, seed: u64) -> (usize, usize, usize) {
    let catalog = Catalog::builtin().unwrap();
    let mut env = SimEnv::new(catalog.task(task).unwrap(), variant, Embodiment::Robot).unwrap();
    env.reset(seed).unwrap();
    let mut play = PlayGenerator::new(seed);
    let (mut lifted_steps, mut lifts, mut drops) = (0, 0, 0);
    let mut was_lifted = false;
    for _ in 0..steps {
        let action = play.act(&env.state());
        env.step(&action).unwrap();
        let s = env.state();
        let lifted = s
            .objects
            .iter()
            .any(|o| o.position_m[2] > o.rest_height_m + 0.03);
        lifted_steps += usize::from(lifted);
        lifts += usize::from(lifted && !was_lifted);
        drops += usize::from(!lifted && was_lifted);
        was_lifted = lifted;
    }
    (lifted_steps, lifts, drops)
}

#[test]
fn play_grasps_lifts_and_drops() {
    let (lifted_steps, lifts, drops) = play_stats("reaching", "both_distractors", 300, 4);
    assert!(
        lifts >= 2 && drops >= 1,
        "lifts {lifts}, drops {drops}, lifted steps {lifted_steps}"
    );
    assert!(
        lifted_steps > 20 && lifted_steps < 250,
        "lifted steps {lifted_steps}"
    );
}
