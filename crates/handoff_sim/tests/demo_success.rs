//! Scripted demonstrators must solve every variant: a fast check with a few episodes, and the
//! full measurement (`cargo test -p handoff_sim --test demo_success -- --ignored --nocapture`),
//! which prints first-attempt success rates for 40 episodes per variant and embodiment.
use handoff_core::{Embodiment, Env};
use handoff_sim::{
    episode_seed, measurement_seed, record_demo, Catalog, DemoStyle, Demonstrator, SimEnv, StyleGap,
};

/// First-attempt success count and mean length of `episodes` demonstrations.
fn rate(
    catalog: &Catalog,
    task: &str,
    variant: &str,
    embodiment: Embodiment,
    episodes: u64,
    gap: StyleGap,
) -> (u64, f32) {
    let spec = catalog.task(task).unwrap();
    let mut env = SimEnv::new(spec, variant, embodiment).unwrap();
    let salt = spec
        .variant_names()
        .iter()
        .position(|v| *v == variant)
        .unwrap();
    let mut successes = 0;
    let mut steps = 0;
    for i in 0..episodes {
        let e = record_demo(&mut env, measurement_seed(salt, i), gap).unwrap();
        successes += u64::from(e.success == Some(true));
        steps += e.len();
    }
    (successes, steps as f32 / episodes as f32)
}

fn all_variants(catalog: &Catalog) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for task in catalog.names() {
        for variant in catalog.task(task).unwrap().variant_names() {
            out.push((task.to_string(), variant.to_string()));
        }
    }
    out
}

#[test]
fn demonstrators_solve_every_variant() {
    let catalog = Catalog::builtin().unwrap();
    // Subtasks (`cube_stacking.grasp`) are the same scenes with a shorter criterion: the whole
    // tasks cover them here; the full measurement below includes them.
    let whole = all_variants(&catalog)
        .into_iter()
        .filter(|(task, _)| !task.contains(handoff_sim::SUBTASK_SEPARATOR));
    for (task, variant) in whole {
        for embodiment in [Embodiment::Robot, Embodiment::Human] {
            let (ok, _) = rate(&catalog, &task, &variant, embodiment, 3, StyleGap::FULL);
            assert!(ok >= 2, "{task}/{variant}/{embodiment:?}: {ok}/3 successes");
        }
        for gap in [0.0, 0.5] {
            let gap = StyleGap::new(gap).unwrap();
            let (ok, _) = rate(&catalog, &task, &variant, Embodiment::Human, 3, gap);
            assert!(
                ok >= 2,
                "{task}/{variant}/human at {gap:?}: {ok}/3 successes"
            );
        }
    }
}

/// At a style gap of 0 the person acts exactly as the robot expert, state for state.
#[test]
fn a_person_without_a_style_gap_acts_like_the_expert() {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task("cube_grasping").unwrap();
    let mut env = SimEnv::new(task, "rainbow_floral", Embodiment::Robot).unwrap();
    env.reset(7).unwrap();
    let mut expert = Demonstrator::new(DemoStyle::Robot, &task.success, 7);
    let mut person = Demonstrator::new(DemoStyle::Human(StyleGap::NONE), &task.success, 7);
    let mut full = Demonstrator::new(DemoStyle::Human(StyleGap::FULL), &task.success, 7);
    let mut differs = false;
    for _ in 0..task.horizon {
        let state = env.state();
        let action = expert.act(&state);
        assert_eq!(person.act(&state), action);
        differs |= full.act(&state) != action;
        if env.step(&action).unwrap().success {
            break;
        }
    }
    assert!(
        differs,
        "the full human style never differed from the expert's"
    );
}

/// Control steps from a demonstrator's first close to its first step up with the gripper
/// closed, in its own body (`None` if it never lifts).
fn hold_steps(embodiment: Embodiment, style: DemoStyle, seed: u64) -> Option<usize> {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task("cube_grasping").unwrap();
    let mut env = SimEnv::new(task, "white", embodiment).unwrap();
    env.reset(seed).unwrap();
    let mut demonstrator = Demonstrator::new(style, &task.success, seed);
    let mut closed_at = None;
    for step in 0..task.horizon {
        let action = demonstrator.act(&env.state());
        if action.closes() {
            let first = *closed_at.get_or_insert(step);
            if action.delta_position[2] > 0.0 {
                return Some(step - first);
            }
        }
        env.step(&action).unwrap();
    }
    None
}

/// The person holds a pinch about as long as the robot's slower fingers make the expert wait
/// (four steps against four or five): a policy trained on both must not learn to lift before
/// the gripper has closed.
#[test]
fn the_person_holds_a_pinch_about_as_long_as_the_gripper_needs() {
    for seed in 0..6 {
        let robot = hold_steps(Embodiment::Robot, DemoStyle::Robot, seed).unwrap();
        let person = hold_steps(Embodiment::Human, DemoStyle::Human(StyleGap::FULL), seed).unwrap();
        assert!(
            robot >= 3,
            "seed {seed}: the expert lifted {robot} steps after closing"
        );
        assert!(
            person + 1 >= robot,
            "seed {seed}: the person lifted {person} steps after closing, the expert {robot}"
        );
    }
}

#[test]
fn a_style_gap_lies_within_zero_and_one() {
    assert_eq!(StyleGap::new(0.25).map(StyleGap::value), Some(0.25));
    for bad in [-0.1, 1.5, f32::NAN, f32::INFINITY] {
        assert!(StyleGap::new(bad).is_none(), "{bad} accepted");
    }
}

#[test]
#[ignore]
fn demonstrator_success_rates() {
    let catalog = Catalog::builtin().unwrap();
    let jobs = all_variants(&catalog);
    let rows: Vec<String> = std::thread::scope(|s| {
        let handles: Vec<_> = [Embodiment::Robot, Embodiment::Human]
            .into_iter()
            .map(|embodiment| {
                let (catalog, jobs) = (&catalog, &jobs);
                s.spawn(move || {
                    jobs.iter()
                        .map(|(task, variant)| {
                            let (ok, len) = rate(catalog, task, variant, embodiment, 40, StyleGap::FULL);
                            let mark = if ok >= 38 { "" } else { "  < 95 %" };
                            format!("{task:<14} {variant:<17} {embodiment:<6?} {ok:>2}/40 = {:>5.1} %  mean length {len:.1} steps{mark}", ok as f32 * 2.5)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    for row in &rows {
        println!("{row}");
    }
    let below: Vec<&String> = rows.iter().filter(|r| r.ends_with("< 95 %")).collect();
    assert!(
        below.is_empty(),
        "below 95 % first-attempt success: {below:#?}"
    );
}

/// A 6-DoF task whose wrist starts turned: both demonstrators turn it back upright while they
/// approach, and still grasp.
#[test]
fn six_dof_demonstrators_turn_the_wrist_upright_and_grasp() {
    let text = include_str!("../../../configs/tasks/cube_grasping.toml")
        .replacen(
            "action_space = \"position\"",
            "action_space = \"position_rotation\"",
            1,
        )
        .replacen(
            "[start]",
            "[start_rotation]\nroll_deg = [-10.0, 10.0]\npitch_deg = [10.0, 25.0]\nyaw_deg = [-30.0, 30.0]\n\n[start]",
            1,
        );
    let task =
        handoff_sim::TaskSpec::from_toml_str(&text, std::path::Path::new("six_dof.toml")).unwrap();
    for embodiment in [Embodiment::Robot, Embodiment::Human] {
        let mut env = SimEnv::new(&task, "white", embodiment).unwrap();
        let mut ok = 0;
        for i in 0..10 {
            env.reset(episode_seed(77, i)).unwrap();
            let turned = env.state().wrist_rotation.unwrap();
            assert!(turned[3] < 0.999, "the wrist starts turned: {turned:?}");
            let e = record_demo(&mut env, episode_seed(77, i), StyleGap::FULL).unwrap();
            ok += u32::from(e.success == Some(true));
            let action = |s: &handoff_core::Step| s.action.or(s.true_action).unwrap();
            assert!(e.steps.iter().all(|s| action(s).delta_rotation.is_some()));
            let w = env.state().wrist_rotation.unwrap()[3].abs();
            assert!(w > 0.99, "{embodiment:?}: still turned at the end ({w})");
        }
        assert!(ok >= 9, "{embodiment:?}: {ok}/10");
    }
    // Play turns the wrist too (the inverse model sees rotations to label).
    let mut env = SimEnv::new(&task, "white", Embodiment::Robot).unwrap();
    let play = handoff_sim::record_play(&mut env, 80, 5).unwrap();
    let turns: Vec<[f32; 3]> = play
        .steps
        .iter()
        .map(|s| s.action.unwrap().delta_rotation.unwrap())
        .collect();
    assert!(
        turns.iter().any(|t| t.iter().any(|v| v.abs() > 0.3)),
        "{turns:?}"
    );
}
