//! The experiment as jobs: every stage of every task, planned with its typed inputs and key
//! before anything runs, then run phase by phase ([`Phase`]), the jobs of a phase on a
//! dedicated rayon pool.
use crate::error::{ExperimentError, Result};
use crate::eval::{EvalSpec, PolicyRollout, ROLLOUTS_FILE};
use crate::layout::ExperimentDir;
use crate::method::{Images, Method, Source};
use crate::report::RolloutRecord;
use crate::spec::{Collection, DataKind, Plan, TaskPlan};
use crate::stage::{write_json, Stage};
use handoff_core::output::OutputKind;
use handoff_core::{Dataset, DatasetInfo, WriteMode};
use handoff_learn::{
    BcTrainConfig, CycleGanTrainConfig, IdmTrainConfig, InputDataset, OnExisting, RunDir,
    RunOptions, RunState,
};
use handoff_sim::{Catalog, CollectRequest};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Training and evaluation jobs run this many at a time: Flex trains on one core per job.
pub(crate) const WORKERS: usize = 2;

/// The phases of an experiment, in the order they run; a job only reads the outputs of jobs of
/// earlier phases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Phase {
    /// Collect robot demos, human demos and robot play.
    Collect,
    /// Train the inverse models on play (and the CycleGAN on play and human frames).
    TrainIdm,
    /// Translate the human demos into robot frames with the CycleGAN.
    Translate,
    /// Label the human demos with the inverse models (and, for a diagnostic, with the truth).
    Label,
    /// Train every method's policy.
    TrainBc,
    /// Roll every policy out.
    Evaluate,
}

impl Phase {
    /// Every phase, in running order.
    pub const ALL: [Phase; 6] = [
        Phase::Collect,
        Phase::TrainIdm,
        Phase::Translate,
        Phase::Label,
        Phase::TrainBc,
        Phase::Evaluate,
    ];

    /// Jobs of the phase run at once: collection and labeling use every core themselves.
    pub fn workers(self) -> usize {
        match self {
            Phase::Collect | Phase::Translate | Phase::Label => 1,
            Phase::TrainIdm | Phase::TrainBc | Phase::Evaluate => WORKERS,
        }
    }
}

/// The typed inputs of a stage: what its key hashes and its record holds.
#[derive(Serialize)]
#[serde(tag = "stage", rename_all = "snake_case")]
enum Inputs<'a> {
    Collect {
        collection: &'a Collection,
        play_episode_steps: usize,
        sim_revision: u32,
        #[serde(skip_serializing_if = "Option::is_none")]
        task_file: Option<&'a str>,
    },
    TrainIdm {
        config: &'a IdmTrainConfig,
        play: &'a str,
        learn_revision: u32,
    },
    Label {
        idm: &'a str,
        human: &'a str,
        grasp_rule: u32,
        learn_revision: u32,
    },
    CheckIdm {
        idm: &'a str,
        robot_demos: &'a str,
        learn_revision: u32,
    },
    TrainCycleGan {
        config: &'a CycleGanTrainConfig,
        play: &'a str,
        human: &'a str,
        learn_revision: u32,
    },
    Translate {
        cyclegan: &'a str,
        human: &'a str,
        learn_revision: u32,
    },
    TrueLabel {
        human: &'a str,
        grasp_rule: u32,
        learn_revision: u32,
    },
    TrainBc {
        method: Method,
        config: &'a BcTrainConfig,
        data: Vec<&'a str>,
        learn_revision: u32,
    },
    Evaluate {
        bc: &'a str,
        eval: &'a EvalSpec,
        learn_revision: u32,
        #[serde(skip_serializing_if = "Option::is_none")]
        task_file: Option<&'a str>,
    },
}

/// Files later stages and the report read from each kind of stage.
const DATASET_OUTPUTS: &[&str] = &["meta/info.json", "data"];
const RUN_OUTPUTS: &[&str] = RunDir::FINISHED_OUTPUTS;
const LABEL_OUTPUTS: &[&str] = &[
    "dataset/meta/info.json",
    "dataset/data",
    "label_report.json",
];
const TRUE_LABEL_OUTPUTS: &[&str] = &["dataset/meta/info.json", "dataset/data"];
pub(crate) const CHECK_OUTPUTS: &[&str] = &["label_report.json"];
pub(crate) const TRANSLATE_OUTPUTS: &[&str] =
    &["dataset/meta/info.json", "dataset/data", "translations.png"];
const EVAL_OUTPUTS: &[&str] = &[ROLLOUTS_FILE];

/// What a job does.
#[derive(Clone, Debug)]
enum Work {
    Collect(Collection),
    TrainIdm {
        config: IdmTrainConfig,
        play: PathBuf,
    },
    Label {
        idm: PathBuf,
        human: PathBuf,
        dataset: PathBuf,
    },
    TrueLabel {
        human: PathBuf,
        dataset: PathBuf,
    },
    CheckIdm {
        idm: PathBuf,
        robot_demos: PathBuf,
    },
    TrainCycleGan {
        config: CycleGanTrainConfig,
        play: PathBuf,
        human: PathBuf,
    },
    Translate {
        cyclegan: PathBuf,
        human: PathBuf,
        dataset: PathBuf,
        sheet: PathBuf,
    },
    TrainBc {
        config: BcTrainConfig,
        data: Vec<PathBuf>,
    },
    Evaluate {
        method: Method,
        spec: EvalSpec,
        bc: PathBuf,
        root: PathBuf,
    },
}

impl Work {
    fn phase(&self) -> Phase {
        match self {
            Work::Collect(_) => Phase::Collect,
            Work::TrainIdm { .. } | Work::TrainCycleGan { .. } => Phase::TrainIdm,
            Work::Translate { .. } => Phase::Translate,
            Work::Label { .. } | Work::TrueLabel { .. } | Work::CheckIdm { .. } => Phase::Label,
            Work::TrainBc { .. } => Phase::TrainBc,
            Work::Evaluate { .. } => Phase::Evaluate,
        }
    }
}

/// One stage to run unless its record says it is done.
#[derive(Clone, Debug)]
pub struct Job {
    /// What the log calls it.
    pub name: String,
    /// Its folder and key.
    pub stage: Stage,
    /// The folders of the stages whose outputs it reads.
    pub needs: Vec<PathBuf>,
    inputs: serde_json::Value,
    work: Work,
}

impl Job {
    /// The phase the job runs in.
    pub fn phase(&self) -> Phase {
        self.work.phase()
    }

    fn new(name: String, stage: (Stage, serde_json::Value), needs: &[&Stage], work: Work) -> Job {
        Job {
            name,
            stage: stage.0,
            needs: needs.iter().map(|s| s.dir.clone()).collect(),
            inputs: stage.1,
            work,
        }
    }

    /// Runs the stage and records it as done; returns its name.
    fn run(self, catalog: &Catalog) -> Result<String> {
        let resumable = self.stage.was_started()?;
        let resuming = if resumable { " (resuming)" } else { "" };
        eprintln!("▶ {}{resuming}", self.name);
        let t = Instant::now();
        self.stage.mark_started()?;
        self.work.run(catalog, &self.stage, resumable)?;
        let seconds = t.elapsed().as_secs_f64();
        self.stage.mark_done(self.inputs, seconds)?;
        eprintln!("✔ {} ({seconds:.0} s)", self.name);
        Ok(self.name)
    }
}

impl Work {
    fn run(&self, catalog: &Catalog, stage: &Stage, resumable: bool) -> Result<()> {
        match self {
            Work::Collect(c) => collect(catalog, c, &stage.dir),
            Work::TrainIdm { config, play } => {
                let play = InputDataset::read(play)?;
                let opts = train_options(stage, resumable);
                handoff_learn::train_idm(config, &[play], &stage.dir, opts)?;
                Ok(())
            }
            Work::Label {
                idm,
                human,
                dataset,
            } => label(idm, human, &stage.dir, dataset),
            Work::TrueLabel { human, dataset } => true_label(human, dataset),
            Work::CheckIdm { idm, robot_demos } => check_idm(idm, robot_demos, &stage.dir),
            Work::TrainCycleGan {
                config,
                play,
                human,
            } => {
                let data = [InputDataset::read(play)?, InputDataset::read(human)?];
                let opts = train_options(stage, resumable);
                handoff_learn::train_cyclegan(config, &data, &stage.dir, opts)?;
                Ok(())
            }
            Work::Translate {
                cyclegan,
                human,
                dataset,
                sheet,
            } => translate(cyclegan, human, dataset, sheet),
            Work::TrainBc { config, data } => {
                let datasets = data
                    .iter()
                    .map(InputDataset::read)
                    .collect::<handoff_learn::Result<Vec<_>>>()?;
                let opts = train_options(stage, resumable);
                handoff_learn::train_bc(config, &datasets, &stage.dir, opts)?;
                Ok(())
            }
            Work::Evaluate {
                method,
                spec,
                bc,
                root,
            } => evaluate(catalog, *method, spec, bc, &stage.dir, root),
        }
    }
}

fn collect(catalog: &Catalog, c: &Collection, dir: &Path) -> Result<()> {
    let task = catalog.task(&c.task)?;
    let names: Vec<&str> = c.variants.iter().map(String::as_str).collect();
    let amount = c.amount.to_sim();
    let mut request = CollectRequest::new(&c.task, &names, c.embodiment, c.kind, amount, c.seed);
    request.style_gap = c.style_gap();
    request.play_episode_steps = c.play_episode_steps();
    request.after_subtask =
        c.after_subtask
            .as_ref()
            .map(|(subtask, fraction)| handoff_sim::AfterSubtask {
                subtask: subtask.clone(),
                fraction: *fraction,
            });
    let what = c.data.name();
    let bar = crate::progress::bar(c.amount.count() as u64, &format!("collect {what}"));
    let episodes = handoff_sim::collect(catalog, &request, &|ep| {
        bar.inc(match amount {
            handoff_sim::Amount::Episodes(_) => 1,
            handoff_sim::Amount::Steps(_) => ep.len() as u64,
        })
    })?;
    bar.finish_and_clear();
    let info = DatasetInfo {
        provenance: None,
        style_gap: c.style_gap,
        after_subtask: c.after_subtask.as_ref().map(|(subtask, fraction)| {
            handoff_core::AfterSubtaskInfo {
                subtask: subtask.clone(),
                fraction: *fraction,
            }
        }),
        fps: task.control_hz,
        action_space: task.action_space,
        embodiment: c.embodiment,
        kind: c.kind,
        task: c.task.clone(),
        variants: c.variants.clone(),
        camera: handoff_sim::camera_info(c.embodiment),
    };
    Dataset { info, episodes }.write(dir, WriteMode::Overwrite)?;
    Ok(())
}

/// Labels the human demos of `human` into `dataset`; the label report goes into `dir`.
fn label(idm: &Path, human: &Path, dir: &Path, dataset: &Path) -> Result<()> {
    let human = Dataset::read(human)?;
    let handoff_learn::Labeling {
        labeled, report, ..
    } = handoff_learn::label(idm, &human)?;
    labeled.write(dataset, WriteMode::Overwrite)?;
    if let Some(report) = report {
        handoff_learn::write_label_report(dir, &report, &labeled)?;
    }
    Ok(())
}

/// Measures the inverse model `idm` against the actions the robot demos `robot_demos` recorded;
/// the report goes into `dir`.
pub(crate) fn check_idm(idm: &Path, robot_demos: &Path, dir: &Path) -> Result<()> {
    let check = handoff_learn::check_inverse_model(idm, InputDataset::read(robot_demos)?)?;
    if let Some(report) = check.report {
        handoff_learn::write_label_report(dir, &report, &check.labeled)?;
    }
    Ok(())
}

/// Translates the human demos of `human` into `dataset` and draws the contact sheet `sheet`.
pub(crate) fn translate(cyclegan: &Path, human: &Path, dataset: &Path, sheet: &Path) -> Result<()> {
    let human = Dataset::read(human)?;
    let translated = handoff_learn::Translator::load(cyclegan)?.translate_dataset(&human)?;
    translated.write(dataset, WriteMode::Overwrite)?;
    let frame = handoff_learn::cyclegan::translation_sheet(
        &human,
        &translated,
        &handoff_learn::MaskSpec::paper(),
        TRANSLATION_SHEET_ROWS,
    )?;
    handoff_core::media::write_png(sheet, &frame)?;
    Ok(())
}

/// Rows of the translation contact sheet.
const TRANSLATION_SHEET_ROWS: usize = 8;

/// Labels the human demos of `human` with their true actions into `dataset`.
fn true_label(human: &Path, dataset: &Path) -> Result<()> {
    let labeled = crate::true_labels::true_labeled(&Dataset::read(human)?, human)?;
    labeled.write(dataset, WriteMode::Overwrite)?;
    Ok(())
}

fn evaluate(
    catalog: &Catalog,
    method: Method,
    spec: &EvalSpec,
    bc: &Path,
    dir: &Path,
    root: &Path,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        path: dir.into(),
        source,
    })?;
    OutputKind::Eval.mark(dir)?;
    let records: Vec<RolloutRecord> = crate::eval::rollouts(catalog, spec, bc, dir, root)?
        .into_iter()
        .map(|r: PolicyRollout| RolloutRecord::new(method, r))
        .collect();
    write_json(&dir.join(ROLLOUTS_FILE), &records)
}

/// Resume a training run interrupted after a checkpoint; otherwise start it afresh. The
/// configs of the plan already hold the spec's steps override.
fn train_options(stage: &Stage, resumable: bool) -> RunOptions {
    let resume = resumable && RunDir::new(&stage.dir).state() != RunState::Fresh;
    RunOptions {
        on_existing: match resume {
            true => OnExisting::Resume,
            false => OnExisting::Overwrite,
        },
        steps_override: None,
        progress: false,
    }
}

/// Every job of the experiment, in phase order (and within a phase, task by task in plan order).
pub fn plan_jobs(plan: &Plan, dir: &ExperimentDir) -> Result<Vec<Job>> {
    let mut jobs = vec![];
    let mut shared: Vec<(String, SharedPlay)> = vec![];
    for task in &plan.tasks {
        let from = task
            .play_from
            .as_ref()
            .and_then(|f| shared.iter().find(|(t, _)| t == f))
            .map(|(_, s)| s.clone());
        let own = TaskJobs {
            plan,
            dir,
            task,
            jobs: &mut jobs,
        }
        .plan(from)?;
        shared.push((task.id.clone(), own));
    }
    jobs.sort_by_key(Job::phase);
    Ok(jobs)
}

/// A task's play stage and the inverse models trained on it, which a later task with
/// `play_from` uses instead of its own.
#[derive(Clone, Default)]
struct SharedPlay {
    play: Option<Stage>,
    idms: Vec<(Images, Stage)>,
}

/// Plans the jobs of one task.
struct TaskJobs<'a> {
    plan: &'a Plan,
    dir: &'a ExperimentDir,
    task: &'a TaskPlan,
    jobs: &'a mut Vec<Job>,
}

impl TaskJobs<'_> {
    /// Plans the task's jobs, on `from`'s play and inverse models where it shares them; returns
    /// the play and inverse models it used.
    fn plan(mut self, from: Option<SharedPlay>) -> Result<SharedPlay> {
        let shares = from.is_some();
        let needed = |d: DataKind| {
            !(shares && d == DataKind::Play) && self.plan.methods.iter().any(|&m| needs_data(m, d))
        };
        let mut data: Vec<(DataKind, Stage)> = DataKind::ALL
            .into_iter()
            .filter(|&d| needed(d))
            .map(|d| Ok((d, self.collect(d)?)))
            .collect::<Result<_>>()?;
        if let Some(play) = from.as_ref().and_then(|f| f.play.clone()) {
            data.push((DataKind::Play, play));
        }
        let data_stage = |d: DataKind| data.iter().find(|(k, _)| *k == d).map(|(_, s)| s);
        let (mut idms, mut labeled) = (vec![], vec![]);
        for images in self.plan.idm_images() {
            let (play, human) = (data_stage(DataKind::Play), data_stage(DataKind::HumanDemos));
            let (play, human) = play
                .zip(human)
                .expect("the inverse model's data is planned");
            let shared = from
                .as_ref()
                .and_then(|f| f.idms.iter().find(|(i, _)| *i == images));
            let idm = match shared {
                Some((_, idm)) => idm.clone(),
                None => self.idm(images, play)?,
            };
            labeled.push((images, self.label(images, &idm, human)?));
            if checks_idm(self.plan) {
                let robot = data_stage(DataKind::RobotDemos).expect("the robot demos are planned");
                self.check_idm(images, &idm, robot)?;
            }
            idms.push((images, idm));
        }
        let own = SharedPlay {
            play: data_stage(DataKind::Play).cloned(),
            idms: idms.clone(),
        };
        let uses = |s: Source| self.plan.methods.iter().any(|m| m.uses(s));
        let translated = match (&self.plan.cyclegan, uses(Source::TranslatedHuman)) {
            (Some(config), true) => {
                let (play, human) = (data_stage(DataKind::Play), data_stage(DataKind::HumanDemos));
                let (play, human) = play.zip(human).expect("the CycleGAN's data is planned");
                let cyclegan = self.cyclegan(config, play, human)?;
                let translation = self.translate(&cyclegan, human)?;
                let unmasked = idms.iter().find(|(i, _)| *i == Images::Unmasked);
                let idm = &unmasked.expect("the unmasked inverse model is planned").1;
                Some(self.label_translated(idm, &translation)?)
            }
            _ => None,
        };
        let true_labeled = match uses(Source::TrueLabeledHuman) {
            true => {
                let human = data_stage(DataKind::HumanDemos).expect("the human demos are planned");
                Some(self.true_label(human)?)
            }
            false => None,
        };
        for &method in &self.plan.methods {
            let task = &self.task.id;
            let sources = method.recipe().sources.iter().map(|&s| match s {
                Source::RobotDemos => data_stage(DataKind::RobotDemos).map(|d| (d, d.dir.clone())),
                Source::Play => data_stage(DataKind::Play).map(|d| (d, d.dir.clone())),
                Source::LabeledHuman(i) => labeled
                    .iter()
                    .find(|l| l.0 == i)
                    .map(|l| (&l.1, self.dir.labeled_dataset(task, i))),
                Source::TranslatedHuman => translated
                    .as_ref()
                    .map(|l| (l, self.dir.translated_labeled_dataset(task))),
                Source::TrueLabeledHuman => true_labeled
                    .as_ref()
                    .map(|l| (l, self.dir.true_labeled_dataset(task))),
                Source::RobotAllVariants => {
                    data_stage(DataKind::RobotAllVariants).map(|d| (d, d.dir.clone()))
                }
            });
            let sources: Vec<(&Stage, PathBuf)> = sources
                .collect::<Option<_>>()
                .expect("every source of a planned method is planned");
            let bc = self.bc(method, &sources)?;
            self.eval(method, &bc)?;
        }
        Ok(own)
    }

    fn push(&mut self, job: Job) -> Stage {
        let stage = job.stage.clone();
        self.jobs.push(job);
        stage
    }

    fn collect(&mut self, data: DataKind) -> Result<Stage> {
        let collection = self.task.collection(data);
        let inputs = Inputs::Collect {
            collection,
            play_episode_steps: collection.play_episode_steps(),
            sim_revision: handoff_sim::data_revision(collection.embodiment),
            task_file: self.task.task_file.as_deref(),
        };
        let dir = self.dir.data(&self.task.id, data);
        let stage = Stage::new(dir, &inputs, DATASET_OUTPUTS)?;
        let name = format!("collect {} {}", self.task.id, data.name());
        let work = Work::Collect(collection.clone());
        Ok(self.push(Job::new(name, stage, &[], work)))
    }

    fn idm(&mut self, images: Images, play: &Stage) -> Result<Stage> {
        let config = self.plan.idm_config(images);
        let inputs = Inputs::TrainIdm {
            config: &config,
            play: &play.key,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let stage = Stage::new(self.dir.idm(&self.task.id, images), &inputs, RUN_OUTPUTS)?;
        let name = format!("train inverse model {} ({})", self.task.id, images.name());
        let play_dir = play.dir.clone();
        let work = Work::TrainIdm {
            config,
            play: play_dir,
        };
        Ok(self.push(Job::new(name, stage, &[play], work)))
    }

    fn label(&mut self, images: Images, idm: &Stage, human: &Stage) -> Result<Stage> {
        let inputs = Inputs::Label {
            idm: &idm.key,
            human: &human.key,
            grasp_rule: handoff_learn::label::GRASP_STATE_RULE,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let dir = self.dir.labels(&self.task.id, images);
        let stage = Stage::new(dir, &inputs, LABEL_OUTPUTS)?;
        let name = format!("label human demos {} ({})", self.task.id, images.name());
        let work = Work::Label {
            idm: idm.dir.clone(),
            human: human.dir.clone(),
            dataset: self.dir.labeled_dataset(&self.task.id, images),
        };
        Ok(self.push(Job::new(name, stage, &[idm, human], work)))
    }

    /// The inverse model against the robot demos' recorded actions (the report's in-domain
    /// rows).
    fn check_idm(&mut self, images: Images, idm: &Stage, robot: &Stage) -> Result<Stage> {
        let inputs = Inputs::CheckIdm {
            idm: &idm.key,
            robot_demos: &robot.key,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let dir = self.dir.idm_check(&self.task.id, images);
        let stage = Stage::new(dir, &inputs, CHECK_OUTPUTS)?;
        let name = format!(
            "check inverse model {} ({}) on the robot demos",
            self.task.id,
            images.name()
        );
        let work = Work::CheckIdm {
            idm: idm.dir.clone(),
            robot_demos: robot.dir.clone(),
        };
        Ok(self.push(Job::new(name, stage, &[idm, robot], work)))
    }

    fn cyclegan(
        &mut self,
        config: &CycleGanTrainConfig,
        play: &Stage,
        human: &Stage,
    ) -> Result<Stage> {
        let inputs = Inputs::TrainCycleGan {
            config,
            play: &play.key,
            human: &human.key,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let stage = Stage::new(self.dir.cyclegan(&self.task.id), &inputs, RUN_OUTPUTS)?;
        let name = format!("train CycleGAN {}", self.task.id);
        let work = Work::TrainCycleGan {
            config: config.clone(),
            play: play.dir.clone(),
            human: human.dir.clone(),
        };
        Ok(self.push(Job::new(name, stage, &[play, human], work)))
    }

    fn translate(&mut self, cyclegan: &Stage, human: &Stage) -> Result<Stage> {
        let inputs = Inputs::Translate {
            cyclegan: &cyclegan.key,
            human: &human.key,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let task = &self.task.id;
        let stage = Stage::new(self.dir.translated(task), &inputs, TRANSLATE_OUTPUTS)?;
        let name = format!("translate human demos {task} (CycleGAN)");
        let work = Work::Translate {
            cyclegan: cyclegan.dir.clone(),
            human: human.dir.clone(),
            dataset: self.dir.translated_dataset(task),
            sheet: self.dir.translation_sheet(task),
        };
        Ok(self.push(Job::new(name, stage, &[cyclegan, human], work)))
    }

    /// The translations labeled by the unmasked inverse model.
    fn label_translated(&mut self, idm: &Stage, translated: &Stage) -> Result<Stage> {
        let inputs = Inputs::Label {
            idm: &idm.key,
            human: &translated.key,
            grasp_rule: handoff_learn::label::GRASP_STATE_RULE,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let task = &self.task.id;
        let stage = Stage::new(self.dir.translated_labels(task), &inputs, LABEL_OUTPUTS)?;
        let name = format!("label translated human demos {task} (unmasked)");
        let work = Work::Label {
            idm: idm.dir.clone(),
            human: self.dir.translated_dataset(task),
            dataset: self.dir.translated_labeled_dataset(task),
        };
        Ok(self.push(Job::new(name, stage, &[idm, translated], work)))
    }

    fn true_label(&mut self, human: &Stage) -> Result<Stage> {
        let inputs = Inputs::TrueLabel {
            human: &human.key,
            grasp_rule: handoff_learn::label::GRASP_STATE_RULE,
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let dir = self.dir.true_labels(&self.task.id);
        let stage = Stage::new(dir, &inputs, TRUE_LABEL_OUTPUTS)?;
        let name = format!("label human demos {} (true labels)", self.task.id);
        let work = Work::TrueLabel {
            human: human.dir.clone(),
            dataset: self.dir.true_labeled_dataset(&self.task.id),
        };
        Ok(self.push(Job::new(name, stage, &[human], work)))
    }

    /// The policy of `method`, trained on `sources` (each a stage and the dataset it leaves).
    fn bc(&mut self, method: Method, sources: &[(&Stage, PathBuf)]) -> Result<Stage> {
        let config = self.plan.task_bc_config(self.task, method);
        let inputs = Inputs::TrainBc {
            method,
            config: &config,
            data: sources.iter().map(|s| s.0.key.as_str()).collect(),
            learn_revision: handoff_learn::LEARN_REVISION,
        };
        let stage = Stage::new(self.dir.bc(&self.task.id, method), &inputs, RUN_OUTPUTS)?;
        let name = format!("train BC {} {}", self.task.id, method.label());
        let data = sources.iter().map(|s| s.1.clone()).collect();
        let needs: Vec<&Stage> = sources.iter().map(|s| s.0).collect();
        let work = Work::TrainBc { config, data };
        Ok(self.push(Job::new(name, stage, &needs, work)))
    }

    fn eval(&mut self, method: Method, bc: &Stage) -> Result<Stage> {
        let spec = &self.task.eval;
        let inputs = Inputs::Evaluate {
            bc: &bc.key,
            eval: spec,
            learn_revision: handoff_learn::LEARN_REVISION,
            task_file: self.task.task_file.as_deref(),
        };
        let dir = self.dir.eval(&self.task.id, method);
        let stage = Stage::new(dir, &inputs, EVAL_OUTPUTS)?;
        let name = format!("evaluate {} {}", self.task.id, method.label());
        let work = Work::Evaluate {
            method,
            spec: spec.clone(),
            bc: bc.dir.clone(),
            root: self.dir.root().to_path_buf(),
        };
        Ok(self.push(Job::new(name, stage, &[bc], work)))
    }
}

/// Whether the plan checks its inverse models against the robot demos: wherever it collects
/// them.
pub(crate) fn checks_idm(plan: &Plan) -> bool {
    plan.methods
        .iter()
        .any(|&m| needs_data(m, DataKind::RobotDemos))
}

/// Whether `method` needs the task's dataset `data`, directly or through the inverse model.
fn needs_data(method: Method, data: DataKind) -> bool {
    method.recipe().sources.iter().any(|&s| {
        matches!(
            (s, data),
            (Source::RobotDemos, DataKind::RobotDemos)
                | (Source::Play, DataKind::Play)
                | (Source::TrueLabeledHuman, DataKind::HumanDemos)
                | (Source::RobotAllVariants, DataKind::RobotAllVariants)
                | (
                    Source::LabeledHuman(_) | Source::TranslatedHuman,
                    DataKind::Play | DataKind::HumanDemos
                )
        )
    })
}

/// Which stages ran and which came from the cache, in plan order.
#[derive(Debug, Default)]
pub struct Log {
    /// Stages that ran.
    pub ran: Vec<String>,
    /// Stages skipped because their inputs had not changed and their outputs were there.
    pub cached: Vec<String>,
}

/// Runs every job not yet done, phase by phase; the first error stops the run.
pub fn run_jobs(jobs: Vec<Job>, catalog: &Catalog) -> Result<Log> {
    let mut log = Log::default();
    for phase in Phase::ALL {
        let of_phase: Vec<Job> = jobs
            .iter()
            .filter(|j| j.phase() == phase)
            .cloned()
            .collect();
        run_phase(phase, of_phase, catalog, &mut log)?;
    }
    Ok(log)
}

/// Runs the jobs of one phase on a pool of [`Phase::workers`] threads.
fn run_phase(phase: Phase, jobs: Vec<Job>, catalog: &Catalog, log: &mut Log) -> Result<()> {
    let (done, todo): (Vec<Job>, Vec<Job>) = jobs.into_iter().partition(|j| j.stage.is_done());
    log.cached.extend(done.into_iter().map(|j| j.name));
    if todo.is_empty() {
        return Ok(());
    }
    let workers = phase.workers();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers)
        .thread_name(move |i| format!("{phase:?}-{i}"))
        .build()
        .map_err(|source| ExperimentError::Workers { workers, source })?;
    let ran: Vec<String> = pool.install(|| {
        todo.into_par_iter()
            .map(|job| job.run(catalog))
            .collect::<Result<_>>()
    })?;
    log.ran.extend(ran);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::ExperimentSpec;

    fn toy_jobs() -> Vec<Job> {
        spec_jobs("tests/toy.toml")
    }

    fn preset_jobs(name: &str) -> Vec<Job> {
        spec_jobs(&format!("../../configs/experiments/{name}"))
    }

    /// The jobs of the spec at `path` (relative to this crate), planned into `/exp`.
    fn spec_jobs(path: &str) -> Vec<Job> {
        let mut catalog = Catalog::builtin().unwrap();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
        let plan = ExperimentSpec::from_file(&path)
            .unwrap()
            .plan(&path, &mut catalog)
            .unwrap();
        plan_jobs(&plan, &ExperimentDir::new(Path::new("/exp"))).unwrap()
    }

    #[test]
    fn the_diagnostics_preset_reuses_every_quick_stage_it_shares() {
        let quick: std::collections::HashMap<PathBuf, String> = preset_jobs("quick.toml")
            .into_iter()
            .map(|j| (j.stage.dir, j.stage.key))
            .collect();
        let diagnostics = preset_jobs("diagnostics.toml");
        let mut shared = 0;
        for job in &diagnostics {
            if let Some(key) = quick.get(&job.stage.dir) {
                assert_eq!(&job.stage.key, key, "{}", job.name);
                shared += 1;
            }
        }
        // Per task: robot demos, human demos, play, the masked inverse model, its labels and its
        // check on the robot demos, and robot-only's and ours' policies and evaluations.
        assert_eq!(shared, 2 * 10, "stages shared with quick");
    }

    #[test]
    fn jobs_come_in_phase_order_and_read_only_earlier_phases() {
        let jobs = toy_jobs();
        let phases: Vec<Phase> = jobs.iter().map(Job::phase).collect();
        let mut sorted = phases.clone();
        sorted.sort();
        assert_eq!(phases, sorted);
        let count = |p: Phase| phases.iter().filter(|&&q| q == p).count();
        let counts = Phase::ALL.map(count);
        assert_eq!(
            counts,
            [4, 3, 1, 6, 11, 11],
            "collect, idm + cyclegan, translate, label (+ the inverse models' checks), bc, eval"
        );
        for job in &jobs {
            for need in &job.needs {
                let upstream = jobs.iter().find(|j| j.stage.dir == *need).unwrap();
                assert!(
                    upstream.phase() < job.phase(),
                    "{} needs {}",
                    job.name,
                    upstream.name
                );
            }
        }
    }

    /// Stage keys hash inputs, not code: every stage records the revision of the code that
    /// computes it, so a change to what the simulator or the learning code produces runs it again.
    #[test]
    fn every_stage_is_keyed_on_the_revision_of_the_code_that_computes_it() {
        for job in toy_jobs() {
            let (field, revision) = match job.phase() {
                Phase::Collect => {
                    let embodiment: handoff_core::Embodiment =
                        serde_json::from_value(job.inputs["collection"]["embodiment"].clone())
                            .expect("a collect stage is keyed on its collection's embodiment");
                    ("sim_revision", handoff_sim::data_revision(embodiment))
                }
                _ => ("learn_revision", handoff_learn::LEARN_REVISION),
            };
            assert_eq!(
                job.inputs[field],
                serde_json::json!(revision),
                "{}: {}",
                job.name,
                job.inputs
            );
            // Labels that policies train on carry the grasp-state rule; a check's do not.
            if matches!(job.inputs["stage"].as_str(), Some("label" | "true_label")) {
                let rule = handoff_learn::label::GRASP_STATE_RULE;
                assert_eq!(
                    job.inputs["grasp_rule"],
                    serde_json::json!(rule),
                    "{}",
                    job.name
                );
            }
        }
    }

    #[test]
    fn every_stage_has_its_own_folder_and_key() {
        let jobs = toy_jobs();
        let mut dirs: Vec<&Path> = jobs.iter().map(|j| j.stage.dir.as_path()).collect();
        let mut keys: Vec<&str> = jobs.iter().map(|j| j.stage.key.as_str()).collect();
        dirs.sort();
        dirs.dedup();
        keys.sort();
        keys.dedup();
        assert_eq!((dirs.len(), keys.len()), (jobs.len(), jobs.len()));
    }

    #[test]
    fn methods_train_on_their_sources_in_order() {
        let jobs = toy_jobs();
        let bc = |m: Method| {
            let job = jobs.iter().find(|j| j.name.ends_with(m.label())).unwrap();
            match &job.work {
                Work::TrainBc { config, data } => (config.clone(), data.clone()),
                w => panic!("{w:?}"),
            }
        };
        let (config, data) = bc(Method::NoMask);
        assert_eq!(
            data,
            [
                PathBuf::from("/exp/data/cube_grasping/robot_demos"),
                PathBuf::from("/exp/labeled/cube_grasping/unmasked/dataset")
            ]
        );
        assert_eq!(config.mask, handoff_learn::MaskSpec::none());
        let (config, data) = bc(Method::RobotPlay);
        assert_eq!(data[1], PathBuf::from("/exp/data/cube_grasping/play"));
        assert!(config.network.grasp_state && config.mask != handoff_learn::MaskSpec::none());
        assert!(!bc(Method::NoGraspState).0.network.grasp_state);
        let (config, data) = bc(Method::OursTrueLabels);
        assert_eq!(
            data,
            [
                PathBuf::from("/exp/data/cube_grasping/robot_demos"),
                PathBuf::from("/exp/labeled/cube_grasping/true_labels/dataset")
            ]
        );
        assert_eq!(config, bc(Method::Ours).0);
        let robot_all = [PathBuf::from("/exp/data/cube_grasping/robot_all_variants")];
        assert_eq!(bc(Method::RobotAllVariants).1, robot_all);
        let human_only = [PathBuf::from("/exp/labeled/cube_grasping/masked/dataset")];
        assert_eq!(bc(Method::HumanOnly).1, human_only);
    }

    #[test]
    fn the_robot_demos_of_every_variant_are_as_many_as_the_robot_demos() {
        let jobs = toy_jobs();
        let collection = |name: &str| {
            let job = jobs.iter().find(|j| j.name == name).unwrap();
            match &job.work {
                Work::Collect(c) => c.clone(),
                w => panic!("{w:?}"),
            }
        };
        let robot = collection("collect cube_grasping robot_demos");
        let all = collection("collect cube_grasping robot_all_variants");
        assert_eq!(all.variants, ["white", "rainbow_floral", "green_plate"]);
        assert_eq!(
            (all.amount, all.embodiment, all.kind),
            (robot.amount, robot.embodiment, robot.kind)
        );
        assert_eq!(
            all.seed,
            handoff_core::seed::derive_seed(
                3,
                handoff_core::seed::SeedStream::RobotAllVariantsData
            )
        );
        assert_ne!(all.seed, robot.seed);
    }

    #[test]
    fn the_paper_methods_plan_the_stages_they_planned_before_the_diagnostics() {
        let mut catalog = Catalog::builtin().unwrap();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/toy.toml");
        let mut plan = ExperimentSpec::from_file(&path)
            .unwrap()
            .plan(&path, &mut catalog)
            .unwrap();
        let all = plan_jobs(&plan, &ExperimentDir::new(Path::new("/exp"))).unwrap();
        plan.methods.retain(|m| !m.is_diagnostic());
        let paper = plan_jobs(&plan, &ExperimentDir::new(Path::new("/exp"))).unwrap();
        let names: Vec<&str> = paper.iter().map(|j| j.name.as_str()).collect();
        assert!(
            !names
                .iter()
                .any(|n| n.contains("true labels") || n.contains("robot_all_variants")),
            "{names:?}"
        );
        for job in &paper {
            let same = all.iter().find(|j| j.name == job.name).unwrap();
            assert_eq!(same.stage, job.stage, "{}", job.name);
        }
    }

    #[test]
    fn a_spec_without_human_methods_collects_no_human_data() {
        let mut catalog = Catalog::builtin().unwrap();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/toy.toml");
        let mut plan = ExperimentSpec::from_file(&path)
            .unwrap()
            .plan(&path, &mut catalog)
            .unwrap();
        plan.methods = vec![Method::Robot];
        let jobs = plan_jobs(&plan, &ExperimentDir::new(Path::new("/exp"))).unwrap();
        let names: Vec<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "collect cube_grasping robot_demos",
                "train BC cube_grasping robot",
                "evaluate cube_grasping robot"
            ]
        );
    }
}
