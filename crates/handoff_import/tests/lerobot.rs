//! `import_lerobot` on a LeRobot v3.0 dataset written by LeRobot 0.4.4 itself (AV1 video
//! features, two cameras, 30 fps; see `tests/fixtures/README.md` for its formulas), and the
//! round trip `export_lerobot` → `import_lerobot`.
mod common;

use common::*;
use handoff_core::{Action, ActionSpace, Dataset, Embodiment, GRIPPER_CLOSE, GRIPPER_OPEN};
use handoff_import::ffmpeg::Codec;
use handoff_import::lerobot::import_lerobot;
use handoff_import::Mapping;
use std::path::{Path, PathBuf};

const DELTA: &str = r#"
camera = "observation.images.wrist"
task = "cube_grasping"
variant = "lab"
fps = 5

[action]
form = "delta"
position = [0, 1, 2]
max_step_m = 0.1

[gripper]
index = 6
range = [0.0, 1.0]
close_below = 0.5
"#;

fn mapping(dir: &Path, text: &str) -> (Mapping, PathBuf) {
    let path = dir.join("mapping.toml");
    std::fs::write(&path, text).unwrap();
    (Mapping::read(&path).unwrap(), path)
}

fn import(root: &Path, dir: &Path, text: &str) -> handoff_import::Result<Dataset> {
    let path = dir.join("mapping.toml");
    std::fs::write(&path, text).unwrap();
    let m = Mapping::read(&path)?;
    import_lerobot(root, &m, &path, &mut |_, _| {}).map(|(ds, _)| ds)
}

/// The fixture's action: `[0.01 i, -0.02 i, 0.005 e, 0, 0, 0.001 i, open if i < 10]`.
fn source_action(i: usize, e: usize) -> [f64; 3] {
    [0.01 * i as f64, -0.02 * i as f64, 0.005 * e as f64]
}

#[test]
fn a_lerobot_video_dataset_becomes_a_robot_dataset_at_five_hz() {
    converts_the_fixture("lerobot_v3_video", 20.0 / 30.0);
}

/// The same content written by LeRobot 0.3.3 in the v2.1 layout (one file per episode).
#[test]
fn a_lerobot_v21_video_dataset_converts_the_same() {
    converts_the_fixture("lerobot_v21_video", 0.0);
}

/// Checks the conversion of a fixture; `episode_1_start_s` is where episode 1 starts in its
/// video file (v3.0 concatenates episodes, v2.1 gives each its own file).
fn converts_the_fixture(name: &str, episode_1_start_s: f64) {
    let dir = tempfile::tempdir().unwrap();
    let root = fixture(name);
    let (m, path) = mapping(dir.path(), DELTA);
    let (ds, stats) = import_lerobot(&root, &m, &path, &mut |_, _| {}).unwrap();
    assert_eq!(stats.source_frames, 20 + 31 + 15);
    // 30 fps → 5 Hz: frames 0, 6, 12, ... of each episode.
    assert_eq!(
        ds.episodes.iter().map(|e| e.len()).collect::<Vec<_>>(),
        vec![4, 6, 3]
    );
    assert_eq!((ds.info.embodiment, ds.info.fps), (Embodiment::Robot, 5));
    for (e, ep) in ds.episodes.iter().enumerate() {
        let n = [20, 31, 15][e];
        for (k, step) in ep.steps.iter().enumerate() {
            let span = 6 * k..(6 * k + 6).min(n);
            let want: Vec<f64> = (0..3)
                .map(|c| span.clone().map(|i| source_action(i, e)[c]).sum::<f64>() / 0.1)
                .collect();
            let a = step.action.unwrap();
            for c in 0..3 {
                assert!(
                    (a.delta_position[c] as f64 - want[c].clamp(-1.0, 1.0)).abs() < 1e-4,
                    "ep {e} step {k} axis {c}: {a:?} vs {want:?}"
                );
            }
            let gripper = if 6 * k < 10 {
                GRIPPER_OPEN
            } else {
                GRIPPER_CLOSE
            };
            assert_eq!(a.gripper, gripper, "ep {e} step {k}");
            // Wrist colour (v, v, 40 + 80 e), v = min(20 + 7 i, 235), through AV1: within 6.
            let v = (20 + 7 * 6 * k).min(235) as f64;
            let img = &step.observation.image;
            assert!(
                (mean(img, 0) - v).abs() < 6.0 && (mean(img, 2) - (40 + 80 * e) as f64).abs() < 6.0,
                "ep {e} step {k}: {} vs {v}",
                mean(img, 0)
            );
        }
        // Robot grasp state: the previous commanded gripper.
        assert_eq!(ep.steps[0].observation.grasp_state, GRIPPER_OPEN);
    }
    assert_eq!(ds.episodes[1].task, "cube_grasping");
    let src = &ds.info.provenance.as_ref().unwrap().episodes[1];
    assert!((src.start_s - episode_1_start_s).abs() < 1e-6, "{src:?}");
    assert!(
        (src.end_s - src.start_s - 31.0 / 30.0).abs() < 1e-6,
        "{src:?}"
    );
    // And it writes as an ordinary handoff dataset.
    ds.write(
        &dir.path().join("robot"),
        handoff_core::WriteMode::CreateNew,
    )
    .unwrap();
}

#[test]
fn absolute_poses_give_the_same_moves_as_the_deltas_they_sum() {
    let dir = tempfile::tempdir().unwrap();
    let root = fixture("lerobot_v3_video");
    let delta = import(&root, dir.path(), DELTA).unwrap();
    let absolute = DELTA.replace(
        "[action]\nform = \"delta\"",
        "[action]\nkey = \"observation.state\"\nform = \"absolute\"",
    );
    let pose = import(&root, dir.path(), &absolute).unwrap();
    for (a, b) in delta.episodes.iter().zip(&pose.episodes) {
        // All but the last step (whose next pose is the episode's last frame, one move short).
        for k in 0..a.len() - 1 {
            let (x, y) = (a.steps[k].action.unwrap(), b.steps[k].action.unwrap());
            for c in 0..3 {
                assert!(
                    (x.delta_position[c] - y.delta_position[c]).abs() < 1e-4,
                    "{x:?} vs {y:?}"
                );
            }
        }
    }
}

#[test]
fn six_dof_reads_rotations_and_the_front_camera_can_be_chosen() {
    let dir = tempfile::tempdir().unwrap();
    let text = DELTA
        .replace(
            "camera = \"observation.images.wrist\"",
            "camera = \"observation.images.front\"\naction_space = \"position_rotation\"",
        )
        .replace(
            "position = [0, 1, 2]",
            "position = [0, 1, 2]\nrotation = [3, 4, 5]\nmax_step_rad = 0.1",
        );
    let ds = import(&fixture("lerobot_v3_video"), dir.path(), &text).unwrap();
    assert_eq!(ds.info.action_space, ActionSpace::PositionRotation);
    let a: Action = ds.episodes[0].steps[1].action.unwrap();
    // yaw = 0.001 i summed over i = 6..12 (0.051 rad), over 0.1 rad; no roll or pitch.
    let r = a.delta_rotation.unwrap();
    assert!(
        (r[2] - 0.51).abs() < 1e-4 && r[0] == 0.0 && r[1] == 0.0,
        "{r:?}"
    );
    // The front camera (128 × 96): its white top rows survive the centre crop, its black left
    // columns (0–15) fall outside it.
    let img = &ds.episodes[0].steps[0].observation.image;
    assert!(
        img.get(50, 3).iter().all(|&v| v > 200),
        "top rows white: {:?}",
        img.get(50, 3)
    );
    assert!(
        img.get(1, 60)[0] > 150,
        "left columns cropped: {:?}",
        img.get(1, 60)
    );
}

fn refused(text: &str, expected: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let err = import(&fixture("lerobot_v3_video"), dir.path(), text)
        .unwrap_err()
        .to_string();
    for e in expected {
        assert!(err.contains(e), "expected `{e}` in: {err}");
    }
}

#[test]
fn a_mapping_naming_a_missing_key_lists_what_is_there() {
    refused(
        &DELTA.replace("observation.images.wrist", "observation.images.wrist2"),
        &[
            "mapping.toml",
            "`camera`",
            "observation.images.front, observation.images.wrist",
        ],
    );
    refused(
        &DELTA.replace("index = 6", "index = 9"),
        &["`gripper.key`", "too narrow for component 9"],
    );
    refused(
        &DELTA.replace("form = \"delta\"", "form = \"delta\"\nkey = \"velocity\""),
        &["no feature `velocity`"],
    );
}

#[test]
fn a_gripper_value_outside_the_mapping_range_names_episode_and_frame() {
    refused(
        &DELTA.replace("range = [0.0, 1.0]", "range = [0.0, 0.9]"),
        &[
            "episode 0, frame 0",
            "`action[6]`",
            "outside the mapping's range [0, 0.9]",
        ],
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let p = entry.unwrap().path();
        let target = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &target);
        } else {
            std::fs::copy(&p, &target).unwrap();
        }
    }
}

#[test]
fn truncated_data_and_video_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    copy_dir(&fixture("lerobot_v3_video"), &root);
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let err = import(&root, dir.path(), DELTA).unwrap_err().to_string();
    assert!(
        err.contains("file-000.parquet") && err.contains("truncated or corrupt"),
        "{err}"
    );
    std::fs::write(&data, &bytes).unwrap();
    let video = root.join("videos/observation.images.wrist/chunk-000/file-000.mp4");
    std::fs::write(&video, b"").unwrap();
    let err = import(&root, dir.path(), DELTA).unwrap_err().to_string();
    assert!(
        err.contains("observation.images.wrist/chunk-000/file-000.mp4"),
        "{err}"
    );
    let info = root.join("meta/info.json");
    let text = std::fs::read_to_string(&info)
        .unwrap()
        .replace("\"v3.0\"", "\"v1.6\"");
    std::fs::write(&info, text).unwrap();
    let err = import(&root, dir.path(), DELTA).unwrap_err().to_string();
    assert!(
        err.contains("codebase_version") && err.contains("v1.6"),
        "{err}"
    );
}

#[test]
fn export_then_import_keeps_frames_timestamps_and_actions() {
    let dir = tempfile::tempdir().unwrap();
    let source = import(&fixture("lerobot_v3_video"), dir.path(), DELTA).unwrap();
    let handoff = dir.path().join("handoff_ds");
    source
        .write(&handoff, handoff_core::WriteMode::CreateNew)
        .unwrap();
    let ds = Dataset::read(&handoff).unwrap();
    for codec in [Codec::Av1, Codec::H264] {
        let out = dir.path().join(format!("exported_{}", codec.name()));
        handoff_import::export::export_lerobot(
            &ds,
            &handoff,
            &out,
            codec,
            handoff_core::WriteMode::CreateNew,
        )
        .unwrap();
        // handoff's reader points at the importer instead of misreading the video dataset.
        let err = Dataset::read(&out).unwrap_err().to_string();
        assert!(err.contains("handoff import lerobot"), "{err}");
        // Back through the importer with an identity mapping (actions already in handoff units).
        let identity = "camera = \"observation.images.wrist\"\nfps = 5\n[action]\nform = \"delta\"\nposition = [0, 1, 2]\nmax_step_m = 1.0\n[gripper]\nindex = 3\nrange = [-1.0, 1.0]\nclose_below = 0.0\n";
        let back = import(&out, dir.path(), identity).unwrap();
        assert_eq!(back.episodes.len(), ds.episodes.len());
        for (a, b) in ds.episodes.iter().zip(&back.episodes) {
            assert_eq!(a.len(), b.len(), "frame counts survive");
            for (s, t) in a.steps.iter().zip(&b.steps) {
                assert_eq!(s.action, t.action, "actions survive exactly");
                let d = (mean(&s.observation.image, 0) - mean(&t.observation.image, 0)).abs();
                assert!(d < 4.0, "{} frame drifted by {d}", codec.name());
            }
        }
        let src = &back.info.provenance.as_ref().unwrap().episodes;
        let mut t = 0.0;
        for (ep, s) in ds.episodes.iter().zip(src) {
            assert!(
                (s.start_s - t).abs() < 0.5 / 5.0,
                "timestamps within half a frame"
            );
            t += ep.len() as f64 / 5.0;
        }
    }
}
