use super::test_data::tiny;
use super::*;
use crate::error::CoreError;
use std::path::Path;

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn round_trip_robot_and_human() {
    let dir = tempfile::tempdir().unwrap();
    for (name, actions, truths) in [
        ("robot", true, false),
        ("human", false, true),
        ("labeled", true, true),
    ] {
        let ds = tiny(3, 4, actions, truths);
        let root = dir.path().join(name);
        ds.write(&root, WriteMode::CreateNew).unwrap();
        let back = Dataset::read(&root).unwrap();
        assert_eq!(back, ds, "{name}");
    }
    let info = std::fs::read_to_string(dir.path().join("human/meta/info.json")).unwrap();
    assert!(
        !info.contains("\"action\""),
        "human video must have no action feature"
    );
    assert!(info.contains(TRUE_ACTION_KEY));
}

#[test]
fn same_dataset_gives_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let ds = tiny(2, 3, true, false);
    ds.write(&dir.path().join("a"), WriteMode::CreateNew)
        .unwrap();
    ds.write(&dir.path().join("b"), WriteMode::CreateNew)
        .unwrap();
    for f in [
        "data/chunk-000/file-000.parquet",
        "meta/info.json",
        "meta/stats.json",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/tasks.parquet",
        crate::output::MARKER_FILE,
    ] {
        assert_eq!(
            std::fs::read(dir.path().join("a").join(f)).unwrap(),
            std::fs::read(dir.path().join("b").join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn refuses_to_overwrite_unless_asked() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    let err = tiny(2, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap_err();
    assert!(matches!(err, CoreError::Exists { .. }), "{err}");
    assert_eq!(Dataset::read(&root).unwrap().episodes.len(), 1);
    tiny(2, 2, true, false)
        .write(&root, WriteMode::Overwrite)
        .unwrap();
    assert_eq!(Dataset::read(&root).unwrap().episodes.len(), 2);
}

#[test]
fn failed_write_keeps_existing_data() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    let mut bad = tiny(2, 2, true, false);
    bad.episodes[1].steps[1]
        .action
        .as_mut()
        .unwrap()
        .delta_position[0] = f32::NAN;
    let err = bad
        .write(&root, WriteMode::Overwrite)
        .unwrap_err()
        .to_string();
    assert!(err.contains("episode 1") && err.contains("action"), "{err}");
    assert_eq!(Dataset::read(&root).unwrap().episodes.len(), 1);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "temporary folder left behind");
}

#[test]
fn missing_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    std::fs::remove_file(root.join("meta/tasks.parquet")).unwrap();
    let err = Dataset::read(&root).unwrap_err();
    assert!(matches!(err, CoreError::MissingFile { .. }), "{err}");
    assert!(err.to_string().contains("tasks.parquet"), "{err}");
    assert!(Dataset::read(&dir.path().join("nope"))
        .unwrap_err()
        .to_string()
        .contains("nope"));
}

#[test]
fn wrong_image_size_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut ds = tiny(1, 2, true, false);
    ds.info.camera.width = 100;
    ds.episodes[0].steps[1].observation.image = crate::Frame::black(80, 80);
    super::write::write_into(&ds, &root).unwrap();
    let err = Dataset::read(&root).unwrap_err().to_string();
    assert!(
        err.contains(IMAGE_KEY)
            && err.contains("80x80")
            && err.contains("frame 1")
            && err.contains("file-000.parquet"),
        "{err}"
    );
}

#[test]
fn non_finite_action_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut ds = tiny(2, 3, true, false);
    ds.episodes[1].steps[2].action.as_mut().unwrap().gripper = f32::INFINITY;
    super::write::write_into(&ds, &root).unwrap();
    let err = Dataset::read(&root).unwrap_err().to_string();
    assert!(
        err.contains("episode 1, frame 2")
            && err.contains("`action`")
            && err.contains("non-finite"),
        "{err}"
    );
}

#[test]
fn truncated_parquet_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(2, 3, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let err = Dataset::read(&root).unwrap_err();
    assert!(matches!(err, CoreError::Parquet { .. }), "{err}");
    assert!(err.to_string().contains("file-000.parquet"), "{err}");
}

#[test]
fn counts_that_disagree_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(2, 3, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    let info = root.join("meta/info.json");
    edit_json(&info, |v| v["total_frames"] = 7.into());
    let err = Dataset::read(&root).unwrap_err().to_string();
    assert!(err.contains("total_frames") && err.contains("7"), "{err}");
    edit_json(&info, |v| {
        v["total_frames"] = 6.into();
        v["total_episodes"] = 3.into();
    });
    assert!(Dataset::read(&root)
        .unwrap_err()
        .to_string()
        .contains("total_episodes"));
}

#[test]
fn wrong_feature_shape_and_version_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    let info = root.join("meta/info.json");
    edit_json(&info, |v| {
        v["features"]["action"]["shape"] = serde_json::json!([7])
    });
    assert!(Dataset::read(&root)
        .unwrap_err()
        .to_string()
        .contains("features.action"));
    edit_json(&info, |v| {
        v["features"]["action"]["shape"] = serde_json::json!([4]);
        v["codebase_version"] = "v2.1".into();
    });
    assert!(Dataset::read(&root)
        .unwrap_err()
        .to_string()
        .contains("codebase_version"));
}

/// Writes small datasets for `scripts/check_lerobot.py`:
/// `HANDOFF_LEROBOT_DIR=/tmp/lr cargo test -p handoff_core write_for_lerobot -- --ignored`.
#[test]
#[ignore]
fn write_for_lerobot() {
    let dir = std::path::PathBuf::from(std::env::var("HANDOFF_LEROBOT_DIR").unwrap());
    tiny(3, 5, true, false)
        .write(&dir.join("robot"), WriteMode::Overwrite)
        .unwrap();
    tiny(2, 4, false, true)
        .write(&dir.join("human"), WriteMode::Overwrite)
        .unwrap();
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                todo.push(path);
            } else {
                out.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    out
}

#[test]
fn a_dataset_carries_the_dataset_marker() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    assert_eq!(
        crate::output::OutputKind::of(&root).unwrap(),
        Some(crate::output::OutputKind::Dataset)
    );
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["ds"], "no lock or temporary left beside it");
}

#[test]
fn two_writers_into_one_new_folder_one_wins_and_its_dataset_stays_whole() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let (one, two) = (tiny(1, 3, true, false), tiny(2, 2, true, false));
    let barrier = std::sync::Barrier::new(2);
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = [&one, &two]
            .map(|ds| {
                let (root, barrier) = (&root, &barrier);
                s.spawn(move || {
                    barrier.wait();
                    ds.write(root, WriteMode::CreateNew)
                })
            })
            .into_iter()
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let winners: Vec<usize> = (0..2).filter(|&i| results[i].is_ok()).collect();
    assert_eq!(winners.len(), 1, "{results:?}");
    let loser = results[1 - winners[0]].as_ref().unwrap_err();
    assert!(
        matches!(
            loser,
            CoreError::BeingWritten { .. } | CoreError::Exists { .. }
        ),
        "{loser}"
    );
    let expected = [&one, &two][winners[0]];
    assert_eq!(&Dataset::read(&root).unwrap(), expected);
}

#[test]
fn overwrite_refuses_a_folder_handoff_did_not_write_and_leaves_it_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("mine");
    std::fs::create_dir(&root).unwrap();
    std::fs::write(root.join("notes.txt"), "do not lose me").unwrap();
    let before = snapshot(dir.path());
    let err = tiny(1, 2, true, false)
        .write(&root, WriteMode::Overwrite)
        .unwrap_err();
    assert!(matches!(err, CoreError::NotOutput { .. }), "{err}");
    assert_eq!(snapshot(dir.path()), before);
}

#[test]
fn overwrite_replaces_a_dataset_written_before_marker_files() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    std::fs::remove_file(root.join(crate::output::MARKER_FILE)).unwrap();
    tiny(2, 2, true, false)
        .write(&root, WriteMode::Overwrite)
        .unwrap();
    assert_eq!(Dataset::read(&root).unwrap().episodes.len(), 2);
    // Without the `handoff` key it is someone else's LeRobot dataset.
    std::fs::remove_file(root.join(crate::output::MARKER_FILE)).unwrap();
    edit_json(&root.join("meta/info.json"), |v| {
        v.as_object_mut().unwrap().remove("handoff");
    });
    let err = tiny(1, 2, true, false)
        .write(&root, WriteMode::Overwrite)
        .unwrap_err();
    assert!(matches!(err, CoreError::NotOutput { .. }), "{err}");
}

#[test]
fn a_write_never_replaces_one_of_its_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let ds = tiny(1, 2, true, false);
    ds.write(&root, WriteMode::CreateNew).unwrap();
    let before = snapshot(dir.path());
    for input in [root.clone(), root.join("meta"), dir.path().to_path_buf()] {
        let err = ds
            .write_with_inputs(&root, WriteMode::Overwrite, &[&input])
            .unwrap_err();
        assert!(matches!(err, CoreError::OutputIsInput { .. }), "{err}");
    }
    assert_eq!(snapshot(dir.path()), before);
}

#[test]
fn temporaries_of_killed_writers_are_cleaned_and_an_orphaned_old_copy_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let tmp = dir.path().join(".ds.tmp-4000000000");
    std::fs::create_dir_all(tmp.join("data")).unwrap();
    tiny(1, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    assert!(!tmp.exists(), "stale temporary removed");
    // A writer killed between moving `ds` aside and moving the new one in.
    let old = dir.path().join(".ds.old-4000000000");
    std::fs::rename(&root, &old).unwrap();
    let before = snapshot(dir.path());
    let err = tiny(2, 2, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap_err();
    assert!(matches!(err, CoreError::Orphaned { .. }), "{err}");
    assert_eq!(snapshot(dir.path()), before);
}

#[test]
fn a_file_where_a_folder_is_expected_is_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("info.json");
    std::fs::write(&file, "{}").unwrap();
    let err = Dataset::read(&file).unwrap_err();
    assert!(
        err.to_string().contains("is a file, not a dataset folder"),
        "{err}"
    );
}

#[test]
fn a_one_frame_episode_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut ds = tiny(2, 3, true, false);
    ds.episodes[1].steps.truncate(1);
    ds.write(&root, WriteMode::CreateNew).unwrap();
    assert_eq!(Dataset::read(&root).unwrap(), ds);
}

/// Writes `ds` without the writer's checks, as a buggy or foreign writer could.
fn write_unchecked(ds: &Dataset, root: &Path) -> String {
    super::write::write_into(ds, root).unwrap();
    Dataset::read(root).unwrap_err().to_string()
}

#[test]
fn actions_out_of_range_are_rejected_with_file_episode_frame_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = tiny(2, 3, true, false);
    ds.episodes[1].steps[2]
        .action
        .as_mut()
        .unwrap()
        .delta_position[1] = 1.5;
    let err = write_unchecked(&ds, &dir.path().join("a"));
    assert!(
        err.contains("file-000.parquet")
            && err.contains("episode 1, frame 2")
            && err.contains("`action`")
            && err.contains("`delta_y` is 1.5, outside [-1, 1]"),
        "{err}"
    );
    assert!(ds
        .write(&dir.path().join("b"), WriteMode::CreateNew)
        .is_err());
    let mut ds = tiny(1, 3, true, false);
    ds.episodes[0].steps[1].action.as_mut().unwrap().gripper = 0.5;
    let err = write_unchecked(&ds, &dir.path().join("c"));
    assert!(
        err.contains("frame 1") && err.contains("gripper is 0.5"),
        "{err}"
    );
}

#[test]
fn labeled_human_video_may_have_a_continuous_gripper_but_its_truth_may_not() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = tiny(1, 3, false, true);
    for step in &mut ds.episodes[0].steps {
        step.action = Some(crate::Action::position([0.1, -0.9, 1.0], -0.25));
    }
    ds.write(&dir.path().join("labeled"), WriteMode::CreateNew)
        .unwrap();
    assert_eq!(Dataset::read(&dir.path().join("labeled")).unwrap(), ds);
    ds.episodes[0].steps[0]
        .true_action
        .as_mut()
        .unwrap()
        .gripper = 0.0;
    let err = write_unchecked(&ds, &dir.path().join("bad"));
    assert!(
        err.contains(TRUE_ACTION_KEY) && err.contains("gripper is 0"),
        "{err}"
    );
}

#[test]
fn fps_that_disagrees_with_the_timestamps_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    tiny(1, 3, true, false)
        .write(&root, WriteMode::CreateNew)
        .unwrap();
    edit_json(&root.join("meta/info.json"), |v| {
        v["fps"] = 10.into();
        v["handoff"]["fps"] = 10.into();
    });
    let err = Dataset::read(&root).unwrap_err().to_string();
    assert!(
        err.contains("frame 1")
            && err.contains("`timestamp`")
            && err.contains("disagrees with fps 10"),
        "{err}"
    );
}

mod properties {
    use super::super::*;
    use crate::data::*;
    use proptest::prelude::*;

    fn component() -> impl Strategy<Value = f32> {
        prop_oneof![Just(-1.0f32), Just(0.0f32), Just(1.0f32), -1.0f32..=1.0]
    }

    fn gripper() -> impl Strategy<Value = f32> {
        prop_oneof![Just(GRIPPER_CLOSE), Just(GRIPPER_OPEN)]
    }

    /// A step of a `w`×`h` dataset: robot data (action), or human video (true action) that may
    /// be labeled (action with a continuous gripper).
    fn step(w: u32, h: u32, robot: bool, labeled: bool) -> impl Strategy<Value = Step> {
        let pixels = proptest::collection::vec(any::<u8>(), (w * h * 3) as usize);
        let action = ([component(), component(), component()], gripper());
        let label = ([component(), component(), component()], component());
        (pixels, action, label, gripper()).prop_map(move |(px, a, l, grasp)| {
            let commanded = Action::position(a.0, a.1);
            let predicted = Action::position(l.0, l.1);
            Step {
                observation: Observation {
                    image: Frame::new(w, h, px).unwrap(),
                    grasp_state: grasp,
                },
                action: match robot {
                    true => Some(commanded),
                    false => labeled.then_some(predicted),
                },
                true_action: (!robot).then_some(commanded),
            }
        })
    }

    fn dataset() -> impl Strategy<Value = Dataset> {
        (1u32..6, 1u32..6, any::<bool>(), any::<bool>(), 1u32..31).prop_flat_map(
            |(w, h, robot, labeled, fps)| {
                let episode = (
                    proptest::collection::vec(step(w, h, robot, labeled), 1..5),
                    prop_oneof![Just(None), Just(Some(true)), Just(Some(false))],
                    0usize..2,
                )
                    .prop_map(|(steps, success, variant)| Episode {
                        task: "cube_grasping".into(),
                        variant: ["white", "blue floral"][variant].into(),
                        steps,
                        success,
                    });
                proptest::collection::vec(episode, 1..4).prop_map(move |episodes| Dataset {
                    info: DatasetInfo {
                        provenance: None,
                        style_gap: None,
                        after_subtask: None,
                        fps,
                        action_space: ActionSpace::Position,
                        embodiment: if robot {
                            Embodiment::Robot
                        } else {
                            Embodiment::Human
                        },
                        kind: EpisodeKind::Demo,
                        task: "cube_grasping".into(),
                        variants: vec!["white".into(), "blue floral".into()],
                        camera: CameraInfo {
                            name: "test".into(),
                            fov_deg: 60.0,
                            width: w,
                            height: h,
                        },
                    },
                    episodes,
                })
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        #[test]
        fn a_written_dataset_reads_back_equal(ds in dataset()) {
            let dir = tempfile::tempdir().unwrap();
            let root = dir.path().join("ds");
            ds.write(&root, WriteMode::CreateNew).unwrap();
            prop_assert_eq!(Dataset::read(&root).unwrap(), ds);
        }
    }
}
