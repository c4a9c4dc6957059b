//! The CycleGAN baseline at toy size: training lowers the cycle loss, resume is exact, and a
//! translated dataset keeps everything but its frames.
mod common;

use common::*;
use handoff_core::{Dataset, Embodiment, EpisodeKind, WriteMode};
use handoff_learn::cyclegan::{unpaired_samples, CycleGanSizes, CycleGanTrainConfig};
use handoff_learn::*;
use std::path::Path;

/// Human frames look different: the floor is tinted blue.
fn human_demos(seed: u64) -> Dataset {
    let mut data = dataset(4, 12, seed, Embodiment::Human, EpisodeKind::Demo);
    for ep in &mut data.episodes {
        for step in &mut ep.steps {
            for px in step.observation.image.pixels_mut().chunks_mut(3) {
                if px == [90, 90, 90] {
                    px.copy_from_slice(&[60, 70, 160]);
                }
            }
        }
    }
    data
}

fn inputs(dir: &Path) -> Vec<InputDataset> {
    let robot = dataset(4, 12, 1, Embodiment::Robot, EpisodeKind::Play);
    let human = human_demos(2);
    let (r, h) = (dir.join("robot"), dir.join("human"));
    robot.write(&r, WriteMode::CreateNew).unwrap();
    human.write(&h, WriteMode::CreateNew).unwrap();
    vec![
        InputDataset::read(&r).unwrap(),
        InputDataset::read(&h).unwrap(),
    ]
}

fn config(steps: usize) -> CycleGanTrainConfig {
    CycleGanTrainConfig {
        network: CycleGanSizes {
            generator_filters: 4,
            residual_blocks: 1,
            discriminator_filters: 4,
            discriminator_layers: 2,
            cycle_weight: 10.0,
            identity_weight: 0.5,
            history: 5,
        },
        train: TrainConfig {
            learning_rate: 2e-3,
            batch_size: 2,
            steps,
            validation_fraction: 0.25,
            validate_every: 5,
            checkpoint_every: 5,
            seed: 4,
            adam_beta1: Some(0.5),
            decay_fraction: Some(0.5),
            ema_decay: None,
        },
        mask: MaskSpec::none(),
        shift: ShiftSpec {
            pad: 1,
            probability: 0.5,
        },
        human_pace: Default::default(),
        objective: Default::default(),
        robot_share: None,
    }
}

fn opts(on_existing: OnExisting) -> RunOptions {
    RunOptions {
        on_existing,
        ..RunOptions::default()
    }
}

fn val_losses(run: &Path) -> Vec<f32> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2).and_then(|v| v.parse().ok()))
        .collect()
}

#[test]
fn a_few_toy_steps_lower_the_cycle_loss() {
    let tmp = tempfile::tempdir().unwrap();
    let data = inputs(tmp.path());
    let out = tmp.path().join("cyclegan");
    let outcome = train_cyclegan(&config(40), &data, &out, opts(OnExisting::Refuse)).unwrap();
    let losses = val_losses(&out);
    assert_eq!(losses.len(), 8, "{losses:?}");
    assert!(
        losses[losses.len() - 1] < 0.6 * losses[0],
        "cycle loss did not fall: {losses:?}"
    );
    assert!(outcome.summary().final_train_loss.is_finite());
    for file in [
        "model.safetensors",
        "model.toml",
        "loss.png",
        "summary.json",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    let card = std::fs::read_to_string(out.join("model.toml")).unwrap();
    assert!(card.contains("kind = \"cycle_gan\""), "{card}");
}

#[test]
fn a_resumed_run_matches_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let data = inputs(tmp.path());
    let (whole, parts) = (tmp.path().join("whole"), tmp.path().join("parts"));
    // A constant rate: asking for 10 steps first would otherwise decay over 10, not 20.
    let mut config = config(20);
    config.train.decay_fraction = None;
    train_cyclegan(&config, &data, &whole, opts(OnExisting::Refuse)).unwrap();
    let first = RunOptions {
        steps_override: Some(10),
        ..opts(OnExisting::Refuse)
    };
    train_cyclegan(&config, &data, &parts, first).unwrap();
    // After 10 steps with a history of 5 images, the history is full: resume must restore it.
    let history = |run: &Path| std::fs::read(run.join("checkpoint/history_robot.bin")).unwrap();
    assert_eq!(
        history(&parts).len(),
        16 + 5 * 3 * (SIZE * SIZE) as usize * 4
    );
    train_cyclegan(&config, &data, &parts, opts(OnExisting::Resume)).unwrap();
    let read = |p: &Path| std::fs::read(p.join("model.safetensors")).unwrap();
    assert!(read(&whole) == read(&parts), "resumed weights differ");
    assert_eq!(val_losses(&whole), val_losses(&parts));
    assert!(history(&whole) == history(&parts));
}

#[test]
fn the_learning_rate_decays_linearly_over_the_last_share_of_the_steps() {
    let train = config(10).train;
    let rates: Vec<f64> = (0..10).map(|s| train.learning_rate_at(s) / 2e-3).collect();
    // The reference's `1 - max(0, epoch + 1 - n_epochs) / (n_epochs_decay + 1)`.
    let expected = [
        1.0,
        1.0,
        1.0,
        1.0,
        1.0,
        5.0 / 6.0,
        4.0 / 6.0,
        3.0 / 6.0,
        2.0 / 6.0,
        1.0 / 6.0,
    ];
    for (r, e) in rates.iter().zip(expected) {
        assert!((r - e).abs() < 1e-9, "{rates:?}");
    }
}

#[test]
fn a_translated_dataset_keeps_its_metadata_and_steps() {
    let tmp = tempfile::tempdir().unwrap();
    let data = inputs(tmp.path());
    let out = tmp.path().join("cyclegan");
    train_cyclegan(&config(5), &data, &out, opts(OnExisting::Refuse)).unwrap();
    let translator = Translator::load(&out).unwrap();
    let human = &data[1].dataset;
    let translated = translator.translate_dataset(human).unwrap();
    assert_eq!(translated.info, human.info);
    assert_eq!(translated.episodes.len(), human.episodes.len());
    for (a, b) in translated.episodes.iter().zip(&human.episodes) {
        assert_eq!((a.steps.len(), &a.variant), (b.steps.len(), &b.variant));
        for (x, y) in a.steps.iter().zip(&b.steps) {
            assert_eq!(x.observation.grasp_state, y.observation.grasp_state);
            assert_eq!(x.true_action, y.true_action);
            assert_eq!(
                (x.observation.image.width(), x.observation.image.height()),
                (SIZE, SIZE)
            );
        }
    }
    assert_ne!(
        translated.episodes[0].steps[0].observation.image,
        human.episodes[0].steps[0].observation.image
    );
    translated
        .write(&tmp.path().join("translated"), WriteMode::CreateNew)
        .unwrap();
    let back = Dataset::read(&tmp.path().join("translated")).unwrap();
    assert_eq!(back.info, human.info);
    assert!(translator.translate_dataset(&data[0].dataset).is_err());
}

#[test]
fn unpaired_samples_need_both_domains_and_pair_every_frame_of_the_larger() {
    let robot = dataset(4, 12, 1, Embodiment::Robot, EpisodeKind::Play);
    let human = human_demos(2);
    let (splits, _) = unpaired_samples(&[&robot, &human], 0.25, 3).unwrap();
    assert_eq!(splits.train.len() + splits.val.len(), 48);
    let err = unpaired_samples(&[&robot], 0.25, 3)
        .unwrap_err()
        .to_string();
    assert!(err.contains("human"), "{err}");
    let tmp = tempfile::tempdir().unwrap();
    let mut masked = config(5);
    masked.mask = MaskSpec { top_fraction: 0.36 };
    let err = train_cyclegan(
        &masked,
        &inputs(tmp.path()),
        &tmp.path().join("x"),
        opts(OnExisting::Refuse),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("mask"), "{err}");
}
