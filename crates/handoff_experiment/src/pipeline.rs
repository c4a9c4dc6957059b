//! Running an experiment: the stages of every task, each cached in the experiment folder.
//!
//! ```text
//! <out>/data/<task>/{robot_demos,human_demos,play}/   collected datasets (LeRobot v3.0)
//! <out>/idm/<task>/{masked,unmasked}/                  inverse-model run folders
//! <out>/labeled/<task>/{masked,unmasked}/              labeled human data (dataset/) + label report
//! <out>/bc/<task>/<method>/                            BC run folders
//! <out>/bc/<task>/<method>/eval/                       rollouts.json and rollout GIFs
//! <out>/report.{md,html,json}, bar_plot.svg            the report
//! ```
use crate::error::{ExperimentError, Result};
use crate::report::{task_table, write_report, LabelQuality, Report, RolloutRecord};
use crate::spec::{Method, Plan, TaskSpec};
use crate::stage::{file_digest, Stage};
use handoff_core::{Dataset, DatasetInfo, Embodiment, EpisodeKind, WriteMode};
use handoff_learn::{
    BcTrainConfig, IdmTrainConfig, InputDataset, MaskSpec, OnExisting, RunDir, RunOptions,
    RunState, TrainedPolicy,
};
use handoff_sim::{Amount, Catalog, CollectRequest, SimEnv};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Seeds of evaluation episodes start here, far from the seeds of collected data.
const EVAL_SEED_BASE: u64 = 1_000_000;
/// Rollout GIFs kept per variant: the first success and the first failure.
const GIFS_PER_VARIANT: usize = 2;

/// How a run went: the report and which stages ran or came from the cache.
pub struct Outcome {
    /// The report written to the experiment folder.
    pub report: Report,
    /// Stages that ran.
    pub ran: Vec<String>,
    /// Stages skipped because their inputs had not changed.
    pub cached: Vec<String>,
}

/// Methods whose rollout GIFs the report inlines (all GIFs stay in each method's `eval/` folder).
const REPORT_GIF_METHODS: [Method; 2] = [Method::Robot, Method::Ours];

/// Training and evaluation jobs run this many at a time: Flex trains on one core per job.
const WORKERS: usize = 2;

/// Runs (or resumes) the experiment of `plan` in `out`.
///
/// Every stage's key is computed up front from its inputs and its upstream stages' keys; then
/// the stages run phase by phase (collect, inverse models, labels, policies, evaluations), the
/// independent jobs of a phase two at a time, each skipped when its record says it is done.
pub fn run_experiment(plan: &Plan, catalog: &Catalog, out: &Path) -> Result<Outcome> {
    let started = Instant::now();
    let planner = Planner {
        plan,
        catalog,
        out: out.to_path_buf(),
    };
    let mut tasks = Vec::new();
    let mut phases: [Vec<Job>; 5] = Default::default();
    for t in &plan.spec.tasks {
        tasks.push(planner.task(t, &mut phases)?);
    }
    let mut log = Log::default();
    for (i, jobs) in phases.into_iter().enumerate() {
        let workers = if i == 0 || i == 2 { 1 } else { WORKERS };
        run_jobs(jobs, workers, &mut log)?;
    }
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| plan.spec.methods.contains(m))
        .collect();
    let mut report = Report {
        name: plan.spec.name.clone(),
        tables: vec![],
        labels: vec![],
        loss_curves: vec![],
        gifs: vec![],
        seconds: 0.0,
    };
    let mut all_records = vec![];
    for (t, planned) in plan.spec.tasks.iter().zip(&tasks) {
        let records = planned.records()?;
        report.tables.push(task_table(
            &t.task,
            &t.robot_variant,
            &t.eval_variants(),
            &methods,
            &records,
        ));
        for (masked, lab) in &planned.labeled {
            report.labels.push(planner.label_quality(t, lab, *masked)?);
        }
        report.loss_curves.extend(
            planned
                .loss_curves
                .iter()
                .map(|(title, p)| (title.clone(), planner.rel(p))),
        );
        report.gifs.extend(
            records
                .iter()
                .filter(|r| REPORT_GIF_METHODS.contains(&r.method))
                .filter_map(|r| {
                    r.gif.clone().map(|g| {
                        (
                            format!(
                                "{} {} {} seed {} ({})",
                                r.task,
                                r.method.key(),
                                r.variant,
                                r.seed,
                                if r.success { "success" } else { "failure" }
                            ),
                            g,
                        )
                    })
                }),
        );
        all_records.extend(records);
    }
    write_json(&out.join("rollouts.json"), &all_records)?;
    report.seconds = started.elapsed().as_secs_f64();
    write_report(&report, out)?;
    Ok(Outcome {
        report,
        ran: log.ran,
        cached: log.cached,
    })
}

/// Which stages ran and which came from the cache.
#[derive(Default)]
struct Log {
    ran: Vec<String>,
    cached: Vec<String>,
}

/// The work of one stage; it gets the stage and whether an interrupted run of it can be resumed.
type Work<'a> = Box<dyn FnOnce(&Stage, bool) -> Result<()> + Send + 'a>;

/// One stage to run unless its record says it is done.
struct Job<'a> {
    name: String,
    stage: Stage,
    inputs: serde_json::Value,
    work: Work<'a>,
}

impl Job<'_> {
    fn run(self) -> Result<String> {
        let resumable = self.stage.was_started();
        eprintln!(
            "▶ {}{}",
            self.name,
            if resumable { " (resuming)" } else { "" }
        );
        let t = Instant::now();
        self.stage.mark_started()?;
        (self.work)(&self.stage, resumable)?;
        let seconds = t.elapsed().as_secs_f64();
        self.stage.mark_done(self.inputs, seconds)?;
        eprintln!("✔ {} ({seconds:.0} s)", self.name);
        Ok(self.name)
    }
}

/// Runs the jobs not yet done, `workers` at a time; the first error stops the phase.
fn run_jobs(jobs: Vec<Job>, workers: usize, log: &mut Log) -> Result<()> {
    let (done, todo): (Vec<Job>, Vec<Job>) = jobs.into_iter().partition(|j| j.stage.is_done());
    log.cached.extend(done.into_iter().map(|j| j.name));
    let queue = std::sync::Mutex::new(todo.into_iter());
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| loop {
                let next = queue.lock().ok().and_then(|mut q| q.next());
                let Some(job) = next else { break };
                let result = job.run();
                let failed = result.is_err();
                if let Ok(mut r) = results.lock() {
                    r.push(result);
                }
                if failed {
                    break;
                }
            });
        }
    });
    for r in results.into_inner().unwrap_or_default() {
        log.ran.push(r?);
    }
    Ok(())
}

/// The stages of one task, planned.
struct Planned {
    labeled: Vec<(bool, Stage)>,
    evals: Vec<Stage>,
    loss_curves: Vec<(String, PathBuf)>,
}

impl Planned {
    fn records(&self) -> Result<Vec<RolloutRecord>> {
        let mut out = vec![];
        for e in &self.evals {
            out.extend(read_json::<Vec<RolloutRecord>>(&e.path("rollouts.json"))?);
        }
        Ok(out)
    }
}

struct Planner<'a> {
    plan: &'a Plan,
    catalog: &'a Catalog,
    out: PathBuf,
}

impl<'a> Planner<'a> {
    fn rel(&self, p: &Path) -> String {
        p.strip_prefix(&self.out)
            .unwrap_or(p)
            .to_string_lossy()
            .to_string()
    }

    /// Plans every stage of task `t` into the five phases.
    fn task(&self, t: &'a TaskSpec, phases: &mut [Vec<Job<'a>>; 5]) -> Result<Planned> {
        let seed = self.plan.spec.seed;
        let human_amount = t.human_demos_per_variant * t.human_variants.len();
        let robot = self.collect(
            t,
            "robot_demos",
            Embodiment::Robot,
            EpisodeKind::Demo,
            vec![t.robot_variant.clone()],
            Amount::Episodes(t.robot_demos),
            seed,
            &mut phases[0],
        )?;
        let human = self.collect(
            t,
            "human_demos",
            Embodiment::Human,
            EpisodeKind::Demo,
            t.human_variants.clone(),
            Amount::Episodes(human_amount),
            seed + 1,
            &mut phases[0],
        )?;
        let play = self.collect(
            t,
            "play",
            Embodiment::Robot,
            EpisodeKind::Play,
            t.play_variants.clone(),
            Amount::Steps(t.play_steps),
            seed + 2,
            &mut phases[0],
        )?;
        let mut planned = Planned {
            labeled: vec![],
            evals: vec![],
            loss_curves: vec![],
        };
        for masked in [true, false] {
            if !self
                .plan
                .spec
                .methods
                .iter()
                .any(|m| m.human_labels() == Some(masked))
            {
                continue;
            }
            let idm = self.idm(t, &play, masked, &mut phases[1])?;
            planned.loss_curves.push((
                format!("{} inverse model ({})", t.task, mask_name(masked)),
                idm.path("loss.png"),
            ));
            let lab = self.label(t, &idm, &human, masked, &mut phases[2])?;
            planned.labeled.push((masked, lab));
        }
        for &method in Method::ALL
            .iter()
            .filter(|m| self.plan.spec.methods.contains(m))
        {
            let human_data = method.human_labels().and_then(|masked| {
                planned
                    .labeled
                    .iter()
                    .find(|l| l.0 == masked)
                    .map(|l| l.1.clone())
            });
            let bc = self.bc(
                t,
                method,
                &robot,
                &play,
                human_data.as_ref(),
                &mut phases[3],
            )?;
            planned.loss_curves.push((
                format!("{} BC {}", t.task, method.label()),
                bc.path("loss.png"),
            ));
            planned
                .evals
                .push(self.eval(t, method, &bc, &mut phases[4])?);
        }
        Ok(planned)
    }

    #[allow(clippy::too_many_arguments)]
    fn collect(
        &self,
        t: &'a TaskSpec,
        what: &'static str,
        embodiment: Embodiment,
        kind: EpisodeKind,
        variants: Vec<String>,
        amount: Amount,
        seed: u64,
        jobs: &mut Vec<Job<'a>>,
    ) -> Result<Stage> {
        let inputs = json!({"stage": "collect", "task": t.task, "embodiment": embodiment, "kind": kind, "variants": variants, "amount": format!("{amount:?}"), "seed": seed, "sim": env!("CARGO_PKG_VERSION"), "sim_revision": handoff_sim::SIM_REVISION});
        let (stage, inputs) = Stage::new(self.out.join("data").join(&t.task).join(what), &inputs)?;
        let catalog = self.catalog;
        let work: Work = Box::new(move |s, _| {
            let task = catalog.task(&t.task)?;
            let names: Vec<&str> = variants.iter().map(String::as_str).collect();
            let request = CollectRequest::new(&t.task, &names, embodiment, kind, amount, seed);
            let bar = crate::progress::bar(amount_len(amount), &format!("collect {what}"));
            let episodes = handoff_sim::collect(catalog, &request, &|ep| {
                bar.inc(match amount {
                    Amount::Episodes(_) => 1,
                    Amount::Steps(_) => ep.len() as u64,
                })
            })?;
            bar.finish_and_clear();
            let camera = handoff_sim::camera_info(embodiment);
            let info = DatasetInfo {
                fps: handoff_sim::CONTROL_HZ as u32,
                action_space: task.action_space,
                embodiment,
                kind,
                task: t.task.clone(),
                variants,
                camera,
            };
            Dataset { info, episodes }.write(&s.dir, WriteMode::Overwrite)?;
            Ok(())
        });
        jobs.push(Job {
            name: format!("collect {} {what}", t.task),
            stage: stage.clone(),
            inputs,
            work,
        });
        Ok(stage)
    }

    fn idm(
        &self,
        t: &TaskSpec,
        play: &Stage,
        masked: bool,
        jobs: &mut Vec<Job<'a>>,
    ) -> Result<Stage> {
        let mut config = IdmTrainConfig::from_toml_file(&self.plan.idm_config)?;
        if !masked {
            config.mask = MaskSpec::none();
        }
        let steps = self.plan.spec.idm.steps;
        let inputs = json!({"stage": "idm", "config": config, "digest": file_digest(&self.plan.idm_config)?, "steps": steps, "play": play.key});
        let (stage, inputs) = Stage::new(
            self.out.join("idm").join(&t.task).join(mask_name(masked)),
            &inputs,
        )?;
        let play_dir = play.dir.clone();
        let work: Work = Box::new(move |s, resumable| {
            let play = InputDataset::read(&play_dir)?;
            handoff_learn::train_idm(&config, &[play], &s.dir, train_options(s, steps, resumable))?;
            Ok(())
        });
        jobs.push(Job {
            name: format!("train inverse model {} ({})", t.task, mask_name(masked)),
            stage: stage.clone(),
            inputs,
            work,
        });
        Ok(stage)
    }

    fn label(
        &self,
        t: &TaskSpec,
        idm: &Stage,
        human: &Stage,
        masked: bool,
        jobs: &mut Vec<Job<'a>>,
    ) -> Result<Stage> {
        let inputs = json!({"stage": "label", "idm": idm.key, "human": human.key});
        let (stage, inputs) = Stage::new(
            self.out
                .join("labeled")
                .join(&t.task)
                .join(mask_name(masked)),
            &inputs,
        )?;
        let (idm_dir, human_dir) = (idm.dir.clone(), human.dir.clone());
        let work: Work = Box::new(move |s, _| {
            let human = Dataset::read(&human_dir)?;
            let handoff_learn::Labeling {
                labeled, report, ..
            } = handoff_learn::label(&idm_dir, &human)?;
            labeled.write(&s.path("dataset"), WriteMode::Overwrite)?;
            if let Some(report) = report {
                handoff_learn::write_label_report(&s.dir, &report, &labeled)?;
            }
            Ok(())
        });
        jobs.push(Job {
            name: format!("label human demos {} ({})", t.task, mask_name(masked)),
            stage: stage.clone(),
            inputs,
            work,
        });
        Ok(stage)
    }

    fn label_quality(&self, t: &TaskSpec, lab: &Stage, masked: bool) -> Result<LabelQuality> {
        let r: handoff_learn::LabelReport = read_json(&lab.path("label_report.json"))?;
        let traces = lab.path("label_traces_0.png");
        Ok(LabelQuality {
            task: t.task.clone(),
            masked,
            l1: r.l1_per_dim.iter().map(|&v| v as f64).collect(),
            gripper_accuracy: 100.0 * r.gripper_accuracy as f64,
            sign_agreement: r
                .sign_agreement
                .iter()
                .map(|a| 100.0 * a.agreement.unwrap_or(f32::NAN) as f64)
                .collect(),
            close_lag_steps: r.mean_close_lag_steps.map(f64::from),
            traces_png: traces.is_file().then(|| self.rel(&traces)),
        })
    }

    fn bc(
        &self,
        t: &TaskSpec,
        method: Method,
        robot: &Stage,
        play: &Stage,
        human: Option<&Stage>,
        jobs: &mut Vec<Job<'a>>,
    ) -> Result<Stage> {
        let mut config = BcTrainConfig::from_toml_file(&self.plan.bc_config)?;
        if !method.masked() {
            config.mask = MaskSpec::none();
        }
        config.network.grasp_state = method.grasp_state();
        let steps = self.plan.spec.bc.steps;
        let mut sources: Vec<PathBuf> = vec![robot.dir.clone()];
        let mut keys = vec![robot.key.clone()];
        match (method, human) {
            (Method::Robot, _) => {}
            (Method::RobotPlay, _) => {
                sources.push(play.dir.clone());
                keys.push(play.key.clone());
            }
            (_, Some(h)) => {
                sources.push(h.path("dataset"));
                keys.push(h.key.clone());
            }
            (_, None) => {
                return Err(ExperimentError::Record {
                    path: self.out.clone(),
                    reason: format!("{} needs labeled human data", method.key()),
                })
            }
        }
        let inputs = json!({"stage": "bc", "method": method, "config": config, "digest": file_digest(&self.plan.bc_config)?, "steps": steps, "data": keys});
        let (stage, inputs) = Stage::new(
            self.out.join("bc").join(&t.task).join(method.key()),
            &inputs,
        )?;
        let work: Work = Box::new(move |s, resumable| {
            let datasets = sources
                .iter()
                .map(InputDataset::read)
                .collect::<handoff_learn::Result<Vec<_>>>()?;
            handoff_learn::train_bc(
                &config,
                &datasets,
                &s.dir,
                train_options(s, steps, resumable),
            )?;
            Ok(())
        });
        jobs.push(Job {
            name: format!("train BC {} {}", t.task, method.label()),
            stage: stage.clone(),
            inputs,
            work,
        });
        Ok(stage)
    }

    fn eval(
        &self,
        t: &'a TaskSpec,
        method: Method,
        bc: &Stage,
        jobs: &mut Vec<Job<'a>>,
    ) -> Result<Stage> {
        let variants = t.eval_variants();
        let inputs = json!({"stage": "eval", "bc": bc.key, "variants": variants, "trials": t.trials, "seed": self.plan.spec.seed});
        let (stage, inputs) = Stage::new(bc.path("eval"), &inputs)?;
        let (out, catalog, seed, bc_dir) = (
            self.out.clone(),
            self.catalog,
            self.plan.spec.seed,
            bc.dir.clone(),
        );
        let work: Work = Box::new(move |s, _| {
            write_json(
                &s.path("rollouts.json"),
                &rollouts(catalog, t, method, &bc_dir, &s.dir, &out, seed)?,
            )
        });
        jobs.push(Job {
            name: format!("evaluate {} {}", t.task, method.label()),
            stage: stage.clone(),
            inputs,
            work,
        });
        Ok(stage)
    }
}

/// Closed-loop rollouts of the policy in `run_dir` in every evaluation variant of `t`.
pub fn rollouts(
    catalog: &Catalog,
    t: &TaskSpec,
    method: Method,
    run_dir: &Path,
    eval_dir: &Path,
    root: &Path,
    seed: u64,
) -> Result<Vec<RolloutRecord>> {
    let task = catalog.task(&t.task)?;
    let mut policy = TrainedPolicy::load(run_dir)?;
    let mut records = vec![];
    let variants = t.eval_variants();
    for variant in &variants {
        let mut env = SimEnv::new(task, variant, Embodiment::Robot)?;
        let seeds: Vec<u64> = (0..t.trials as u64)
            .map(|i| EVAL_SEED_BASE + seed * 10_000 + i)
            .collect();
        let rolls = handoff_learn::evaluate(&mut env, &mut policy, &seeds, task.horizon, true)?;
        let mut kept = (false, false);
        for r in rolls {
            let slot = if r.success { &mut kept.0 } else { &mut kept.1 };
            let gif = match (&r.frames, *slot) {
                (Some(frames), false) if GIFS_PER_VARIANT > 0 => {
                    *slot = true;
                    let path = eval_dir.join(format!(
                        "{variant}_seed{}_{}.gif",
                        r.seed,
                        if r.success { "success" } else { "failure" }
                    ));
                    handoff_core::media::write_gif(
                        &path,
                        frames,
                        handoff_sim::CONTROL_HZ as u32,
                        1,
                    )?;
                    Some(
                        path.strip_prefix(root)
                            .unwrap_or(&path)
                            .to_string_lossy()
                            .to_string(),
                    )
                }
                _ => None,
            };
            records.push(RolloutRecord {
                task: t.task.clone(),
                method,
                variant: variant.clone(),
                seed: r.seed,
                success: r.success,
                steps: r.steps,
                gif,
            });
        }
    }
    Ok(records)
}

/// Reads a JSON record written by an earlier stage.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
        path: path.into(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ExperimentError::Record {
        path: path.into(),
        reason: e.to_string(),
    })
}

/// Writes a JSON record atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ExperimentError::Record {
        path: path.into(),
        reason: e.to_string(),
    })?;
    handoff_core::media::write_atomic(path, text.as_bytes())?;
    Ok(())
}

fn mask_name(masked: bool) -> &'static str {
    if masked {
        "masked"
    } else {
        "unmasked"
    }
}

fn amount_len(amount: Amount) -> u64 {
    match amount {
        Amount::Episodes(n) | Amount::Steps(n) => n as u64,
    }
}

/// Resume a training run interrupted after a checkpoint; otherwise start it afresh.
fn train_options(stage: &Stage, steps: Option<usize>, resumable: bool) -> RunOptions {
    let resume = resumable && RunDir::new(&stage.dir).state() != RunState::Fresh;
    RunOptions {
        on_existing: match resume {
            true => OnExisting::Resume,
            false => OnExisting::Overwrite,
        },
        steps_override: steps,
        progress: false,
    }
}
