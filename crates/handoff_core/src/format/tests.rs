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
