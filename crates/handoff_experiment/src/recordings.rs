//! Experiments on imported recordings: the same inverse model, labeling and BC methods as a
//! simulated experiment, on datasets `handoff import` wrote (real robot demos and play, real
//! forearm videos), with no simulator and so no closed-loop evaluation. Each policy is judged
//! offline instead, by its action error on robot demo episodes held out from training
//! ([`handoff_learn::offline_error`]), and the labels by their statistics next to the play
//! actions the inverse model learned from (real videos carry no true actions), and each inverse
//! model by its labels of the held-out robot demos against the actions they recorded
//! ([`handoff_learn::check_inverse_model`]).
//!
//! ```toml
//! name = "kitchen"
//! seed = 0
//! methods = ["robot", "robot_play", "cyclegan", "ours", "no_mask", "no_grasp_state"]
//! [idm]
//! config = "../idm/cpu.toml"
//! [bc]
//! config = "../bc/cpu.toml"
//! [cyclegan]                           # only with the cyclegan method
//! config = "../cyclegan/cpu.toml"
//! [[recordings]]                       # instead of [[tasks]]
//! task = "cube_grasping"
//! robot_demos = "data/robot_demos"     # paths relative to this file
//! human_demos = "data/forearm_videos"
//! play = "data/robot_play"
//! held_out_fraction = 0.2              # every 5th robot demo episode is held out
//! ```
//!
//! Stages are cached as in a simulated experiment: each folder's `stage.json` holds the key of
//! its inputs, and a dataset's key is a hash of its files, so editing a recording reruns what
//! depends on it.
use crate::error::{ExperimentError, Result};
use crate::layout::ExperimentDir;
use crate::method::{Images, Method, Source};
use crate::report::{round, LabelQuality};
use crate::spec::{read_networks, NetworkSpec, Plan};
use crate::stage::{fnv1a, read_json, write_json, Stage};
use handoff_core::{Dataset, Embodiment, WriteMode};
use handoff_learn::{InputDataset, OfflineError, OnExisting, RunDir, RunOptions, TrainedPolicy};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// An experiment spec naming recordings instead of simulator tasks.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingsSpec {
    /// A name for the experiment.
    pub name: String,
    /// Base seed of the training runs.
    pub seed: u64,
    /// The methods to train and compare (those that need no simulator).
    pub methods: Vec<Method>,
    /// The inverse dynamics model.
    pub idm: NetworkSpec,
    /// The BC policies.
    pub bc: NetworkSpec,
    /// The CycleGAN of the `cyclegan` method (needed only with it).
    #[serde(default)]
    pub cyclegan: Option<NetworkSpec>,
    /// One entry per task.
    pub recordings: Vec<Recordings>,
}

/// The imported datasets of one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recordings {
    /// Task name (free text: no catalog entry is needed).
    pub task: String,
    /// Robot demos (with actions), some held out for the offline evaluation.
    pub robot_demos: PathBuf,
    /// Human videos (no actions), for the methods that label them.
    pub human_demos: Option<PathBuf>,
    /// Robot play, for the inverse model and `robot_play`.
    pub play: Option<PathBuf>,
    /// Fraction of robot demo episodes held out (every `round(1 / f)`-th episode).
    #[serde(default = "fifth")]
    pub held_out_fraction: f64,
}

fn fifth() -> f64 {
    0.2
}

/// Label statistics of one inverse model's labels, beside the play actions it learned from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelStats {
    /// The inverse model's images.
    pub images: Images,
    /// Whether the labeled videos are the CycleGAN's translations.
    #[serde(default)]
    pub translated: bool,
    /// Labeled steps.
    pub steps: usize,
    /// Mean |label| per component except the gripper.
    pub mean_abs_label: Vec<f64>,
    /// Mean |action| per component of the play data.
    pub mean_abs_play: Vec<f64>,
    /// Fraction of labeled steps that close the gripper.
    pub label_close_fraction: f64,
    /// Fraction of play steps that close the gripper.
    pub play_close_fraction: f64,
}

/// One inverse model against the actions the held-out robot demos recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutCheck {
    /// The inverse model's images.
    pub images: Images,
    /// Its labels of the held-out robot demos against their recorded actions.
    pub report: handoff_learn::LabelReport,
}

/// One method's offline result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodResult {
    /// The method.
    pub method: Method,
    /// Its action error on the held-out robot demos.
    pub error: OfflineError,
}

/// One task's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    /// Task name.
    pub task: String,
    /// Robot demo episodes trained on / held out.
    pub robot_episodes: [usize; 2],
    /// Label statistics per inverse model.
    pub labels: Vec<LabelStats>,
    /// Each inverse model on the held-out robot demos (absent in older reports).
    #[serde(default)]
    pub idm_checks: Vec<HeldOutCheck>,
    /// Offline errors per method, in report order.
    pub methods: Vec<MethodResult>,
}

/// The report of a recordings experiment (also `report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordingsReport {
    /// The experiment's name.
    pub name: String,
    /// Per task.
    pub tasks: Vec<TaskResult>,
    /// Wall time of the run.
    pub seconds: f64,
}

/// What ran and what came from the cache.
pub struct RecordingsOutcome {
    /// The report written to the folder.
    pub report: RecordingsReport,
    /// Stages that ran.
    pub ran: Vec<String>,
    /// Stages skipped because their inputs had not changed.
    pub cached: Vec<String>,
}

impl RecordingsSpec {
    /// Whether the TOML file at `path` is a recordings spec (it has `[[recordings]]`).
    pub fn is_recordings_spec(path: &Path) -> Result<bool> {
        let text = read_text(path)?;
        let value: toml::Table =
            toml::from_str(&text).map_err(|e| spec_error(path, e.to_string()))?;
        Ok(value.contains_key("recordings"))
    }

    /// Parses a spec file.
    pub fn from_file(path: &Path) -> Result<RecordingsSpec> {
        toml::from_str(&read_text(path)?).map_err(|e| spec_error(path, e.to_string()))
    }

    /// Reads and validates both training configs and checks the methods against the
    /// recordings, as a run does before any work (the datasets are read when it runs).
    pub fn check(&self, path: &Path) -> Result<()> {
        resolve(self, path).map(|_| ())
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
        path: path.into(),
        source,
    })
}

fn spec_error(path: &Path, reason: String) -> ExperimentError {
    ExperimentError::Spec {
        path: path.into(),
        reason,
    }
}

/// The spec resolved: configs read and validated, paths made absolute, methods checked.
struct Resolved {
    plan: Plan,
    recordings: Vec<Recordings>,
}

fn resolve(spec: &RecordingsSpec, path: &Path) -> Result<Resolved> {
    let bad = |reason: String| spec_error(path, reason);
    let base = path.parent().unwrap_or(Path::new("."));
    let (idm, bc) = read_networks(base, &spec.idm, &spec.bc).map_err(bad)?;
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| spec.methods.contains(m))
        .collect();
    if methods.is_empty() || spec.recordings.is_empty() {
        return Err(bad("`methods` and `recordings` must not be empty".into()));
    }
    for m in &methods {
        let sim_only = m
            .recipe()
            .sources
            .iter()
            .any(|s| matches!(s, Source::TrueLabeledHuman | Source::RobotAllVariants));
        if sim_only {
            return Err(bad(format!(
                "method {} needs the simulator's ground truth or variants; recordings have neither",
                m.key()
            )));
        }
    }
    let recordings = spec
        .recordings
        .iter()
        .map(|r| resolve_recordings(r, base, &methods).map_err(bad))
        .collect::<Result<_>>()?;
    let cyclegan = read_cyclegan_for(spec.cyclegan.as_ref(), &methods, base).map_err(bad)?;
    let plan = Plan {
        name: spec.name.clone(),
        seed: spec.seed,
        methods,
        idm,
        bc,
        cyclegan,
        tasks: vec![],
    };
    Ok(Resolved { plan, recordings })
}

fn resolve_recordings(
    r: &Recordings,
    base: &Path,
    methods: &[Method],
) -> std::result::Result<Recordings, String> {
    let uses = |f: fn(&Source) -> bool| methods.iter().any(|m| m.recipe().sources.iter().any(f));
    let labels = uses(|s| matches!(s, Source::LabeledHuman(_) | Source::TranslatedHuman));
    let play = labels || uses(|s| matches!(s, Source::Play));
    if labels && r.human_demos.is_none() {
        return Err(format!(
            "recordings {}: the methods that label human videos need `human_demos`",
            r.task
        ));
    }
    if play && r.play.is_none() {
        return Err(format!(
            "recordings {}: the inverse model and robot_play need `play`",
            r.task
        ));
    }
    if !(r.held_out_fraction > 0.0 && r.held_out_fraction < 1.0) {
        return Err(format!(
            "recordings {}: held_out_fraction must lie in (0, 1)",
            r.task
        ));
    }
    Ok(Recordings {
        robot_demos: base.join(&r.robot_demos),
        human_demos: r.human_demos.as_ref().map(|p| base.join(p)),
        play: r.play.as_ref().map(|p| base.join(p)),
        ..r.clone()
    })
}

/// Runs (or resumes) the recordings experiment of the spec at `path` in `out`.
pub fn run_recordings(spec: &RecordingsSpec, path: &Path, out: &Path) -> Result<RecordingsOutcome> {
    let started = Instant::now();
    let resolved = resolve(spec, path)?;
    let dir = ExperimentDir::new(out);
    let _lock = dir.claim()?;
    let mut log = Log::default();
    let mut tasks = Vec::new();
    for r in &resolved.recordings {
        tasks.push(run_task(&resolved.plan, r, &dir, &mut log)?);
    }
    let report = RecordingsReport {
        name: spec.name.clone(),
        tasks,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_json(&dir.file("report.json"), &report)?;
    handoff_core::media::write_atomic(&dir.file("report.md"), markdown(&report).as_bytes())?;
    Ok(RecordingsOutcome {
        report,
        ran: log.ran,
        cached: log.cached,
    })
}

#[derive(Default)]
struct Log {
    ran: Vec<String>,
    cached: Vec<String>,
}

/// Runs `work` in `stage` unless it is already done with these inputs.
fn run_stage(
    log: &mut Log,
    name: String,
    stage: (Stage, serde_json::Value),
    work: impl FnOnce(&Path) -> Result<()>,
) -> Result<Stage> {
    let (stage, inputs) = stage;
    if stage.is_done() {
        log.cached.push(name);
        return Ok(stage);
    }
    eprintln!("▶ {name}");
    let t = Instant::now();
    stage.mark_started()?;
    work(&stage.dir)?;
    stage.mark_done(inputs, t.elapsed().as_secs_f64())?;
    eprintln!("✔ {name} ({:.0} s)", t.elapsed().as_secs_f64());
    log.ran.push(name);
    Ok(stage)
}

/// The split stage's folder holds `train/` and `held_out/`.
const SPLIT_OUTPUTS: &[&str] = &[
    "train/meta/info.json",
    "train/data",
    "held_out/meta/info.json",
    "held_out/data",
];
const LABEL_OUTPUTS: &[&str] = &["dataset/meta/info.json", "dataset/data", LABEL_STATS_FILE];
const OFFLINE_OUTPUTS: &[&str] = &[OFFLINE_FILE];
const LABEL_STATS_FILE: &str = "label_stats.json";
use crate::jobs::{check_idm, CHECK_OUTPUTS, TRANSLATE_OUTPUTS};
const OFFLINE_FILE: &str = "offline.json";

fn options() -> RunOptions {
    RunOptions {
        on_existing: OnExisting::Overwrite,
        steps_override: None,
        progress: false,
    }
}

fn run_task(plan: &Plan, r: &Recordings, dir: &ExperimentDir, log: &mut Log) -> Result<TaskResult> {
    let task = r.task.as_str();
    let robot_key = dataset_key(&r.robot_demos)?;
    let split_inputs = (&robot_key, r.held_out_fraction);
    let split_dir = dir.robot_split(task);
    let (train_dir, held_dir) = (split_dir.join("train"), split_dir.join("held_out"));
    let split = run_stage(
        log,
        format!("{task}: split robot demos"),
        Stage::new(split_dir.clone(), &split_inputs, SPLIT_OUTPUTS)?,
        |_| split_robot_demos(&r.robot_demos, r.held_out_fraction, &train_dir, &held_dir),
    )?;
    let play_key = r.play.as_deref().map(dataset_key).transpose()?;
    let human_key = r.human_demos.as_deref().map(dataset_key).transpose()?;
    let mut labels = Vec::new();
    let mut labeled: Vec<(Images, Stage)> = Vec::new();
    let mut idms: Vec<(Images, Stage)> = Vec::new();
    let mut idm_checks = Vec::new();
    for images in plan.idm_images() {
        let (play, human) = (
            r.play.as_deref().expect("checked"),
            r.human_demos.as_deref().expect("checked"),
        );
        let config = plan.idm_config(images);
        let idm_inputs = (&config, &play_key, plan.seed);
        let idm = run_stage(
            log,
            format!("{task}: inverse model ({})", images.name()),
            Stage::new(dir.idm(task, images), &idm_inputs, RunDir::FINISHED_OUTPUTS)?,
            |out| {
                handoff_learn::train_idm(&config, &[InputDataset::read(play)?], out, options())?;
                Ok(())
            },
        )?;
        let label_inputs = (&idm.key, &human_key);
        let stage = run_stage(
            log,
            format!("{task}: label human videos ({})", images.name()),
            Stage::new(dir.labels(task, images), &label_inputs, LABEL_OUTPUTS)?,
            |out| label(&idm.dir, human, play, (images, false), out),
        )?;
        labels.push(read_json::<LabelStats>(&stage.path(LABEL_STATS_FILE))?);
        labeled.push((images, stage));
        let check = run_stage(
            log,
            format!(
                "{task}: check inverse model ({}) on the held-out robot demos",
                images.name()
            ),
            Stage::new(
                dir.idm_check(task, images),
                &(&idm.key, &split.key),
                CHECK_OUTPUTS,
            )?,
            |out| check_idm(&idm.dir, &held_dir, out),
        )?;
        let files = handoff_learn::LabelReportFiles::new(&check.dir);
        idm_checks.push(HeldOutCheck {
            images,
            report: read_json(&files.report())?,
        });
        idms.push((images, idm));
    }
    let translated = match &plan.cyclegan {
        Some(config) if plan.uses_cyclegan() => {
            let idm = &idms
                .iter()
                .find(|(i, _)| *i == Images::Unmasked)
                .expect("planned")
                .1;
            let (play, human) = (
                r.play.as_deref().expect("checked"),
                r.human_demos.as_deref().expect("checked"),
            );
            let stage = translate_and_label(log, task, config, (play, human), idm, dir)?;
            labels.push(read_json::<LabelStats>(&stage.path(LABEL_STATS_FILE))?);
            Some(stage)
        }
        _ => None,
    };
    let held_out = Dataset::read(&held_dir)?;
    let mut methods = Vec::new();
    for &m in &plan.methods {
        let mut keys = Vec::new();
        let mut data = Vec::new();
        for source in m.recipe().sources {
            let (key, path) = match source {
                Source::RobotDemos => (split.key.clone(), train_dir.clone()),
                Source::Play => (
                    play_key.clone().expect("checked"),
                    r.play.clone().expect("checked"),
                ),
                Source::LabeledHuman(i) => {
                    let stage = &labeled
                        .iter()
                        .find(|(images, _)| images == i)
                        .expect("planned")
                        .1;
                    (stage.key.clone(), stage.dir.join("dataset"))
                }
                Source::TranslatedHuman => {
                    let stage = translated.as_ref().expect("planned");
                    (stage.key.clone(), stage.dir.join("dataset"))
                }
                Source::TrueLabeledHuman | Source::RobotAllVariants => {
                    unreachable!("refused when resolving")
                }
            };
            keys.push(key);
            data.push(path);
        }
        let config = plan.bc_config(m);
        let bc = run_stage(
            log,
            format!("{task}: BC {}", m.label()),
            Stage::new(
                dir.bc(task, m),
                &(&config, &keys, plan.seed),
                RunDir::FINISHED_OUTPUTS,
            )?,
            |out| {
                let inputs = data
                    .iter()
                    .map(InputDataset::read)
                    .collect::<handoff_learn::Result<Vec<_>>>()?;
                handoff_learn::train_bc(&config, &inputs, out, options())?;
                Ok(())
            },
        )?;
        let offline = run_stage(
            log,
            format!("{task}: offline error {}", m.label()),
            Stage::new(dir.eval(task, m), &(&bc.key, &split.key), OFFLINE_OUTPUTS)?,
            |out| evaluate_offline(&bc.dir, &held_out, out),
        )?;
        methods.push(MethodResult {
            method: m,
            error: read_json(&offline.path(OFFLINE_FILE))?,
        });
    }
    let train = Dataset::read(&train_dir)?.episodes.len();
    Ok(TaskResult {
        task: task.into(),
        robot_episodes: [train, held_out.episodes.len()],
        labels,
        idm_checks,
        methods,
    })
}

/// A dataset's key: FNV-1a over its files' relative paths and bytes, in path order.
pub fn dataset_key(root: &Path) -> Result<String> {
    let mut files = Vec::new();
    collect_files(root, root, &mut files)?;
    files.sort();
    let mut digest = String::new();
    for rel in files {
        let path = root.join(&rel);
        let bytes = std::fs::read(&path).map_err(|source| ExperimentError::Io {
            path: path.clone(),
            source,
        })?;
        digest.push_str(&format!("{}:{:016x};", rel.display(), fnv1a(&bytes)));
    }
    Ok(format!("{:016x}", fnv1a(digest.as_bytes())))
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let io = |source| ExperimentError::Io {
        path: dir.into(),
        source,
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().starts_with('.'))
            .unwrap_or(false);
        if name {
            continue;
        }
        if path.is_dir() {
            collect_files(root, &path, out)?;
        } else {
            out.push(path.strip_prefix(root).unwrap_or(&path).to_path_buf());
        }
    }
    Ok(())
}

/// Every `k`-th robot demo episode (`k = round(1 / fraction)`, at least one) goes to
/// `held_out`, the rest to `train`.
fn split_robot_demos(source: &Path, fraction: f64, train: &Path, held_out: &Path) -> Result<()> {
    let ds = Dataset::read(source)?;
    if ds.info.embodiment != Embodiment::Robot || !ds.has_actions() {
        return Err(spec_error(
            source,
            "robot_demos must be robot data with actions".into(),
        ));
    }
    let n = ds.episodes.len();
    if n < 2 {
        return Err(spec_error(
            source,
            format!("{n} robot demo episode(s): at least 2 are needed to hold one out"),
        ));
    }
    let k = ((1.0 / fraction).round() as usize).clamp(2, n);
    let part = |held: bool| Dataset {
        info: ds.info.clone(),
        episodes: (ds.episodes.iter().enumerate())
            .filter(|(i, _)| (i % k == k - 1) == held)
            .map(|(_, e)| e.clone())
            .collect(),
    };
    part(true).write(held_out, WriteMode::Overwrite)?;
    part(false).write(train, WriteMode::Overwrite)?;
    Ok(())
}

/// Labels `human` with the inverse model `idm` (on `images`) into `out` with its statistics;
/// `translated`: the videos are the CycleGAN's translations.
fn label(
    idm: &Path,
    human: &Path,
    play: &Path,
    (images, translated): (Images, bool),
    out: &Path,
) -> Result<()> {
    let human = Dataset::read(human)?;
    let labeling = handoff_learn::label(idm, &human)?;
    labeling
        .labeled
        .write(&out.join("dataset"), WriteMode::Overwrite)?;
    let play = Dataset::read(play)?;
    let stats = LabelStats {
        translated,
        ..label_stats(images, &labeling.labeled, &play)
    };
    write_json(&out.join(LABEL_STATS_FILE), &stats)
}

/// The CycleGAN's stages of one task: train it on play and the human videos, translate the
/// videos (with the contact sheet), label the translations with the unmasked inverse model
/// `idm`; returns the labeling stage.
fn translate_and_label(
    log: &mut Log,
    task: &str,
    config: &handoff_learn::CycleGanTrainConfig,
    (play, human): (&Path, &Path),
    idm: &Stage,
    dir: &ExperimentDir,
) -> Result<Stage> {
    let (play_key, human_key) = (dataset_key(play)?, dataset_key(human)?);
    let cyclegan = run_stage(
        log,
        format!("{task}: CycleGAN"),
        Stage::new(
            dir.cyclegan(task),
            &(config, &play_key, &human_key),
            RunDir::FINISHED_OUTPUTS,
        )?,
        |out| {
            let data = [InputDataset::read(play)?, InputDataset::read(human)?];
            handoff_learn::train_cyclegan(config, &data, out, options())?;
            Ok(())
        },
    )?;
    let (translated, sheet) = (dir.translated_dataset(task), dir.translation_sheet(task));
    let translation = run_stage(
        log,
        format!("{task}: translate human videos (CycleGAN)"),
        Stage::new(
            dir.translated(task),
            &(&cyclegan.key, &human_key),
            TRANSLATE_OUTPUTS,
        )?,
        |_| crate::jobs::translate(&cyclegan.dir, human, &translated, &sheet),
    )?;
    run_stage(
        log,
        format!("{task}: label translated human videos (unmasked)"),
        Stage::new(
            dir.translated_labels(task),
            &(&idm.key, &translation.key),
            LABEL_OUTPUTS,
        )?,
        |out| label(&idm.dir, &translated, play, (Images::Unmasked, true), out),
    )
}

/// The CycleGAN config of a spec, required by the `cyclegan` method.
fn read_cyclegan_for(
    spec: Option<&NetworkSpec>,
    methods: &[Method],
    base: &Path,
) -> std::result::Result<Option<handoff_learn::CycleGanTrainConfig>, String> {
    match (spec, methods.contains(&Method::CycleGan)) {
        (Some(spec), _) => crate::spec::read_cyclegan(base, spec).map(Some),
        (None, true) => Err(crate::spec::CYCLEGAN_NEEDED.into()),
        (None, false) => Ok(None),
    }
}

fn label_stats(images: Images, labeled: &Dataset, play: &Dataset) -> LabelStats {
    let (mean_abs_label, label_close_fraction, steps) = action_stats(labeled);
    let (mean_abs_play, play_close_fraction, _) = action_stats(play);
    LabelStats {
        images,
        translated: false,
        steps,
        mean_abs_label,
        mean_abs_play,
        label_close_fraction,
        play_close_fraction,
    }
}

/// Mean |component| except the gripper, the closing fraction and the step count.
fn action_stats(ds: &Dataset) -> (Vec<f64>, f64, usize) {
    let actions: Vec<_> = ds
        .episodes
        .iter()
        .flat_map(|e| &e.steps)
        .filter_map(|s| s.action)
        .collect();
    let dim = ds.info.action_space.dim() - 1;
    let n = actions.len().max(1) as f64;
    let mean = (0..dim)
        .map(|c| {
            actions
                .iter()
                .map(|a| a.to_vec()[c].abs() as f64)
                .sum::<f64>()
                / n
        })
        .collect();
    let close = actions.iter().filter(|a| a.closes()).count() as f64 / n;
    (mean, close, actions.len())
}

fn evaluate_offline(bc: &Path, held_out: &Dataset, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::Io {
        path: out.into(),
        source,
    })?;
    let mut policy = TrainedPolicy::load(bc)?;
    let error = handoff_learn::offline_error(&mut policy, &held_out.episodes)?;
    write_json(&out.join(OFFLINE_FILE), &error)
}

/// The report as Markdown.
pub fn markdown(r: &RecordingsReport) -> String {
    let mut md = format!("# {}: recordings (no simulator)\n\n", r.name);
    md.push_str("Policies are judged offline: the mean |predicted − recorded| action per component (action units, [-1, 1]) on robot demo episodes held out from training, each step fed the recorded image and grasp state, and the fraction of steps whose gripper command matches. Lower error is better; closed-loop success needs the robot.\n\n");
    for t in &r.tasks {
        md.push_str(&format!(
            "## {} ({} robot demo episodes trained on, {} held out)\n\n",
            t.task, t.robot_episodes[0], t.robot_episodes[1]
        ));
        md.push_str("| method | L1 per component | translation L1 | gripper agreement | steps |\n|---|---|---|---|---|\n");
        for m in &t.methods {
            let per: Vec<String> = m.error.l1.iter().map(|v| format!("{v:.3}")).collect();
            md.push_str(&format!(
                "| {} | {} | {:.3} | {:.1} % | {} |\n",
                m.method.label(),
                per.join(" / "),
                m.error.translation_l1,
                100.0 * m.error.gripper_agreement,
                m.error.steps
            ));
        }
        if !t.labels.is_empty() {
            md.push_str("\nLabels of the human videos (no true actions to compare with), beside the robot play the inverse model learned from:\n\n| inverse model | labeled steps | mean abs label | mean abs play action | closing: labels / play |\n|---|---|---|---|---|\n");
            for l in &t.labels {
                let f = |v: &[f64]| {
                    v.iter()
                        .map(|x| format!("{x:.3}"))
                        .collect::<Vec<_>>()
                        .join(" / ")
                };
                md.push_str(&format!(
                    "| {} | {} | {} | {} | {:.1} % / {:.1} % |\n",
                    match l.translated {
                        true => "cyclegan-translated (unmasked)",
                        false => l.images.name(),
                    },
                    l.steps,
                    f(&l.mean_abs_label),
                    f(&l.mean_abs_play),
                    100.0 * l.label_close_fraction,
                    100.0 * l.play_close_fraction
                ));
            }
        }
        if !t.idm_checks.is_empty() {
            md.push_str("\nThe inverse models on the held-out robot demos, against the actions the robot recorded (on real data the one measure of label quality there is; a slope below 1 means the labels shrink the motion):\n\n| inverse model | steps | gripper accuracy % | sign agreement % (x, y, z) | slope of labels on recorded (x, y, z) | L1 per component |\n|---|---|---|---|---|---|\n");
            for c in &t.idm_checks {
                md.push_str(&check_row(&t.task, c));
            }
        }
        md.push('\n');
    }
    md.push_str(&format!("Run time {:.0} s.\n", r.seconds));
    md
}

/// One row of the held-out check table, in the cells the simulated report's label table uses.
fn check_row(task: &str, c: &HeldOutCheck) -> String {
    let q = LabelQuality::new(task, c.images, &c.report, None);
    format!(
        "| {} | {} | {:.1} | {} | {} | {:?} |\n",
        c.images.name(),
        c.report.steps,
        q.gripper_accuracy_pct,
        q.sign_agreement_text(),
        q.slope_text(),
        round(&q.l1)
    )
}
