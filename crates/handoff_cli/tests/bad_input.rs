//! The real `handoff` binary on broken or dangerous input: each case must fail with a clear
//! error (exit code ≠ 0, a distinctive message, no panic) and leave every file that was there
//! before byte for byte as it was. Datasets are toy-sized (a few play steps).
mod common;

use arrow::array::{Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, StructArray};
use common::handoff;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

const DATA_FILE: &str = "data/chunk-000/file-000.parquet";

fn text(path: &Path) -> &str {
    path.to_str().expect("temporary paths are UTF-8")
}

/// `handoff collect` of a few play steps into `out`.
fn collect_args<'a>(out: &'a Path, seed: &'a str, steps: &'a str) -> Vec<&'a str> {
    vec![
        "collect",
        "--task",
        "cube_grasping",
        "--kind",
        "play",
        "--steps",
        steps,
        "--seed",
        seed,
        "--out",
        text(out),
    ]
}

/// A small robot play dataset at `dir/name`, made by the real `collect`.
fn collected(dir: &Path, name: &str) -> PathBuf {
    let out = dir.join(name);
    let result = handoff(&collect_args(&out, "3", "6"));
    assert!(result.status.success(), "{}", stderr(&result));
    out
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                todo.push(path);
            } else {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

/// The command failed cleanly with `expected` in its message.
fn assert_refused(out: &Output, expected: &str) {
    let err = stderr(out);
    assert!(!out.status.success(), "should fail; stderr: {err}");
    assert!(err.contains(expected), "expected {expected:?} in: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
}

/// Every file of `before` is still there with the same bytes.
fn assert_unchanged(before: &BTreeMap<PathBuf, Vec<u8>>, dir: &Path) {
    let after = snapshot(dir);
    for (path, bytes) in before {
        assert_eq!(after.get(path), Some(bytes), "{} changed", path.display());
    }
}

/// Runs `handoff show` on `dataset`, expecting a refusal naming `expected`, with nothing changed.
fn assert_show_refuses(dir: &Path, dataset: &Path, expected: &str) {
    let before = snapshot(dir);
    let out = dir.join("show");
    let result = handoff(&["show", text(dataset), "--out", text(&out)]);
    assert_refused(&result, expected);
    assert_unchanged(&before, dir);
}

/// Rewrites one column of the data file with `edit`.
fn edit_column(root: &Path, name: &str, edit: impl FnOnce(&ArrayRef) -> ArrayRef) {
    let path = root.join(DATA_FILE);
    let file = std::fs::File::open(&path).unwrap();
    let mut batches: Vec<_> = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(batches.len(), 1, "toy data fits one batch");
    let batch = batches.remove(0);
    let index = batch.schema().index_of(name).unwrap();
    let mut columns = batch.columns().to_vec();
    columns[index] = edit(&columns[index]);
    let batch = arrow::array::RecordBatch::try_new(batch.schema(), columns).unwrap();
    let mut writer =
        ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), batch.schema(), None).unwrap();
    writer.write(&batch).unwrap();
    writer.close().unwrap();
}

/// Sets component `component` of row `row` of the `action` column to `value`.
fn set_action(root: &Path, row: usize, component: usize, value: f32) {
    edit_column(root, "action", |col| {
        let list = col.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
        let dim = list.value_length() as usize;
        let values = list
            .values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .unwrap();
        let mut values: Vec<f32> = values.values().to_vec();
        values[row * dim + component] = value;
        let field = Arc::new(arrow::datatypes::Field::new(
            "item",
            arrow::datatypes::DataType::Float32,
            true,
        ));
        let values: ArrayRef = Arc::new(Float32Array::from(values));
        Arc::new(FixedSizeListArray::try_new(field, dim as i32, values, None).unwrap())
    });
}

fn edit_info(root: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut info);
    std::fs::write(&path, serde_json::to_string_pretty(&info).unwrap()).unwrap();
}

#[test]
fn two_collects_into_one_new_folder_one_fails_and_the_other_dataset_stays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("same");
    let spawn = |seed: &str| {
        Command::new(env!("CARGO_BIN_EXE_handoff"))
            .args(collect_args(&out, seed, "40"))
            .env("RUST_BACKTRACE", "0")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (one, two) = (spawn("1"), spawn("2"));
    let results = [
        one.wait_with_output().unwrap(),
        two.wait_with_output().unwrap(),
    ];
    let winners: Vec<usize> = (0..2).filter(|&i| results[i].status.success()).collect();
    assert_eq!(winners.len(), 1, "exactly one collect succeeds");
    let loser = &results[1 - winners[0]];
    let err = stderr(loser);
    assert!(
        err.contains("is being written by another handoff process (PID")
            || err.contains("already exists"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let ds = handoff_core::Dataset::read(&out).unwrap();
    assert_eq!(ds.num_frames(), 40);
}

#[test]
fn collect_into_a_folder_being_written_names_the_writer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let _lock = handoff_core::output::OutputLock::acquire(&out).unwrap();
    let before = snapshot(dir.path());
    let result = handoff(&collect_args(&out, "1", "4"));
    let pid = format!("PID {}", std::process::id());
    assert_refused(&result, &pid);
    assert_refused(&result, "is being written by another handoff process");
    assert_unchanged(&before, dir.path());
    assert!(!out.exists());
}

#[test]
fn collect_refuses_an_existing_dataset_without_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let before = snapshot(dir.path());
    assert_refused(&handoff(&collect_args(&ds, "4", "4")), "already exists");
    assert_unchanged(&before, dir.path());
}

#[test]
fn overwrite_refuses_a_folder_handoff_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mine");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "my notes").unwrap();
    let before = snapshot(dir.path());
    let mut args = collect_args(&out, "1", "4");
    args.push("--overwrite");
    assert_refused(&handoff(&args), "so handoff did not write it");
    assert_eq!(snapshot(dir.path()), before, "nothing added or changed");
}

#[test]
fn overwrite_replaces_a_dataset_handoff_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let mut args = collect_args(&ds, "4", "5");
    args.push("--overwrite");
    let result = handoff(&args);
    assert!(result.status.success(), "{}", stderr(&result));
    assert_eq!(handoff_core::Dataset::read(&ds).unwrap().num_frames(), 5);
}

#[test]
fn collect_never_writes_over_its_own_task_file() {
    let dir = tempfile::tempdir().unwrap();
    let task = dir.path().join("task.toml");
    std::fs::write(&task, "# my task\n").unwrap();
    let before = snapshot(dir.path());
    let mut args = collect_args(&task, "1", "4");
    args.extend(["--overwrite", "--task-file", text(&task)]);
    assert_refused(
        &handoff(&args),
        "is (or contains, or lies inside) the input",
    );
    assert_unchanged(&before, dir.path());
}

#[test]
fn temporaries_of_a_killed_collect_are_cleaned() {
    let dir = tempfile::tempdir().unwrap();
    let stale = dir.path().join(".ds.tmp-4000000000");
    std::fs::create_dir_all(stale.join("data")).unwrap();
    collected(dir.path(), "ds");
    assert!(!stale.exists());
}

#[test]
fn the_only_copy_left_by_a_killed_overwrite_is_kept_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let old = dir.path().join(".ds.old-4000000000");
    std::fs::rename(&ds, &old).unwrap();
    let before = snapshot(dir.path());
    assert_refused(
        &handoff(&collect_args(&ds, "1", "4")),
        "holds the previous contents of",
    );
    assert_unchanged(&before, dir.path());
}

#[test]
fn show_refuses_a_file_given_as_dataset_folder() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let info = ds.join("meta/info.json");
    assert_show_refuses(dir.path(), &info, "is a file, not a dataset folder");
}

#[test]
fn show_refuses_to_write_into_its_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let before = snapshot(dir.path());
    let result = handoff(&["show", text(&ds), "--out", text(&ds.join("pictures"))]);
    assert_refused(&result, "is (or contains, or lies inside) the input");
    assert_unchanged(&before, dir.path());
}

#[test]
fn show_refuses_a_truncated_parquet_file() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    let data = ds.join(DATA_FILE);
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    assert_show_refuses(dir.path(), &ds, "is unreadable (truncated or corrupt?)");
}

#[test]
fn show_refuses_a_broken_info_json() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    std::fs::write(ds.join("meta/info.json"), "{\"codebase_version\": ").unwrap();
    assert_show_refuses(dir.path(), &ds, "info.json: EOF while parsing");
}

#[test]
fn show_refuses_a_nan_action() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    set_action(&ds, 2, 1, f32::NAN);
    assert_show_refuses(
        dir.path(),
        &ds,
        "episode 0, frame 2, field `action`: invalid action: non-finite component NaN",
    );
}

#[test]
fn show_refuses_an_action_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    set_action(&ds, 1, 0, 1.5);
    assert_show_refuses(
        dir.path(),
        &ds,
        "episode 0, frame 1, field `action`: component `delta_x` is 1.5, outside [-1, 1]",
    );
}

#[test]
fn show_refuses_a_robot_gripper_between_open_and_closed() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    set_action(&ds, 3, 3, 0.5);
    assert_show_refuses(dir.path(), &ds, "frame 3, field `action`: gripper is 0.5");
}

#[test]
fn show_refuses_an_fps_the_timestamps_disagree_with() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    edit_info(&ds, |info| {
        info["fps"] = 10.into();
        info["handoff"]["fps"] = 10.into();
    });
    assert_show_refuses(
        dir.path(),
        &ds,
        "frame 1, field `timestamp`: timestamp 0.2 s disagrees with fps 10",
    );
}

#[test]
fn show_refuses_a_garbage_png() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected(dir.path(), "ds");
    edit_column(&ds, "observation.images.wrist", |col| {
        let images = col.as_any().downcast_ref::<StructArray>().unwrap();
        let bytes = images.column_by_name("bytes").unwrap();
        let bytes = bytes.as_any().downcast_ref::<BinaryArray>().unwrap();
        let mut rows: Vec<&[u8]> = (0..bytes.len()).map(|i| bytes.value(i)).collect();
        rows[4] = b"\x89PNG\r\n\x1a\n this is no image";
        let bytes: ArrayRef = Arc::new(BinaryArray::from_vec(rows));
        let mut columns = images.columns().to_vec();
        columns[0] = bytes;
        Arc::new(StructArray::new(images.fields().clone(), columns, None))
    });
    assert_show_refuses(
        dir.path(),
        &ds,
        "episode 0, frame 4, field `observation.images.wrist`: image decoding frame",
    );
}

#[test]
fn a_one_frame_episode_is_shown() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("ds");
    let mut dataset = handoff_core::Dataset::read(&collected(dir.path(), "play")).unwrap();
    dataset.episodes[0].steps.truncate(1);
    dataset
        .write(&ds, handoff_core::WriteMode::CreateNew)
        .unwrap();
    let out = dir.path().join("show");
    let result = handoff(&["show", text(&ds), "--episodes", "0", "--out", text(&out)]);
    assert!(result.status.success(), "{}", stderr(&result));
    assert!(out.join("sheet.png").exists() && out.join("episode_000000.gif").exists());
}

#[test]
fn collect_help_says_which_episodes_steps_cuts() {
    let help = handoff(&["collect", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout);
    let play = format!(
        "Play is cut into episodes of {} steps",
        handoff_sim::PLAY_EPISODE_STEPS
    );
    assert!(help.contains(&play), "{help}");
    assert!(help.contains("demos are never cut"), "{help}");
}

#[test]
fn the_same_seed_gives_the_same_bytes_marker_included() {
    let dir = tempfile::tempdir().unwrap();
    let files = |name: &str| -> BTreeMap<PathBuf, Vec<u8>> {
        let root = collected(dir.path(), name);
        let files = snapshot(&root);
        files
            .into_iter()
            .map(|(path, bytes)| (path.strip_prefix(&root).unwrap().to_path_buf(), bytes))
            .collect()
    };
    let (a, b) = (files("a"), files("b"));
    assert!(a.contains_key(Path::new(handoff_core::output::MARKER_FILE)));
    assert_eq!(a, b);
}

#[test]
fn an_unknown_or_unbuilt_device_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let args = |device: &'static str| {
        vec![
            "train-idm",
            "--data",
            "nowhere",
            "--out",
            text(&out),
            "--device",
            device,
        ]
    };
    assert_refused(
        &handoff(&args("tpu")),
        "unknown device `tpu` (cpu, wgpu, cuda)",
    );
    if !cfg!(feature = "cuda") {
        assert_refused(&handoff(&args("cuda")), "built without `cuda`");
    }
    assert!(!out.exists());
}
