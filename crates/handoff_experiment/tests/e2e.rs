//! The whole pipeline at toy size: collect → train inverse model → label → train every BC
//! method → evaluate → report; then a re-run that does no work, a re-run after one method's
//! output is deleted that redoes only that method, and one after a policy's weights are deleted
//! that trains and evaluates that policy again.
use handoff_experiment::{run_experiment, ExperimentSpec, Method};
use std::path::Path;

fn spec_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/toy.toml")
}

#[test]
fn toy_experiment_runs_end_to_end_and_caches() {
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let path = spec_path();
    let plan = ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &mut catalog)
        .unwrap();
    let out = tempfile::tempdir().unwrap();
    let first = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert!(first.cached.is_empty(), "{:?}", first.cached);
    let table = &first.report.tables[0];
    let paper: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| !m.is_diagnostic())
        .collect();
    assert_eq!(
        table.methods, paper,
        "the main table holds the paper's methods only"
    );
    assert_eq!(table.rows.len(), 3, "white + two human variants");
    let diagnostics = &first.report.diagnostics[0];
    assert_eq!(
        diagnostics.methods,
        [
            Method::OursTrueLabels,
            Method::RobotAllVariants,
            Method::HumanOnly,
            Method::HumanTrueLabels,
            Method::OursPersonPace
        ]
    );
    let rows = |t: &handoff_experiment::report::TaskTable| -> Vec<String> {
        t.rows.iter().map(|r| r.0.clone()).collect()
    };
    assert_eq!(rows(diagnostics), rows(table), "the same per-variant rows");
    assert!(table
        .rows
        .iter()
        .chain(&diagnostics.rows)
        .all(|(_, rates)| rates.iter().all(|r| r.n == 1)));
    for stage in [
        "collect cube_grasping robot_all_variants",
        "label human demos cube_grasping (true labels)",
        "train CycleGAN cube_grasping",
        "translate human demos cube_grasping (CycleGAN)",
        "label translated human demos cube_grasping (unmasked)",
        "check inverse model cube_grasping (masked) on the robot demos",
        "check inverse model cube_grasping (unmasked) on the robot demos",
    ] {
        assert!(
            first.ran.iter().any(|s| s == stage),
            "{stage}: {:?}",
            first.ran
        );
    }
    for name in ["report.md", "report.html", "bar_plot.svg", "rollouts.json"] {
        assert!(out.path().join(name).is_file(), "{name}");
    }
    let records: Vec<handoff_experiment::report::RolloutRecord> =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("rollouts.json")).unwrap())
            .unwrap();
    assert_eq!(records.len(), Method::ALL.len() * 3);
    // Every rollout kept as a GIF has its action trace beside it.
    let kept: Vec<_> = records.iter().filter(|r| r.gif.is_some()).collect();
    assert!(!kept.is_empty());
    for r in kept {
        let trace = r
            .action_trace
            .as_deref()
            .expect("an action trace beside the GIF");
        assert!(trace.ends_with("_actions.png"), "{trace}");
        assert!(out.path().join(trace).is_file(), "{trace}");
    }
    assert!(records
        .iter()
        .all(|r| r.gif.is_some() == r.action_trace.is_some()));
    let md = std::fs::read_to_string(out.path().join("report.md")).unwrap();
    let (paper, diagnostic) = md
        .split_once("## Diagnostics (simulator ground truth)")
        .expect("report.md has the diagnostics table");
    assert!(paper.contains("robot + human w/ mask (ours)"));
    for m in &diagnostics.methods {
        assert!(
            !paper.contains(m.label()),
            "{} in the paper's table",
            m.label()
        );
        assert!(diagnostic.contains(m.label()), "{}", m.label());
    }
    let html = std::fs::read_to_string(out.path().join("report.html")).unwrap();
    assert!(html.contains("<h2>Diagnostics (simulator ground truth)</h2>"));
    assert!(md.contains("## CycleGAN translations"));
    assert!(md.contains("translated/cube_grasping/translations.png"));
    assert!(md.contains("| cube_grasping | cyclegan-translated (unmasked) |"));
    assert!(md.contains("| cube_grasping | masked, robot demos' own actions |"));
    assert!(out
        .path()
        .join("checked/cube_grasping/masked/label_report.json")
        .is_file());
    assert!(out
        .path()
        .join("translated/cube_grasping/translations.png")
        .is_file());
    // bar chart; a loss curve per inverse model (2), the CycleGAN and each policy; 3 × 4
    // label-trace components (masked, unmasked, translated)
    let charts = 1 + 2 + 1 + Method::ALL.len() + 3 * 4;
    assert_eq!(
        html.matches("<svg").count(),
        charts,
        "one inline SVG per chart"
    );
    assert!(html.contains("data:image/gif;base64,"));
    assert!(
        html.contains("data:image/png;base64,"),
        "the translation sheet is inlined"
    );
    assert_eq!(
        html.matches("data:image/png;base64,").count(),
        1 + 2,
        "the translation sheet and the two robot-demo checks' traces"
    );
    let kind = handoff_core::output::OutputKind::of(out.path()).unwrap();
    assert_eq!(kind, Some(handoff_core::output::OutputKind::Experiment));

    let again = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert!(again.ran.is_empty(), "re-run did work: {:?}", again.ran);
    // A run from the cache still states what the stages cost when they ran.
    assert!(first.report.stage_seconds > 0.0);
    assert_eq!(again.report.stage_seconds, first.report.stage_seconds);

    std::fs::remove_dir_all(
        out.path()
            .join("bc/cube_grasping")
            .join(Method::NoGraspState.key()),
    )
    .unwrap();
    let third = run_experiment(&plan, &catalog, out.path()).unwrap();
    assert_eq!(third.ran.len(), 2, "{:?}", third.ran);
    assert!(
        third.ran.iter().all(|s| s.contains("no grasp state")),
        "{:?}",
        third.ran
    );

    let ours = out.path().join("bc/cube_grasping").join(Method::Ours.key());
    std::fs::remove_file(ours.join("model.safetensors")).unwrap();
    let fourth = run_experiment(&plan, &catalog, out.path()).unwrap();
    // Training afresh replaces the run folder, the evaluation inside it included.
    assert_eq!(
        fourth.ran,
        [
            "train BC cube_grasping robot + human w/ mask (ours)",
            "evaluate cube_grasping robot + human w/ mask (ours)"
        ]
    );
    assert!(ours.join("model.safetensors").is_file());
    assert_eq!(fourth.report.tables[0].rows, first.report.tables[0].rows);

    // The variants of an evaluation run in parallel: the records are the ones a single
    // thread gives, in the spec's order.
    let spec = handoff_experiment::eval::EvalSpec {
        task: "cube_grasping".into(),
        variants: rows(table),
        trials: 2,
        seed: 3,
    };
    let on_threads = |threads: usize| {
        let dir = tempfile::tempdir().unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let records = pool
            .install(|| {
                handoff_experiment::eval::rollouts(&catalog, &spec, &ours, dir.path(), dir.path())
            })
            .unwrap();
        (records, dir)
    };
    let (one, _one_dir) = on_threads(1);
    let (two, _two_dir) = on_threads(2);
    assert_eq!(one.len(), 6);
    assert_eq!(one, two);
    let variants: Vec<&str> = two.iter().map(|r| r.variant.as_str()).collect();
    let expected: Vec<&str> = spec.variants.iter().flat_map(|v| [v.as_str(); 2]).collect();
    assert_eq!(variants, expected);
}

fn write_spec(dir: &Path, text: &str) -> std::path::PathBuf {
    for f in ["toy_idm.toml", "toy_bc.toml", "toy_cyclegan.toml"] {
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join(f),
            dir.join(f),
        )
        .unwrap();
    }
    let p = dir.join("spec.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Plans and runs the spec `text` (beside copies of the toy configs) in a temporary folder;
/// returns the folder (keep it alive), the experiment folder and the outcome.
fn run_spec(
    text: &str,
) -> (
    tempfile::TempDir,
    std::path::PathBuf,
    handoff_experiment::Outcome,
) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let catalog = handoff_sim::Catalog::builtin().unwrap();
    let outcome = run_experiment(&plan_of(text), &catalog, &out).unwrap();
    (dir, out, outcome)
}

/// Plans the spec `text` (beside copies of the toy configs, against the builtin tasks).
fn plan_of(text: &str) -> handoff_experiment::Plan {
    let dir = tempfile::tempdir().unwrap();
    let path = write_spec(dir.path(), text);
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &mut catalog)
        .unwrap()
}

fn plan_error(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let path = write_spec(dir.path(), text);
    match ExperimentSpec::from_file(&path).and_then(|s| s.plan(&path, &mut catalog)) {
        Ok(_) => panic!("spec was accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_specs_fail_before_any_work() {
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let e = plan_error(&good.replace("\"human_only\"", "\"cyclegan_typo\""));
    assert!(
        e.contains("spec.toml") && e.contains("cyclegan_typo"),
        "{e}"
    );
    let e = plan_error(
        &good
            .replace("\"green_plate\"]\nhuman", "\"purple_plate\"]\nhuman")
            .replace(
                "human_variants = [\"rainbow_floral\", \"green_plate\"]",
                "human_variants = [\"rainbow_floral\", \"purple_plate\"]",
            ),
    );
    assert!(e.contains("purple_plate") && e.contains("known"), "{e}");
    let e = plan_error(&good.replace("trials = 1\n", ""));
    assert!(e.contains("trials"), "{e}");
    let e = plan_error(&good.replace("task = \"cube_grasping\"", "task = \"juggling\""));
    assert!(e.contains("juggling"), "{e}");
}

#[test]
fn zero_training_steps_fail_before_any_work() {
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let e = plan_error(&good.replace(
        "config = \"toy_idm.toml\"",
        "config = \"toy_idm.toml\"\nsteps = 0",
    ));
    assert!(
        e.contains("idm.steps = 0") && e.contains("train.steps"),
        "{e}"
    );
    let e = plan_error(&good.replace(
        "config = \"toy_bc.toml\"",
        "config = \"toy_bc.toml\"\nsteps = 0",
    ));
    assert!(e.contains("bc.steps = 0"), "{e}");
    let e = plan_error(&good.replace("\"no_mask\", ", "\"no_mask\", \"ours\", "));
    assert!(e.contains("twice"), "{e}");
    let e = plan_error(&good.replace("play_steps = 60", "play_steps = 0"));
    assert!(e.contains("play_steps"), "{e}");
}

#[test]
fn a_folder_that_is_no_experiment_is_refused_before_any_work() {
    let mut catalog = handoff_sim::Catalog::builtin().unwrap();
    let path = spec_path();
    let plan = ExperimentSpec::from_file(&path)
        .unwrap()
        .plan(&path, &mut catalog)
        .unwrap();
    let out = tempfile::tempdir().unwrap();
    std::fs::write(out.path().join("thesis.tex"), "mine").unwrap();
    let e = run_experiment(&plan, &catalog, out.path()).err().unwrap();
    assert!(e.to_string().contains("thesis.tex"), "{e}");
    let entries = std::fs::read_dir(out.path()).unwrap().count();
    assert_eq!(entries, 1, "nothing was written");
}

#[test]
fn a_spec_names_a_task_file_and_its_stages_key_on_the_file_text() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let builtin =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks/cube_grasping.toml");
    let task_text = std::fs::read_to_string(builtin).unwrap().replacen(
        "name = \"cube_grasping\"",
        "name = \"my_grasping\"",
        1,
    );
    std::fs::write(dir.path().join("my_grasping.toml"), &task_text).unwrap();
    let spec = good.replace("task = \"cube_grasping\"", "task = \"my_grasping.toml\"");
    let path = write_spec(dir.path(), &spec);
    let plan_of = |path: &Path| {
        let mut catalog = handoff_sim::Catalog::builtin().unwrap();
        let plan = ExperimentSpec::from_file(path)
            .unwrap()
            .plan(path, &mut catalog)
            .unwrap();
        (plan, catalog)
    };
    let (plan, catalog) = plan_of(&path);
    assert_eq!(plan.tasks[0].task, "my_grasping");
    assert!(catalog.task("my_grasping").is_ok());
    let key = plan.tasks[0]
        .task_file
        .clone()
        .expect("a file task has a key");
    // The builtin task's plan carries none, so its stage keys are what they always were.
    let (builtin_plan, _) = plan_of(&spec_path());
    assert_eq!(builtin_plan.tasks[0].task_file, None);
    // Editing the file changes the key: its collections and evaluations run again.
    std::fs::write(
        dir.path().join("my_grasping.toml"),
        task_text.replacen("min_lift_m = 0.05", "min_lift_m = 0.06", 1),
    )
    .unwrap();
    let (edited, _) = plan_of(&path);
    assert_ne!(edited.tasks[0].task_file.as_ref(), Some(&key));
    // A task file that does not exist is named.
    std::fs::remove_file(dir.path().join("my_grasping.toml")).unwrap();
    let e = plan_error(&spec);
    assert!(e.contains("my_grasping.toml"), "{e}");
}

#[test]
fn a_style_gap_changes_the_human_demos_only_and_is_checked() {
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let with_gap = |gap: &str| {
        good.replace(
            "trials = 1\n",
            &format!("trials = 1\nhuman_style_gap = {gap}\n"),
        )
    };
    let default = plan_of(&good);
    let half = plan_of(&with_gap("0.5"));
    let full = plan_of(&with_gap("1.0"));
    for (d, h) in default.tasks[0]
        .collections
        .iter()
        .zip(&half.tasks[0].collections)
    {
        let human = d.data == handoff_experiment::DataKind::HumanDemos;
        assert_eq!(h.style_gap, human.then_some(0.5), "{:?}", d.data);
        assert_eq!(d.style_gap, None);
    }
    // The explicit default plans the same stages as leaving it out.
    assert_eq!(full.tasks[0].collections, default.tasks[0].collections);
    for bad in ["1.5", "-0.1", "nan"] {
        let e = plan_error(&with_gap(bad));
        assert!(e.contains("human_style_gap"), "{bad}: {e}");
    }
}

#[test]
fn a_play_episode_length_changes_the_play_only_and_is_checked() {
    let good = std::fs::read_to_string(spec_path()).unwrap();
    let with_length = |steps: &str| {
        good.replace(
            "trials = 1\n",
            &format!("trials = 1\nplay_episode_steps = {steps}\n"),
        )
    };
    let default = plan_of(&good);
    let short = plan_of(&with_length("50"));
    for (d, s) in default.tasks[0]
        .collections
        .iter()
        .zip(&short.tasks[0].collections)
    {
        let play = d.data == handoff_experiment::DataKind::Play;
        assert_eq!(
            s.play_episode_steps(),
            if play { 50 } else { 200 },
            "{:?}",
            d.data
        );
        assert_eq!(d.play_episode_steps(), handoff_sim::PLAY_EPISODE_STEPS);
    }
    let e = plan_error(&with_length("0"));
    assert!(e.contains("play_episode_steps"), "{e}");
}

/// A toy task-generalization spec: robot demos that only grasp, human demos that stack.
const TASK_GEN: &str = r#"
name = "toy_task_gen"
seed = 1
methods = ["robot", "ours"]

[idm]
config = "toy_idm.toml"

[bc]
config = "toy_bc.toml"

[[tasks]]
task = "cube_stacking"
robot_subtask = "grasp"
robot_variant = "blue_floral"
robot_demos = 2
human_variants = ["blue_floral"]
human_demos_per_variant = 2
play_variants = ["blue_floral"]
play_steps = 60
trials = 2
"#;

#[test]
fn task_generalization_robot_demos_do_the_subtask_and_the_report_shows_it() {
    let dir = tempfile::tempdir().unwrap();
    let catalog = handoff_sim::Catalog::builtin().unwrap();
    let plan = plan_of(TASK_GEN);
    let tasks: Vec<&str> = plan.tasks[0]
        .collections
        .iter()
        .map(|c| c.task.as_str())
        .collect();
    assert_eq!(
        tasks,
        [
            "cube_stacking.grasp",
            "cube_stacking",
            "cube_stacking",
            "cube_stacking.grasp"
        ],
        "robot demos (and their all-variants twin) grasp; human demos and play do the task"
    );
    let out = dir.path().join("out");
    let outcome = run_experiment(&plan, &catalog, &out).unwrap();
    let info =
        std::fs::read_to_string(out.join("data/cube_stacking/robot_demos/meta/info.json")).unwrap();
    assert!(info.contains("\"task\": \"cube_stacking.grasp\""), "{info}");
    let table = &outcome.report.tables[0];
    let (sub, rates) = table.robot_subtask.as_ref().expect("a subtask row");
    assert_eq!(sub, "grasp");
    assert!(rates.iter().all(|r| r.n == 2), "{rates:?}");
    assert!(table.out_of_distribution.iter().all(|r| r.n == 2));
    let records: Vec<handoff_experiment::report::RolloutRecord> =
        serde_json::from_str(&std::fs::read_to_string(out.join("rollouts.json")).unwrap()).unwrap();
    assert!(records.iter().all(|r| r.subtasks.contains_key("grasp")));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| *grasp (the robot demos' task)* |"), "{md}");

    // Most human demos may begin after the grasp: only their collection's key changes.
    let after = TASK_GEN.replace(
        "robot_subtask = \"grasp\"",
        "robot_subtask = \"grasp\"\nhuman_after_subtask = 0.7",
    );
    let cut = plan_of(&after);
    for (whole, cut) in plan.tasks[0]
        .collections
        .iter()
        .zip(&cut.tasks[0].collections)
    {
        let human = whole.data == handoff_experiment::DataKind::HumanDemos;
        assert_eq!(whole.after_subtask, None);
        assert_eq!(cut.after_subtask, human.then(|| ("grasp".to_string(), 0.7)));
    }
    let e = plan_error(&after.replace("robot_subtask = \"grasp\"\n", ""));
    assert!(e.contains("human_after_subtask needs robot_subtask"), "{e}");
    let e = plan_error(&after.replace("= 0.7", "= 1.7"));
    assert!(e.contains("human_after_subtask 1.7"), "{e}");
    let e = plan_error(&TASK_GEN.replace("robot_subtask = \"grasp\"", "robot_subtask = \"stack\""));
    assert!(e.contains("robot_subtask") && e.contains("grasp"), "{e}");
    let e = plan_error(
        &TASK_GEN
            .replace("cube_stacking", "cube_grasping")
            .replace("blue_floral", "white"),
    );
    assert!(e.contains("robot_subtask") && e.contains("none"), "{e}");
    let tasks = TASK_GEN.split_once("[[tasks]]").unwrap().1;
    let e = plan_error(&format!("{TASK_GEN}\n[[tasks]]{tasks}"));
    assert!(e.contains("cube_stacking is listed twice"), "{e}");
    // An id of its own lets one task appear twice, in folders of their own.
    let twice = format!("{TASK_GEN}\n[[tasks]]\nid = \"stacking_again\"{tasks}");
    let plan = plan_of(&twice);
    let ids: Vec<&str> = plan.tasks.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids, ["cube_stacking", "stacking_again"]);
    assert_eq!(plan.tasks[1].task, "cube_stacking");
    let e = plan_error(&twice.replace("stacking_again", "stacking/again"));
    assert!(e.contains("id \"stacking/again\""), "{e}");
}

/// Cube grasping's play and inverse model serve cube pick-and-place, as in the paper.
const SHARED_PLAY: &str = r#"
name = "toy_shared_play"
seed = 2
methods = ["robot_play", "ours"]

[idm]
config = "toy_idm.toml"

[bc]
config = "toy_bc.toml"

[[tasks]]
task = "cube_grasping"
robot_variant = "white"
robot_demos = 1
human_variants = ["green_plate"]
human_demos_per_variant = 1
play_variants = ["white", "green_plate"]
play_steps = 60
trials = 1

[[tasks]]
task = "cube_pick_and_place"
robot_subtask = "grasp"
play_from = "cube_grasping"
robot_variant = "white"
robot_demos = 1
human_variants = ["white"]
human_demos_per_variant = 1
trials = 1
"#;

#[test]
fn a_task_can_share_an_earlier_tasks_play_and_inverse_model() {
    let (_dir, out, outcome) = run_spec(SHARED_PLAY);
    let ran = |stage: &str| outcome.ran.iter().any(|s| s == stage);
    assert!(
        ran("train inverse model cube_grasping (masked)"),
        "{:?}",
        outcome.ran
    );
    assert!(ran("label human demos cube_pick_and_place (masked)"));
    assert!(!ran("train inverse model cube_pick_and_place (masked)"));
    assert!(!ran("collect cube_pick_and_place play"));
    assert!(!out.join("data/cube_pick_and_place/play").exists());
    use handoff_experiment::report::Labeled::{self, HumanDemos, RobotDemos};
    let labels: Vec<(&str, Labeled)> = outcome
        .report
        .labels
        .iter()
        .map(|l| (l.task.as_str(), l.labeled))
        .collect();
    assert_eq!(
        labels,
        [
            ("cube_grasping", HumanDemos),
            ("cube_grasping", RobotDemos),
            ("cube_pick_and_place", HumanDemos),
            ("cube_pick_and_place", RobotDemos)
        ],
        "the shared inverse model checked on each task's own robot demos"
    );
    assert_eq!(outcome.report.tables.len(), 2);

    let e = plan_error(
        &SHARED_PLAY.replace("play_from = \"cube_grasping\"", "play_from = \"reaching\""),
    );
    assert!(e.contains("play_from") && e.contains("reaching"), "{e}");
    let e = plan_error(&SHARED_PLAY.replace(
        "play_from = \"cube_grasping\"",
        "play_from = \"cube_grasping\"\nplay_steps = 60",
    ));
    assert!(e.contains("remove play_steps"), "{e}");
    let e = plan_error(&SHARED_PLAY.replace("play_from = \"cube_grasping\"\n", ""));
    assert!(e.contains("need play_steps"), "{e}");
}

/// Toy packing at toy size: 6-DoF actions through play, the inverse model, labels and policies.
const SIX_DOF: &str = r#"
name = "toy_six_dof"
seed = 4
methods = ["robot", "ours"]

[idm]
config = "toy_idm.toml"

[bc]
config = "toy_bc.toml"

[[tasks]]
task = "toy_packing"
robot_variant = "black_suit_vampire"
robot_demos = 1
human_variants = ["white_mummy"]
human_demos_per_variant = 1
play_variants = ["black_suit_vampire", "white_mummy", "skull"]
play_steps = 60
eval_variants = ["black_suit_vampire", "santa_claus"]
trials = 1
"#;

#[test]
fn a_six_dof_experiment_runs_end_to_end() {
    let (_dir, out, outcome) = run_spec(SIX_DOF);
    let table = &outcome.report.tables[0];
    assert_eq!(table.rows.len(), 2);
    assert!(table
        .rows
        .iter()
        .all(|(_, rates)| rates.iter().all(|r| r.n == 1)));
    let labels = &outcome.report.labels[0];
    assert_eq!(labels.l1.len(), 7, "x, y, z, roll, pitch, yaw, gripper");
    let model = std::fs::read_to_string(out.join("bc/toy_packing/ours/model.toml")).unwrap();
    assert!(model.contains("position_rotation"), "{model}");
}
