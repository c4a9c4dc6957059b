//! One test per bug fixed, each named after the bug it pins.
mod common;

use common::*;
use handoff_core::output::OutputLock;
use handoff_core::{Dataset, Embodiment, EpisodeKind, WriteMode};
use handoff_learn::data::{bc_samples, idm_samples, SplitKind};
use handoff_learn::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn play(episodes: usize, steps: usize) -> Dataset {
    dataset(episodes, steps, 1, Embodiment::Robot, EpisodeKind::Play)
}

fn in_memory(name: &str, dataset: Dataset) -> InputDataset {
    InputDataset::new(format!("memory/{name}"), dataset)
}

fn opts(on_existing: OnExisting) -> RunOptions {
    RunOptions {
        on_existing,
        ..RunOptions::default()
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            match path.is_dir() {
                true => stack.push(path),
                false => {
                    files.insert(path.clone(), std::fs::read(&path).unwrap());
                }
            }
        }
    }
    files
}

/// Writes `dataset` to `dir/name` and reads it back as training input.
fn on_disk(dir: &Path, name: &str, dataset: &Dataset) -> InputDataset {
    let path = dir.join(name);
    dataset.write(&path, WriteMode::CreateNew).unwrap();
    InputDataset::read(&path).unwrap()
}

#[test]
fn train_bc_with_out_equal_to_its_data_fails_and_leaves_the_dataset_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = dataset(4, 10, 2, Embodiment::Robot, EpisodeKind::Demo);
    let data = [on_disk(tmp.path(), "ds", &demos)];
    let before = snapshot(&data[0].path);
    for mode in [
        OnExisting::Overwrite,
        OnExisting::Resume,
        OnExisting::Refuse,
    ] {
        let err = train_bc(&bc_config(5), &data, &data[0].path, opts(mode)).unwrap_err();
        assert!(err.to_string().contains("input"), "{mode:?}: {err}");
        let inside = data[0].path.join("run");
        assert!(train_bc(&bc_config(5), &data, &inside, opts(mode)).is_err());
    }
    assert_eq!(snapshot(&data[0].path), before);
}

#[test]
fn a_second_trainer_into_the_same_out_is_refused_while_the_first_holds_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let _first = OutputLock::acquire(&out).unwrap();
    let data = [in_memory("play", play(6, 20))];
    let err = train_idm(&idm_config(5), &data, &out, opts(OnExisting::Overwrite)).unwrap_err();
    assert!(err.to_string().contains("being written"), "{err}");
    assert!(!out.exists());
}

#[test]
fn overwrite_replaces_only_a_folder_marked_as_a_run() {
    let tmp = tempfile::tempdir().unwrap();
    let data = [in_memory("play", play(6, 20))];
    let mine = tmp.path().join("notes");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep me").unwrap();
    let err = train_idm(&idm_config(5), &data, &mine, opts(OnExisting::Overwrite)).unwrap_err();
    assert!(err.to_string().contains("handoff_output.json"), "{err}");
    assert_eq!(std::fs::read(mine.join("notes.txt")).unwrap(), b"keep me");
    let run = tmp.path().join("run");
    train_idm(&idm_config(5), &data, &run, opts(OnExisting::Refuse)).unwrap();
    assert_eq!(
        handoff_core::output::OutputKind::of(&run).unwrap(),
        Some(handoff_core::output::OutputKind::Run)
    );
    train_idm(&idm_config(5), &data, &run, opts(OnExisting::Overwrite)).unwrap();
}

#[test]
fn label_refuses_robot_data_as_human_input() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("idm");
    let data = [in_memory("play", play(6, 20))];
    train_idm(&idm_config(5), &data, &run, opts(OnExisting::Refuse)).unwrap();
    let robot = play(2, 6);
    let err = label(&run, &robot).unwrap_err();
    assert!(matches!(err, LearnError::NotHumanData { .. }), "{err}");
    let mut disguised = robot.clone();
    disguised.info.embodiment = Embodiment::Human;
    let err = label(&run, &disguised).unwrap_err().to_string();
    assert!(err.contains("`action`"), "{err}");
}

/// `data` as if recorded at `fps`.
fn at_rate(mut data: Dataset, fps: u32) -> Dataset {
    data.info.fps = fps;
    data
}

#[test]
fn datasets_of_two_control_rates_are_refused_naming_both_before_any_file_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let demos = dataset(4, 10, 2, Embodiment::Robot, EpisodeKind::Demo);
    let data = [
        in_memory("five", at_rate(demos.clone(), 5)),
        in_memory("thirty", at_rate(demos, 30)),
    ];
    let err = train_bc(&bc_config(5), &data, &out, opts(OnExisting::Refuse)).unwrap_err();
    assert!(matches!(err, LearnError::MixedRates { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("memory/five was recorded at 5 Hz and memory/thirty at 30 Hz"),
        "{text}"
    );
    let plays = [
        in_memory("a", at_rate(play(6, 20), 5)),
        in_memory("b", at_rate(play(6, 20), 4)),
    ];
    let err = train_idm(&idm_config(5), &plays, &out, opts(OnExisting::Refuse)).unwrap_err();
    assert!(matches!(err, LearnError::MixedRates { .. }), "{err}");
    assert!(!out.exists());
}

#[test]
fn label_refuses_videos_at_another_rate_than_the_inverse_model_was_trained_at() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("idm");
    let data = [in_memory("play", play(6, 20))];
    train_idm(&idm_config(5), &data, &run, opts(OnExisting::Refuse)).unwrap();
    let human = dataset(2, 6, 3, Embodiment::Human, EpisodeKind::Demo);
    assert_eq!(human.info.fps, data[0].dataset.info.fps);
    label(&run, &human).unwrap();
    let err = label(&run, &at_rate(human, 30)).unwrap_err();
    assert!(matches!(err, LearnError::LabelRate { .. }), "{err}");
    assert!(
        err.to_string()
            .contains("trained on 10 Hz data, the videos run at 30 Hz"),
        "{err}"
    );
}

#[test]
fn strides_4_4_4_4_are_refused_naming_the_layer_before_any_file_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let mut config = idm_config(5);
    config.network.strides = vec![4, 4, 4, 4];
    let data = [in_memory("play", play(6, 20))];
    let err = train_idm(&config, &data, &out, opts(OnExisting::Refuse)).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("network.strides") && text.contains("conv layer 3") && text.contains("1x1"),
        "{text}"
    );
    assert!(!out.exists());
    let mut bc = bc_config(5);
    bc.network.encoder.strides = vec![4, 4, 4, 4];
    let demos = [in_memory("demos", play(6, 20))];
    let err = train_bc(&bc, &demos, &out, opts(OnExisting::Refuse)).unwrap_err();
    assert!(err.to_string().contains("network.encoder.strides"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_huge_batch_size_is_refused_before_any_file_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let data = [in_memory("play", play(6, 20))];
    let mut config = idm_config(5);
    config.train.batch_size = 100_000_000;
    let err = train_idm(&config, &data, &out, opts(OnExisting::Refuse)).unwrap_err();
    assert!(err.to_string().contains("train.batch_size"), "{err}");
    let mut config = idm_config(5);
    config.train.batch_size = 1000; // more than the 76 training transitions, fits in memory
    let err = train_idm(&config, &data, &out, opts(OnExisting::Refuse)).unwrap_err();
    assert!(err.to_string().contains("training samples"), "{err}");
    let mut big = handoff_learn::nets::encoder::EncoderConfig {
        in_channels: 6,
        image_size: [100, 100],
        filters: 128,
        strides: vec![2, 1, 1, 1],
        hidden: 200,
        latent: 200,
    };
    let mut train = train_config(5);
    train.batch_size = 64;
    handoff_learn::run::check_batch(&train, 10_000, Memory::of_encoder(&big)).unwrap(); // the paper's sizes fit
    big.filters = 1 << 16;
    assert!(handoff_learn::run::check_batch(&train, 10_000, Memory::of_encoder(&big)).is_err());
    assert!(!out.exists());
}

/// What `handoff collect --kind play --steps 201` writes: one full episode and a one-frame one.
fn play_201() -> Dataset {
    let mut ds = play(2, 200);
    ds.episodes[1].steps.truncate(1);
    ds
}

#[test]
fn a_one_frame_play_episode_is_skipped_not_no_labeled_transitions() {
    let tmp = tempfile::tempdir().unwrap();
    let data = [in_memory("play", play_201())];
    let summary = train_idm(
        &idm_config(5),
        &data,
        &tmp.path().join("r"),
        opts(OnExisting::Refuse),
    )
    .unwrap()
    .into_summary();
    assert_eq!(summary.skipped_episodes, 1);
    assert_eq!(summary.train_samples + summary.val_samples, 199);
}

#[test]
fn labeling_skips_one_frame_episodes_instead_of_failing_on_write() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("idm");
    let data = [in_memory("play", play(6, 20))];
    train_idm(&idm_config(5), &data, &run, opts(OnExisting::Refuse)).unwrap();
    let mut human = dataset(3, 8, 5, Embodiment::Human, EpisodeKind::Demo);
    human.episodes[1].steps.truncate(1);
    let labeling = label(&run, &human).unwrap();
    assert_eq!(labeling.skipped_one_frame_episodes, 1);
    assert_eq!(labeling.labeled.episodes.len(), 2);
    assert_eq!(labeling.report.unwrap().skipped_one_frame_episodes, 1);
    labeling
        .labeled
        .write(&tmp.path().join("labeled"), WriteMode::CreateNew)
        .unwrap();
}

#[test]
fn a_two_episode_play_set_is_not_split_99_to_199() {
    let mut ds = play(2, 200);
    ds.episodes[1].steps.truncate(100);
    let mut by_sample = 0;
    for seed in 0..8 {
        let (splits, _) = idm_samples(&[&ds], 0.1, seed).unwrap();
        assert!(splits.train.len() > 2 * splits.val.len(), "seed {seed}");
        if splits.split == SplitKind::Samples {
            assert_eq!(splits.val.len(), 30, "ceil(0.1 * 298)");
            assert!(!splits.warnings.is_empty());
            by_sample += 1;
        }
    }
    assert!(by_sample > 0, "no seed held out the long episode");
    // 2 frames + 300 frames: holding out the long episode would train on 1 sample.
    let mut ds = play(2, 300);
    ds.episodes[0].steps.truncate(2);
    for seed in 0..8 {
        let (splits, _) = bc_samples(&[&ds], 0.1, seed).unwrap();
        assert!(
            splits.train.len() >= 150,
            "seed {seed}: {}",
            splits.train.len()
        );
    }
}

/// The split as computed before the fix (all episodes, seeded shuffle, `ceil(fraction * n)`).
fn old_validation_episodes(datasets: &[&Dataset], fraction: f32, seed: u64) -> Vec<(usize, usize)> {
    let mut ids: Vec<(usize, usize)> = datasets
        .iter()
        .enumerate()
        .flat_map(|(d, ds)| (0..ds.episodes.len()).map(move |e| (d, e)))
        .collect();
    let count = ((fraction * ids.len() as f32).ceil() as usize).min(ids.len().saturating_sub(1));
    ids.shuffle(&mut ChaCha8Rng::seed_from_u64(
        seed.wrapping_add(0x9E37_79B9_7F4A_7C15),
    ));
    ids.truncate(count);
    ids
}

/// Frames of the steps of `datasets` that start a sample, split as before the fix.
fn old_split(
    datasets: &[&Dataset],
    fraction: f32,
    seed: u64,
    pairs: bool,
) -> (
    Vec<*const handoff_core::Frame>,
    Vec<*const handoff_core::Frame>,
) {
    let val = old_validation_episodes(datasets, fraction, seed);
    let (mut train, mut held) = (Vec::new(), Vec::new());
    for (d, ds) in datasets.iter().enumerate() {
        for (e, ep) in ds.episodes.iter().enumerate() {
            let target = if val.contains(&(d, e)) {
                &mut held
            } else {
                &mut train
            };
            let n = ep.steps.len() - usize::from(pairs);
            target.extend(
                ep.steps[..n]
                    .iter()
                    .map(|s| &s.observation.image as *const _),
            );
        }
    }
    (train, held)
}

/// Demo-like datasets of varied episode lengths.
fn demos(episodes: usize, seed: u64) -> Dataset {
    let mut ds = dataset(episodes, 60, seed, Embodiment::Robot, EpisodeKind::Demo);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for ep in &mut ds.episodes {
        ep.steps.truncate(rng.random_range(12..60));
    }
    ds
}

#[test]
fn the_split_is_unchanged_for_datasets_of_quick_sizes() {
    let play_sets = [play(50, 200), play(100, 200)];
    let bc_sets = [
        vec![demos(30, 1)],
        vec![demos(30, 1), play(50, 200)],
        vec![demos(30, 1), demos(60, 2)],
        vec![demos(40, 3), demos(60, 4)],
        vec![demos(40, 3), play(100, 200)],
    ];
    for (fraction, seed) in [(0.1, 0), (0.2, 3), (0.1, 7)] {
        for ds in &play_sets {
            let (splits, _) = idm_samples(&[ds], fraction, seed).unwrap();
            let got: Vec<_> = splits.train.iter().map(|s| s.first as *const _).collect();
            let held: Vec<_> = splits.val.iter().map(|s| s.first as *const _).collect();
            assert_eq!((got, held), old_split(&[ds], fraction, seed, true));
            assert_eq!(splits.split, SplitKind::Episodes);
        }
        for sets in &bc_sets {
            let refs: Vec<&Dataset> = sets.iter().collect();
            let (splits, _) = bc_samples(&refs, fraction, seed).unwrap();
            let got: Vec<_> = splits.train.iter().map(|s| s.image as *const _).collect();
            let held: Vec<_> = splits.val.iter().map(|s| s.image as *const _).collect();
            assert_eq!((got, held), old_split(&refs, fraction, seed, false));
        }
    }
}

#[test]
fn the_same_dataset_twice_is_refused_however_the_path_is_spelled() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = dataset(4, 10, 2, Embodiment::Robot, EpisodeKind::Demo);
    let first = on_disk(tmp.path(), "ds", &demos);
    std::fs::create_dir_all(tmp.path().join("sub")).unwrap();
    for spelling in [
        tmp.path().join("ds"),
        tmp.path().join("./ds"),
        tmp.path().join("sub/../ds"),
    ] {
        let data = [first.clone(), InputDataset::read(&spelling).unwrap()];
        let out = tmp.path().join("run");
        let err = train_bc(&bc_config(5), &data, &out, opts(OnExisting::Refuse)).unwrap_err();
        assert!(matches!(err, LearnError::DuplicateDataset { .. }), "{err}");
        assert!(!out.exists());
    }
}

#[test]
fn resume_of_a_finished_run_leaves_every_file_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let data = [in_memory("play", play(6, 20))];
    train_idm(&idm_config(10), &data, &run, opts(OnExisting::Refuse)).unwrap();
    let before = snapshot(&run);
    let outcome = train_idm(&idm_config(10), &data, &run, opts(OnExisting::Resume)).unwrap();
    let RunOutcome::AlreadyFinished(summary) = outcome else {
        panic!("resumed a finished run: {outcome:?}");
    };
    assert!(summary.final_val_loss.is_some());
    assert_eq!(snapshot(&run), before);
    // More steps asked for: the run continues from its checkpoint.
    let more = RunOptions {
        steps_override: Some(20),
        ..opts(OnExisting::Resume)
    };
    let outcome = train_idm(&idm_config(10), &data, &run, more).unwrap();
    assert!(
        matches!(&outcome, RunOutcome::Trained(s) if s.steps == 20),
        "{outcome:?}"
    );
}

#[test]
fn identical_training_writes_byte_identical_safetensors() {
    let tmp = tempfile::tempdir().unwrap();
    let data = [in_memory("demos", play(6, 20))];
    let files: Vec<Vec<u8>> = (0..3)
        .map(|i| {
            let run = tmp.path().join(format!("run{i}"));
            train_bc(&bc_config(5), &data, &run, opts(OnExisting::Refuse)).unwrap();
            std::fs::read(RunDir::new(&run).weights()).unwrap()
        })
        .collect();
    assert!(files[0] == files[1] && files[1] == files[2]);
}

#[test]
fn resuming_with_data_of_another_task_or_action_space_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let data = [in_memory("play", play(6, 20))];
    let short = RunOptions {
        steps_override: Some(10),
        ..opts(OnExisting::Refuse)
    };
    train_idm(&idm_config(20), &data, &run, short).unwrap();
    let record: TrainingData =
        serde_json::from_slice(&std::fs::read(RunDir::new(&run).training_data()).unwrap()).unwrap();
    assert_eq!(record.tasks(), ["square"]);
    assert_eq!(record.datasets[0].episodes, 6);
    let mut other = play(6, 20);
    other.info.task = "cube_grasping".into();
    let before = snapshot(&run);
    let err = train_idm(
        &idm_config(20),
        &[in_memory("cubes", other)],
        &run,
        opts(OnExisting::Resume),
    )
    .unwrap_err();
    assert!(matches!(err, LearnError::ResumeData { .. }), "{err}");
    assert_eq!(snapshot(&run), before);
    train_idm(&idm_config(20), &data, &run, opts(OnExisting::Resume)).unwrap();
}
