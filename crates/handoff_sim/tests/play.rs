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

/// 6-DoF play turns the wrist like a person at a teleoperation device: back upright at the start
/// as fast as the demonstrators do, then held upright through most primitives and tilted
/// through some, so the inverse model does not learn that every step turns the wrist at random.
#[test]
fn six_dof_play_straightens_the_wrist_then_holds_or_tilts_it() {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task("toy_packing").unwrap();
    let mut env = SimEnv::new(task, "black_suit_vampire", Embodiment::Robot).unwrap();
    env.reset(11).unwrap();
    let mut play = PlayGenerator::new(11);
    let (mut turns, mut tilts) = (Vec::new(), Vec::new());
    for _ in 0..400 {
        let action = play.act(&env.state());
        env.step(&action).unwrap();
        turns.push(action.delta_rotation.unwrap());
        // Cosine of half the wrist's angle from its upright orientation.
        tilts.push(env.state().wrist_rotation.unwrap()[3].abs());
    }
    let largest = |t: &[f32; 3]| t.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    // The wrist starts turned 20-30 degrees towards the wall and is upright two steps later.
    assert!(largest(&turns[0]) > 0.5, "first turn {:?}", turns[0]);
    assert!(tilts[1] > 0.998, "after two steps: {}", tilts[1]);
    let held = turns.iter().filter(|t| largest(t) < 0.15).count();
    let turning = turns.iter().filter(|t| largest(t) > 0.3).count();
    assert!(held > 250, "{held} of 400 steps hold the wrist");
    assert!(turning > 10, "{turning} of 400 steps turn it");
    // Tilted (by more than about 5 degrees) for runs of steps, and upright for others.
    let tilted = tilts.iter().filter(|&&c| c < 0.999).count();
    let runs = tilts
        .windows(4)
        .filter(|w| w.iter().all(|&c| c < 0.999))
        .count();
    assert!(tilted > 40 && tilted < 300, "{tilted} of 400 steps tilted");
    assert!(runs > 20, "{runs} runs of four tilted steps");
}
