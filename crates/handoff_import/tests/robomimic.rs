//! `import_robomimic` on an HDF5 file written by h5py in robomimic's layout (see
//! `tests/fixtures/README.md` for its formulas).
#![cfg(feature = "robomimic")]
mod common;

use common::*;
use handoff_core::{ActionSpace, EpisodeKind, GRIPPER_CLOSE, GRIPPER_OPEN};
use handoff_import::robomimic::{import_robomimic, RobomimicImport};

fn opts() -> RobomimicImport {
    RobomimicImport {
        file: fixture("robomimic_tiny.hdf5"),
        camera: "robot0_eye_in_hand".into(),
        fps: 5,
        action_space: ActionSpace::Position,
        task: None,
        variant: "sim".into(),
        kind: EpisodeKind::Demo,
        flip: false,
        source_fps: None,
    }
}

/// The fixture's action of demo `d` at step `t` of `len`.
fn action(d: usize, t: usize, len: usize) -> [f64; 7] {
    let (d, tf) = (d as f64, t as f64);
    let g = if tf < len as f64 / 2.0 { -1.0 } else { 1.0 };
    [
        (0.3 * tf + d).sin(),
        (0.2 * tf).cos(),
        0.1 * d,
        0.01 * tf,
        -0.02 * tf,
        0.0,
        g,
    ]
    .map(|v: f64| v.clamp(-1.0, 1.0))
}

#[test]
fn demos_become_episodes_at_five_hz_with_mean_moves_and_flipped_gripper_sign() {
    let ds = import_robomimic(&opts(), &mut |_, _| {}).unwrap();
    // 20 Hz → 5 Hz: every fourth frame.
    assert_eq!(
        ds.episodes.iter().map(|e| e.len()).collect::<Vec<_>>(),
        vec![6, 5, 8]
    );
    assert_eq!(ds.info.task, "Lift");
    for (d, ep) in ds.episodes.iter().enumerate() {
        let len = [24, 17, 30][d];
        for (k, step) in ep.steps.iter().enumerate() {
            let span = 4 * k..(4 * k + 4).min(len);
            let a = step.action.unwrap();
            for c in 0..3 {
                let want =
                    span.clone().map(|t| action(d, t, len)[c]).sum::<f64>() / span.len() as f64;
                assert!(
                    (a.delta_position[c] as f64 - want).abs() < 1e-5,
                    "demo {d} step {k} axis {c}"
                );
            }
            // robosuite: -1 open, +1 close; handoff: +1 open, -1 close.
            let want = if action(d, 4 * k, len)[6] > 0.0 {
                GRIPPER_CLOSE
            } else {
                GRIPPER_OPEN
            };
            assert_eq!(a.gripper, want);
            let centre = step.observation.image.get(50, 50);
            let expect = [(8 * 4 * k % 256) as u8, (40 * d) as u8, 200];
            for c in 0..3 {
                assert!(
                    (centre[c] as i32 - expect[c] as i32).abs() <= 1,
                    "demo {d} step {k}: {centre:?} vs {expect:?}"
                );
            }
        }
    }
    let src = &ds.info.provenance.as_ref().unwrap().episodes[2];
    assert_eq!(src.key.as_deref(), Some("data/demo_2"));
    assert!((src.end_s - 1.5).abs() < 1e-9 && src.source_fps == 20.0);
}

#[test]
fn six_dof_keeps_the_rotation_and_flip_turns_images_upside_down() {
    let mut o = opts();
    o.action_space = ActionSpace::PositionRotation;
    o.flip = true;
    let ds = import_robomimic(&o, &mut |_, _| {}).unwrap();
    let a = ds.episodes[0].steps[1].action.unwrap();
    let want = (4..8).map(|t| -0.02 * t as f64).sum::<f64>() / 4.0;
    assert!((a.delta_rotation.unwrap()[1] as f64 - want).abs() < 1e-5);
    // The white marker at array row 0 moves to the bottom.
    let img = &ds.episodes[0].steps[0].observation.image;
    assert!(img.get(0, 99).iter().all(|&v| v > 200) && img.get(0, 0)[2] == 200);
}

#[test]
fn a_missing_camera_or_file_is_an_error_naming_file_and_key() {
    let mut o = opts();
    o.camera = "robot0_wrist".into();
    let err = import_robomimic(&o, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("robomimic_tiny.hdf5") && err.contains("data/demo_0/obs/robot0_wrist_image"),
        "{err}"
    );
    assert!(
        err.contains("agentview_image, robot0_eye_in_hand_image"),
        "lists what is there: {err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("fake.hdf5");
    std::fs::write(&fake, b"not hdf5").unwrap();
    o.file = fake.clone();
    let err = import_robomimic(&o, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("fake.hdf5"), "{err}");
}

#[test]
fn an_hdf5_without_the_data_group_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.hdf5");
    let file = hdf5::File::create(&path).unwrap();
    file.create_group("mask").unwrap();
    drop(file);
    let mut o = opts();
    o.file = path;
    let err = import_robomimic(&o, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("empty.hdf5") && err.contains("`data`"),
        "{err}"
    );
}
