//! Toy-size tests of the training loop, run folders, labeling, the trained policy and evaluation.
mod common;

use burn::module::Module;
use burn::prelude::*;
use common::*;
use handoff_core::{Action, ActionSpace, Embodiment, Env, EpisodeKind, Observation, StepOutcome};
use handoff_learn::data::idm_samples;
use handoff_learn::idm::IdmTask;
use handoff_learn::metrics::MetricsLog;
use handoff_learn::nets::bc::BcPolicyNet;
use handoff_learn::run::{ModelCard, ModelKind};
use handoff_learn::train::{train, LoopSettings, TrainTask};
use handoff_learn::*;
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;
use std::marker::PhantomData;
use std::path::Path;

fn play() -> Vec<InputDataset> {
    vec![InputDataset::new(
        "memory/play",
        dataset(10, 30, 1, Embodiment::Robot, EpisodeKind::Play),
    )]
}

fn rows(run: &Path) -> Vec<handoff_learn::metrics::MetricsRow> {
    MetricsLog::open_existing(&RunDir::new(run)).rows().unwrap()
}

fn quiet() -> RunOptions {
    RunOptions::default()
}

#[test]
fn idm_loss_falls_and_run_folder_is_complete() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("idm");
    let summary = train_idm(&idm_config(60), &play(), &run, quiet())
        .unwrap()
        .into_summary();
    let rows = rows(&run);
    assert_eq!(rows.len(), 6);
    let (first, last) = (rows[0].train_loss, rows[5].train_loss);
    assert!(last < 0.8 * first, "loss did not fall: {first} -> {last}");
    assert!(summary.final_val_loss.is_some() && summary.val_samples > 0);
    for file in [
        "config.toml",
        "model.toml",
        "preprocessing.json",
        "model.safetensors",
        "metrics.csv",
        "loss.png",
        "summary.json",
    ] {
        assert!(run.join(file).exists(), "{file}");
    }
    let card = ModelCard::read(&run, ModelKind::InverseModel).unwrap();
    assert_eq!(card.mask.top_fraction, 0.25);
    // Refuses to overwrite unless asked.
    let err = train_idm(&idm_config(5), &play(), &run, quiet()).unwrap_err();
    assert!(matches!(err, LearnError::RunExists { .. }), "{err}");
    train_idm(
        &idm_config(5),
        &play(),
        &run,
        RunOptions {
            on_existing: OnExisting::Overwrite,
            ..quiet()
        },
    )
    .unwrap();
}

#[test]
fn resume_continues_identically_to_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, split) = (dir.path().join("whole"), dir.path().join("split"));
    let human = dataset(2, 8, 9, Embodiment::Human, EpisodeKind::Demo);
    let config = idm_config(20);
    train_idm(&config, &play(), &whole, quiet()).unwrap();
    // "Killed" after the checkpoint at step 10, then resumed to 20.
    train_idm(
        &config,
        &play(),
        &split,
        RunOptions {
            steps_override: Some(10),
            ..quiet()
        },
    )
    .unwrap();
    let resumed = train_idm(
        &config,
        &play(),
        &split,
        RunOptions {
            on_existing: OnExisting::Resume,
            ..quiet()
        },
    )
    .unwrap()
    .into_summary();
    assert_eq!(resumed.steps, 20);
    let (a, b) = (rows(&whole), rows(&split));
    assert_eq!(
        a.iter()
            .map(|r| (r.step, r.train_loss, r.val_loss))
            .collect::<Vec<_>>(),
        b.iter()
            .map(|r| (r.step, r.train_loss, r.val_loss))
            .collect::<Vec<_>>()
    );
    let weights = |run: &Path| std::fs::read(RunDir::new(run).weights()).unwrap();
    assert!(weights(&whole) == weights(&split), "resumed weights differ");
    let la = label(&whole, &human).unwrap();
    let lb = label(&split, &human).unwrap();
    assert_eq!(la.labeled, lb.labeled);
}

#[test]
fn resume_refuses_a_changed_config() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("r");
    train_idm(&idm_config(10), &play(), &run, quiet()).unwrap();
    let mut changed = idm_config(20);
    changed.train.learning_rate = 1e-2;
    let err = train_idm(
        &changed,
        &play(),
        &run,
        RunOptions {
            on_existing: OnExisting::Resume,
            ..quiet()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("differs"), "{err}");
}

/// Wraps the inverse model's loss and turns it into NaN from the `nan_from`-th call on.
struct NanAfter<'a> {
    inner: IdmTask<'a>,
    calls: Cell<usize>,
    nan_from: usize,
}

impl<'a> TrainTask for NanAfter<'a> {
    type Model = <IdmTask<'a> as TrainTask>::Model;
    type Sample = <IdmTask<'a> as TrainTask>::Sample;
    fn batch_loss(
        &self,
        model: &Self::Model,
        batch: &[&Self::Sample],
        augment: Option<&mut ChaCha8Rng>,
        device: &Device,
    ) -> Tensor<1> {
        let loss = self.inner.batch_loss(model, batch, augment, device);
        let training = device.is_autodiff();
        if training {
            self.calls.set(self.calls.get() + 1);
        }
        match training && self.calls.get() >= self.nan_from {
            true => loss.mul_scalar(f32::NAN),
            false => loss,
        }
    }
}

#[test]
fn a_run_killed_mid_window_resumes_to_the_same_metrics_and_weights() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    let data = play();
    let mut config = idm_config(20);
    config.train.validate_every = 4; // rows at 4, 8, 12, ...; checkpoints at 10, 20
    let (splits, shape) = idm_samples(&[&data[0].dataset], 0.2, 3).unwrap();
    let network = config.resolve(shape.image_size, 4).unwrap();
    let fresh =
        || handoff_learn::nets::seeded_init(network.init(&training_device()), config.train.seed);
    let task = |nan_from| NanAfter {
        inner: IdmTask {
            mask: config.mask,
            shift: config.shift,
            samples: PhantomData,
        },
        calls: Cell::new(0),
        nan_from,
    };
    fn settings(run: &RunDir, resume: bool) -> LoopSettings<'_> {
        LoopSettings {
            run,
            resume,
            progress: false,
            device: training_device(),
        }
    }
    let (whole, killed) = (RunDir::new(whole), RunDir::new(killed));
    for run in [&whole, &killed] {
        std::fs::create_dir_all(run.root()).unwrap();
    }
    let (a, _) = train(
        &task(usize::MAX),
        fresh(),
        &splits,
        &config.train,
        &settings(&whole, false),
    )
    .unwrap();
    // Dies at step 14, after the row at 12 and the checkpoint at 10 (like a kill).
    assert!(train(
        &task(14),
        fresh(),
        &splits,
        &config.train,
        &settings(&killed, false)
    )
    .is_err());
    let (b, _) = train(
        &task(usize::MAX),
        fresh(),
        &splits,
        &config.train,
        &settings(&killed, true),
    )
    .unwrap();
    let rows = |run: &RunDir| {
        rows(run.root())
            .iter()
            .map(|r| (r.step, r.train_loss, r.val_loss))
            .collect::<Vec<_>>()
    };
    assert_eq!(rows(&whole), rows(&killed));
    let input = handoff_learn::data::pair_tensor(
        &[(splits.val[0].first, splits.val[0].second)],
        &config.mask,
        &[handoff_vision::Shift::NONE],
        &inference_device(),
    );
    let out = |m: &handoff_learn::nets::idm::InverseModel| {
        m.valid()
            .forward(input.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(out(&a), out(&b));
}

#[test]
fn nan_loss_stops_the_run_with_a_clear_error_and_keeps_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("nan");
    std::fs::create_dir_all(&run).unwrap();
    let data = play();
    let config = idm_config(30);
    let (splits, shape) = idm_samples(&[&data[0].dataset], 0.2, 3).unwrap();
    let device = training_device();
    let model = config.resolve(shape.image_size, 4).unwrap().init(&device);
    let task = NanAfter {
        inner: IdmTask {
            mask: config.mask,
            shift: config.shift,
            samples: PhantomData,
        },
        calls: Cell::new(0),
        nan_from: 15,
    };
    let run = RunDir::new(run);
    let settings = LoopSettings {
        run: &run,
        resume: false,
        progress: false,
        device,
    };
    let err = train(&task, model, &splits, &config.train, &settings).unwrap_err();
    match &err {
        LearnError::NonFiniteLoss {
            step, checkpoint, ..
        } => {
            assert_eq!(*step, 15);
            assert_eq!(checkpoint, "step 10");
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("NaN"), "{err}");
    assert_eq!(run.state(), RunState::Resumable);
}

#[test]
fn labeling_sets_grasp_state_from_previous_prediction_and_reports_quality() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("idm");
    train_idm(&idm_config(30), &play(), &run, quiet()).unwrap();
    let human = dataset(3, 12, 5, Embodiment::Human, EpisodeKind::Demo);
    let Labeling {
        labeled, report, ..
    } = label(&run, &human).unwrap();
    for episode in &labeled.episodes {
        assert_eq!(episode.steps.len(), 12);
        let actions: Vec<Action> = episode.steps.iter().map(|s| s.action.unwrap()).collect();
        assert_eq!(
            actions[11], actions[10],
            "last frame repeats the last label"
        );
        assert_eq!(episode.steps[0].observation.grasp_state, 1.0);
        for t in 1..12 {
            let expected = if actions[t - 1].gripper < 0.0 {
                -1.0
            } else {
                1.0
            };
            assert_eq!(episode.steps[t].observation.grasp_state, expected);
        }
        assert!(actions
            .iter()
            .all(|a| a.to_vec().iter().all(|v| (-1.0..=1.0).contains(v))));
    }
    let report = report.unwrap();
    assert_eq!(report.steps, 3 * 11);
    assert_eq!(report.l1_per_dim.len(), 4);
    assert!((0.0..=1.0).contains(&report.gripper_accuracy));
    assert_eq!(
        report.by_variant.iter().map(|v| v.steps).sum::<usize>(),
        report.steps
    );
    let weighted: f32 = report
        .by_variant
        .iter()
        .map(|v| v.gripper_accuracy * v.steps as f32)
        .sum();
    assert!((weighted / report.steps as f32 - report.gripper_accuracy).abs() < 1e-5);
    let written = write_label_report(&dir.path().join("report"), &report, &labeled).unwrap();
    assert_eq!(written.len(), 4);
    assert!(written.iter().all(|p| p.exists()));
}

#[test]
fn an_inverse_model_is_checked_against_recorded_actions_as_labels_are_against_true_ones() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("idm");
    let play = play();
    train_idm(&idm_config(30), &play, &run, quiet()).unwrap();
    let robot = dataset(3, 12, 5, Embodiment::Robot, EpisodeKind::Demo);
    let demos = InputDataset::new(dir.path().join("robot_demos"), robot.clone());
    let check = check_inverse_model(&run, demos.clone()).unwrap();
    assert_eq!((check.seen_episodes, check.episodes), (0, 3));
    assert_eq!(check.other_tasks, None, "the same task as its play");
    let mut elsewhere = demos.clone();
    elsewhere.dataset.info.task = "circle".into();
    let other = check_inverse_model(&run, elsewhere).unwrap().other_tasks;
    assert_eq!(other, Some(vec!["square".to_string()]));
    // The same frames as a person's video whose true actions are the recorded ones.
    let mut human = robot.clone();
    human.info.embodiment = Embodiment::Human;
    for step in human.episodes.iter_mut().flat_map(|e| e.steps.iter_mut()) {
        step.true_action = step.action.take();
    }
    let labeled = label(&run, &human).unwrap();
    assert_eq!(check.report, labeled.report);
    assert_eq!(check.report.as_ref().unwrap().steps, 3 * 11);
    let recorded: Vec<_> = robot.episodes[0].steps.iter().map(|s| s.action).collect();
    let truth: Vec<_> = check.labeled.episodes[0]
        .steps
        .iter()
        .map(|s| s.true_action)
        .collect();
    assert_eq!(recorded, truth);
    // The play it trained on is named as such, however its folder is spelled.
    let spelled = InputDataset::new("./memory/play", play[0].dataset.clone());
    let all = play[0].dataset.episodes.len();
    assert_eq!(
        check_inverse_model(&run, spelled).unwrap().seen_episodes,
        all
    );
    // And so is a copy elsewhere, or one of its episodes among others, by their frames.
    let copied = InputDataset::new(dir.path().join("copy"), play[0].dataset.clone());
    assert_eq!(
        check_inverse_model(&run, copied).unwrap().seen_episodes,
        all
    );
    let mut mixed = demos.clone();
    let episode = play[0].dataset.episodes[1].clone();
    mixed.dataset.episodes.push(episode);
    let check_mixed = check_inverse_model(&run, mixed).unwrap();
    assert_eq!((check_mixed.seen_episodes, check_mixed.episodes), (1, 4));
    // A step with no recorded action (other than an episode's last) is refused by name.
    let mut gap = robot.clone();
    gap.episodes[1].steps[4].action = None;
    let err = check_inverse_model(&run, InputDataset::new("gap", gap)).unwrap_err();
    assert!(err.to_string().contains("episode 1, step 4"), "{err}");
    let mut last = robot;
    last.episodes[1].steps[11].action = None;
    assert!(check_inverse_model(&run, InputDataset::new("last", last)).is_ok());
}

/// A one-dimensional toy environment: progress on every step whose x command is positive,
/// success at `goal`. It records what it was sent, so a test can replay the rollout by hand.
struct CountingEnv {
    progress: usize,
    goal: usize,
    previous: Option<Action>,
    received: Vec<Action>,
}

impl CountingEnv {
    fn new(goal: usize) -> Self {
        CountingEnv {
            progress: 0,
            goal,
            previous: None,
            received: Vec::new(),
        }
    }
}

impl Env for CountingEnv {
    type Error = std::io::Error;
    fn action_space(&self) -> ActionSpace {
        ActionSpace::Position
    }
    fn reset(&mut self, _seed: u64) -> std::result::Result<Observation, Self::Error> {
        self.progress = 0;
        self.previous = None;
        Ok(self.observation())
    }
    fn step(&mut self, action: &Action) -> std::result::Result<StepOutcome, Self::Error> {
        self.progress += usize::from(action.delta_position[0] > 0.0);
        self.previous = Some(*action);
        self.received.push(*action);
        Ok(StepOutcome {
            observation: self.observation(),
            success: self.success(),
        })
    }
    fn success(&self) -> bool {
        self.progress >= self.goal
    }
}

impl CountingEnv {
    fn observation(&self) -> Observation {
        let frame = dataset(
            1,
            1,
            self.progress as u64,
            Embodiment::Robot,
            EpisodeKind::Demo,
        )
        .episodes[0]
            .steps[0]
            .observation
            .image
            .clone();
        Observation {
            image: frame,
            grasp_state: handoff_core::grasp_state_from_previous(self.previous.as_ref()),
        }
    }
}

/// The rollout `evaluate` should produce, stepped by hand: (success, steps, actions).
fn replay(policy: &mut TrainedPolicy, goal: usize, horizon: usize) -> (bool, usize, Vec<Action>) {
    let mut env = CountingEnv::new(goal);
    let mut observation = env.reset(0).unwrap();
    let mut actions = Vec::new();
    for step in 1..=horizon {
        let action = handoff_core::Policy::act(policy, &observation).unwrap();
        actions.push(action);
        let outcome = env.step(&action).unwrap();
        if outcome.success {
            return (true, step, actions);
        }
        observation = outcome.observation;
    }
    (false, horizon, actions)
}

#[test]
fn bc_weights_load_back_identically_and_the_policy_runs_in_an_env() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("bc");
    let demos = dataset(6, 20, 2, Embodiment::Robot, EpisodeKind::Demo);
    let data = [InputDataset::new("memory/demos", demos.clone())];
    let summary = train_bc(&bc_config(30), &data, &run, quiet())
        .unwrap()
        .into_summary();
    assert!(summary.final_train_loss.is_finite());
    let mut policy = TrainedPolicy::load(&run).unwrap();
    assert_eq!(policy.trained_tasks(), Some(vec!["square"]));
    // The final checkpoint holds the same weights in burn's own format.
    let config = policy.card().policy.clone().unwrap();
    let device = inference_device();
    let reference: BcPolicyNet = config
        .init(&device)
        .try_load_file(RunDir::new(&run).checkpoint().model())
        .unwrap()
        .valid();
    let observations: Vec<&Observation> = demos.episodes[0]
        .steps
        .iter()
        .take(5)
        .map(|s| &s.observation)
        .collect();
    let loaded = policy.means(&observations).unwrap();
    let frames: Vec<_> = observations.iter().map(|o| &o.image).collect();
    let shifts = vec![handoff_vision::Shift::NONE; frames.len()];
    let images = handoff_learn::data::image_tensor(&frames, &policy.card().mask, &shifts, &device);
    let grasp: Vec<[f32; 1]> = observations.iter().map(|o| [o.grasp_state]).collect();
    let rows: Vec<&[f32]> = grasp.iter().map(|g| g.as_slice()).collect();
    let grasp = handoff_learn::data::rows_tensor(&rows, 1, &device);
    let expected = handoff_learn::data::tensor_rows(reference.forward(images, grasp).mean).unwrap();
    assert_eq!(loaded, expected);
    // `evaluate` must do exactly what stepping the env by hand with the policy does.
    let (goal, horizon) = (3, 10);
    let (success, steps, actions) = replay(&mut policy, goal, horizon);
    let mut env = CountingEnv::new(goal);
    let rollouts = evaluate(&mut env, &mut policy, &[0, 1], horizon, true).unwrap();
    assert_eq!(rollouts.len(), 2);
    for r in &rollouts {
        assert_eq!((r.success, r.steps), (success, steps));
        assert_eq!(r.frames.as_ref().unwrap().len(), steps + 1);
    }
    assert_eq!(env.received, [actions.clone(), actions].concat());
    assert!(env
        .received
        .iter()
        .all(|a| a.gripper == 1.0 || a.gripper == -1.0));
}

#[test]
fn no_grasp_state_ablation_trains() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = bc_config(5);
    config.network.grasp_state = false;
    let demos = dataset(3, 10, 4, Embodiment::Robot, EpisodeKind::Demo);
    let data = [InputDataset::new("memory/demos", demos)];
    train_bc(&config, &data, &dir.path().join("ng"), quiet()).unwrap();
    let card = ModelCard::read(&dir.path().join("ng"), ModelKind::BcPolicy).unwrap();
    assert!(!card.policy.unwrap().grasp_state);
}

#[test]
fn a_weight_average_is_what_is_saved_and_resumes_identically() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dataset(6, 20, 2, Embodiment::Robot, EpisodeKind::Demo);
    let data = [InputDataset::new("memory/demos", demos)];
    let mut config = bc_config(20);
    config.train.ema_decay = Some(0.9);
    let run = |name: &str, steps: Option<usize>, on_existing: OnExisting| {
        let opts = RunOptions {
            steps_override: steps,
            on_existing,
            ..quiet()
        };
        let path = dir.path().join(name);
        train_bc(&config, &data, &path, opts).unwrap();
        std::fs::read(RunDir::new(&path).weights()).unwrap()
    };
    let whole = run("whole", None, OnExisting::Refuse);
    run("split", Some(10), OnExisting::Refuse);
    let resumed = run("split", None, OnExisting::Resume);
    assert!(whole == resumed, "the resumed average differs");
    assert!(RunDir::new(dir.path().join("split"))
        .checkpoint()
        .dir()
        .join("ema.bpk")
        .exists());
    // The last step's weights are not what the run saved.
    let plain = dir.path().join("plain");
    train_bc(&bc_config(20), &data, &plain, quiet()).unwrap();
    assert!(std::fs::read(RunDir::new(&plain).weights()).unwrap() != whole);
}

#[test]
fn matching_the_robot_pace_scales_each_human_demo_and_nothing_else() {
    use handoff_learn::config::HumanPace;
    use handoff_learn::data::{bc_samples_paced, Pacing};
    // Robot demos at 0.8; human episodes at 0.4 and 0.2 (every third human step a pause, which
    // is no slower a move and must not count), and one that never moves.
    let with_actions = |embodiment: Embodiment, speeds: &[f32]| {
        let mut d = dataset(speeds.len(), 6, 1, Embodiment::Robot, EpisodeKind::Demo);
        d.info.embodiment = embodiment;
        for (episode, &x) in d.episodes.iter_mut().zip(speeds) {
            for (t, step) in episode.steps.iter_mut().enumerate() {
                let human = embodiment == Embodiment::Human;
                let x = if human && t % 3 == 0 { 0.0 } else { x };
                step.action = Some(Action::position([x, -0.5 * x, 0.0], 1.0));
            }
        }
        d
    };
    let robot = with_actions(Embodiment::Robot, &[0.8, 0.8]);
    let human = with_actions(Embodiment::Human, &[0.4, 0.2, 0.0]);
    let pacing = Pacing::of(&[&robot, &human]).unwrap();
    assert!((pacing.robot_speed - 0.8).abs() < 1e-6);
    assert_eq!(pacing.factor(0, 0), None);
    assert!((pacing.factor(1, 0).unwrap() - 2.0).abs() < 1e-6);
    assert!((pacing.factor(1, 1).unwrap() - 4.0).abs() < 1e-6);
    assert_eq!(pacing.factor(1, 2), None);
    let (splits, _) = bc_samples_paced(&[&robot, &human], 0.0, 0, HumanPace::MatchRobot).unwrap();
    let note = splits.warnings.join(" ");
    assert!(note.contains("2 episodes, factors 2.00-4.00"), "{note}");
    // Robot motion as recorded; both people's at the robot's pace, pauses still pauses.
    let xs: Vec<f32> = splits.train.iter().map(|s| s.action[0]).collect();
    assert!(xs.iter().all(|&x| x == 0.8 || x == 0.0), "{xs:?}");
    assert_eq!(xs.iter().filter(|&&x| x == 0.8).count(), 12 + 8);
    // Without robot demos there is no pace to match: the labels stay, and the run says so.
    let (alone, _) = bc_samples_paced(&[&human], 0.0, 0, HumanPace::MatchRobot).unwrap();
    assert!(alone.train.iter().all(|s| s.action[0] <= 0.4));
    assert!(alone.warnings.iter().any(|w| w.contains("left the labels")));
    // Without human data there is nothing to say.
    let (robot_only, _) = bc_samples_paced(&[&robot], 0.0, 0, HumanPace::MatchRobot).unwrap();
    assert!(robot_only.warnings.is_empty());
}
