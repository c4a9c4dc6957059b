//! Golden renders of fixed scenes, compared with a tolerance.
//!
//! Regenerate after an intended change to the renderer or the scenes with
//! `HANDOFF_UPDATE_GOLDEN=1 cargo test -p handoff_sim --test golden` and commit the PNGs.
use handoff_core::{Action, ActionSpace, Embodiment, Env, Frame};
use handoff_sim::{Catalog, SimEnv};
use std::path::PathBuf;

/// The frame after `reset(seed)` and three fixed actions (down and towards +x, then close).
fn scene(task: &str, variant: &str, embodiment: Embodiment, seed: u64) -> Frame {
    let catalog = Catalog::builtin().unwrap();
    let task = catalog.task(task).unwrap();
    let mut env = SimEnv::new(task, variant, embodiment).unwrap();
    env.reset(seed).unwrap();
    let mut frame = None;
    for gripper in [1.0, 1.0, -1.0] {
        let action = Action {
            // 6-DoF tasks also tip the camera down a little each step.
            delta_rotation: (task.action_space == ActionSpace::PositionRotation)
                .then_some([0.0, 0.3, 0.0]),
            ..Action::position([0.3, -0.2, -0.6], gripper)
        };
        frame = Some(env.step(&action).unwrap().observation.image);
    }
    frame.unwrap()
}

fn check(name: &str, frame: &Frame) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name);
    if std::env::var_os("HANDOFF_UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, frame.to_png().unwrap()).unwrap();
        return;
    }
    let bytes = std::fs::read(&path).unwrap_or_else(|e| {
        panic!("{}: {e}; create it with HANDOFF_UPDATE_GOLDEN=1 cargo test -p handoff_sim --test golden", path.display())
    });
    let golden = Frame::from_png(&bytes).unwrap();
    assert_eq!(
        (golden.width(), golden.height()),
        (frame.width(), frame.height())
    );
    let diffs: Vec<u8> = golden
        .pixels()
        .iter()
        .zip(frame.pixels())
        .map(|(a, b)| a.abs_diff(*b))
        .collect();
    let mean = diffs.iter().map(|d| *d as f64).sum::<f64>() / diffs.len() as f64;
    let large = diffs.iter().filter(|d| **d > 40).count();
    assert!(
        mean < 1.5 && large < diffs.len() / 200,
        "{name}: mean abs diff {mean:.2}, {large} channels off by > 40"
    );
}

#[test]
fn golden_robot_rainbow_floral() {
    check(
        "cube_grasping_rainbow_floral_robot.png",
        &scene("cube_grasping", "rainbow_floral", Embodiment::Robot, 7),
    );
}

#[test]
fn golden_human_blue_plate() {
    check(
        "cube_grasping_blue_plate_human.png",
        &scene("cube_grasping", "blue_plate", Embodiment::Human, 7),
    );
}

#[test]
fn golden_robot_reaching_distractors() {
    check(
        "reaching_both_distractors_robot.png",
        &scene("reaching", "both_distractors", Embodiment::Robot, 3),
    );
}

#[test]
fn golden_robot_plate_clearing_sponge() {
    check(
        "plate_clearing_green_sponge_robot.png",
        &scene("plate_clearing", "green_sponge", Embodiment::Robot, 5),
    );
}

#[test]
fn golden_human_plate_clearing_towel() {
    check(
        "plate_clearing_blue_towel_human.png",
        &scene("plate_clearing", "blue_towel", Embodiment::Human, 5),
    );
}

#[test]
fn golden_robot_cube_stacking() {
    check(
        "cube_stacking_blue_floral_robot.png",
        &scene("cube_stacking", "blue_floral", Embodiment::Robot, 0),
    );
}

#[test]
fn golden_human_cube_pick_and_place() {
    check(
        "cube_pick_and_place_white_human.png",
        &scene("cube_pick_and_place", "white", Embodiment::Human, 3),
    );
}

#[test]
fn golden_robot_toy_packing() {
    check(
        "toy_packing_black_suit_vampire_robot.png",
        &scene("toy_packing", "black_suit_vampire", Embodiment::Robot, 1),
    );
}
