//! Tasks are data: a task defined only in a temporary TOML file (never compiled in) is
//! collected, trained on and evaluated through the shipped binary, named by its path, at the
//! control rate the file sets.
mod common;

use common::{handoff, ok, refused, repo, s};
use std::path::PathBuf;

/// A lift task of a yellow block on an off-centre plate at 4 Hz (every builtin task runs at 5):
/// nothing like it is built in.
const TASK: &str = r#"
name = "yellow_block_lift"
instruction = "Grasp the yellow block and lift it."
action_space = "position"
horizon = 40
control_hz = 4

[success]
kind = "lift"
object = "yellow_block"
min_lift_m = 0.05

[start]
x_m = [-0.04, 0.04]
y_m = [-0.04, 0.04]
z_m = [0.20, 0.24]

[[variants]]
name = "teal_plate"
background = { kind = "plate", table_color = [0.85, 0.85, 0.9], color = [0.1, 0.55, 0.55], radius_m = 0.24, thickness_m = 0.01, center_m = [0.03, -0.02] }
objects = [
  { name = "yellow_block", shape = "box", size_m = [0.045, 0.045, 0.045], color = [0.9, 0.8, 0.1], placement = { x_m = [-0.1, 0.1], y_m = [-0.1, 0.1] }, yaw_deg = [-30.0, 30.0] },
]
"#;

fn toy_bc() -> PathBuf {
    repo("handoff_experiment/tests/toy_bc.toml")
}

#[test]
fn a_task_file_is_collected_trained_on_and_evaluated_without_a_rebuild() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name);
    std::fs::write(d("yellow.toml"), TASK).unwrap();
    let out = ok(&[
        "collect",
        "--task",
        s(&d("yellow.toml")),
        "--episodes",
        "2",
        "--out",
        s(&d("demos")),
    ]);
    assert!(out.contains("teal_plate"), "{out}");
    let demos = handoff_core::Dataset::read(&d("demos")).unwrap();
    assert_eq!(demos.episodes.len(), 2);
    assert_eq!(demos.info.fps, 4, "the dataset records the task's rate");
    assert!(demos
        .episodes
        .iter()
        .all(|e| e.task == "yellow_block_lift" && e.variant == "teal_plate"));
    ok(&[
        "train-bc",
        "--config",
        s(&toy_bc()),
        "--data",
        s(&d("demos")),
        "--out",
        s(&d("bc")),
    ]);
    let out = ok(&[
        "eval",
        "--policy",
        s(&d("bc")),
        "--task",
        s(&d("yellow.toml")),
        "--trials",
        "2",
        "--out",
        s(&d("eval")),
    ]);
    assert!(out.contains("teal_plate"), "{out}");
    let rollouts = std::fs::read_to_string(d("eval/rollouts.json")).unwrap();
    assert!(rollouts.contains("yellow_block_lift"), "{rollouts}");
    // The same task at another rate: evaluated, with a warning naming both rates.
    std::fs::write(
        d("yellow5.toml"),
        TASK.replace("control_hz = 4", "control_hz = 5"),
    )
    .unwrap();
    let out = handoff(&[
        "eval",
        "--policy",
        s(&d("bc")),
        "--task",
        s(&d("yellow5.toml")),
        "--trials",
        "1",
        "--out",
        s(&d("eval5")),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.contains("trained on 4 Hz data") && stderr.contains("5 Hz"),
        "{stderr}"
    );
    // A rate that is no whole number of physics steps is refused, naming the field.
    std::fs::write(
        d("yellow3.toml"),
        TASK.replace("control_hz = 4", "control_hz = 3"),
    )
    .unwrap();
    refused(
        &[
            "collect",
            "--task",
            s(&d("yellow3.toml")),
            "--episodes",
            "1",
            "--out",
            s(&d("x")),
        ],
        "control_hz",
    );
    // A name that is neither builtin nor a file is refused, naming the known tasks.
    let out = handoff(&["eval", "--policy", s(&d("bc")), "--task", "juggling"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("cube_grasping"),
        "{stderr}"
    );
}

/// Human demos that begin after the grasp: `collect` cuts them and records it in
/// `meta/info.json`, which is checked when the dataset is read again.
#[test]
fn demos_after_a_subtask_are_recorded_and_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("stack");
    let args = [
        "collect",
        "--task",
        "cube_stacking",
        "--embodiment",
        "human",
        "--episodes",
        "2",
        "--after-subtask",
        "grasp",
        "--after-fraction",
        "0.5",
        "--out",
        s(&out),
    ];
    ok(&args);
    let info_path = out.join("meta/info.json");
    let info = std::fs::read_to_string(&info_path).unwrap();
    assert!(
        info.contains("\"after_subtask\"") && info.contains("\"subtask\": \"grasp\""),
        "{info}"
    );
    std::fs::write(
        &info_path,
        info.replace("\"fraction\": 0.5", "\"fraction\": 2.0"),
    )
    .unwrap();
    refused(
        &["show", s(&out), "--out", s(&tmp.path().join("show"))],
        "handoff.after_subtask",
    );
    let other = tmp.path().join("other");
    let mut bad = args.to_vec();
    bad[8] = "stack";
    bad[12] = s(&other);
    refused(&bad, "after_subtask");
    assert!(!other.exists(), "nothing written for a refused request");
}
