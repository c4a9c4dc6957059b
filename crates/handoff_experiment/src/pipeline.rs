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
use handoff_learn::{BcTrainConfig, IdmTrainConfig, MaskSpec, RunOptions, TrainedPolicy};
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

/// Runs (or resumes) the experiment of `plan` in `out`.
pub fn run_experiment(plan: &Plan, catalog: &Catalog, out: &Path) -> Result<Outcome> {
    let started = Instant::now();
    let mut runner = Runner { plan, catalog, out: out.to_path_buf(), ran: vec![], cached: vec![] };
    let mut tables = vec![];
    let mut labels = vec![];
    let mut loss_curves = vec![];
    let mut gifs = vec![];
    let mut all_records = vec![];
    for task in &plan.spec.tasks {
        let done = runner.task(task)?;
        let methods: Vec<Method> = Method::ALL.into_iter().filter(|m| plan.spec.methods.contains(m)).collect();
        tables.push(task_table(&task.task, &task.robot_variant, &task.eval_variants(), &methods, &done.records));
        labels.extend(done.labels);
        loss_curves.extend(done.loss_curves);
        gifs.extend(done.records.iter().filter_map(|r| r.gif.clone().map(|g| (format!("{} {} {} seed {} ({})", r.task, r.method.key(), r.variant, r.seed, if r.success { "success" } else { "failure" }), g))));
        all_records.extend(done.records);
    }
    let records_path = out.join("rollouts.json");
    let text = serde_json::to_string_pretty(&all_records).map_err(|e| ExperimentError::Record { path: records_path.clone(), reason: e.to_string() })?;
    handoff_core::media::write_atomic(&records_path, text.as_bytes())?;
    let report = Report { name: plan.spec.name.clone(), tables, labels, loss_curves, gifs, seconds: started.elapsed().as_secs_f64() };
    write_report(&report, out)?;
    Ok(Outcome { report, ran: runner.ran, cached: runner.cached })
}

/// What one task's stages produced.
struct TaskResults {
    records: Vec<RolloutRecord>,
    labels: Vec<LabelQuality>,
    loss_curves: Vec<(String, String)>,
}

struct Runner<'a> {
    plan: &'a Plan,
    catalog: &'a Catalog,
    out: PathBuf,
    ran: Vec<String>,
    cached: Vec<String>,
}

impl Runner<'_> {
    fn rel(&self, p: &Path) -> String {
        p.strip_prefix(&self.out).unwrap_or(p).to_string_lossy().to_string()
    }

    /// Runs `work` unless the stage is done; records which happened.
    /// `work` gets the stage and whether an interrupted run of it with the same inputs can be resumed.
    fn stage(&mut self, name: String, stage: &Stage, inputs: serde_json::Value, work: impl FnOnce(&Stage, bool) -> Result<()>) -> Result<()> {
        if stage.is_done() {
            self.cached.push(name);
            return Ok(());
        }
        let resumable = stage.was_started();
        eprintln!("▶ {name}{}", if resumable { " (resuming)" } else { "" });
        let t = Instant::now();
        stage.mark_started()?;
        work(stage, resumable)?;
        let seconds = t.elapsed().as_secs_f64();
        stage.mark_done(inputs, seconds)?;
        eprintln!("✔ {name} ({seconds:.0} s)");
        self.ran.push(name);
        Ok(())
    }

    fn task(&mut self, t: &TaskSpec) -> Result<TaskResults> {
        let seed = self.plan.spec.seed;
        let human_amount = t.human_demos_per_variant * t.human_variants.len();
        let robot = self.collect(t, "robot_demos", Embodiment::Robot, EpisodeKind::Demo, vec![t.robot_variant.clone()], Amount::Episodes(t.robot_demos), seed)?;
        let human = self.collect(t, "human_demos", Embodiment::Human, EpisodeKind::Demo, t.human_variants.clone(), Amount::Episodes(human_amount), seed + 1)?;
        let play = self.collect(t, "play", Embodiment::Robot, EpisodeKind::Play, t.play_variants.clone(), Amount::Steps(t.play_steps), seed + 2)?;
        let mut results = TaskResults { records: vec![], labels: vec![], loss_curves: vec![] };
        let mut labeled: Vec<Option<Stage>> = vec![None, None];
        for masked in [true, false] {
            if !self.plan.spec.methods.iter().any(|m| m.human_labels() == Some(masked)) {
                continue;
            }
            let idm = self.idm(t, &play, masked)?;
            results.loss_curves.push((format!("{} inverse model ({})", t.task, mask_name(masked)), self.rel(&idm.path("loss.png"))));
            let lab = self.label(t, &idm, &human, masked)?;
            results.labels.push(self.label_quality(t, &lab, masked)?);
            labeled[usize::from(!masked)] = Some(lab);
        }
        for &method in Method::ALL.iter().filter(|m| self.plan.spec.methods.contains(m)) {
            let human_data = method.human_labels().and_then(|masked| labeled[usize::from(!masked)].clone());
            let bc = self.bc(t, method, &robot, &play, human_data.as_ref())?;
            results.loss_curves.push((format!("{} BC {}", t.task, method.label()), self.rel(&bc.path("loss.png"))));
            results.records.extend(self.eval(t, method, &bc)?);
        }
        Ok(results)
    }

    #[allow(clippy::too_many_arguments)]
    fn collect(&mut self, t: &TaskSpec, what: &str, embodiment: Embodiment, kind: EpisodeKind, variants: Vec<String>, amount: Amount, seed: u64) -> Result<Stage> {
        let inputs = json!({"stage": "collect", "task": t.task, "embodiment": embodiment, "kind": kind, "variants": variants, "amount": format!("{amount:?}"), "seed": seed, "sim": env!("CARGO_PKG_VERSION")});
        let (stage, inputs) = Stage::new(self.out.join("data").join(&t.task).join(what), &inputs)?;
        let catalog = self.catalog;
        self.stage(format!("collect {} {what}", t.task), &stage, inputs, |s, _| {
            let task = catalog.task(&t.task)?;
            let names: Vec<&str> = variants.iter().map(String::as_str).collect();
            let request = CollectRequest::new(&t.task, &names, embodiment, kind, amount, seed);
            let bar = crate::progress::bar(amount_len(amount), &format!("collect {what}"));
            let episodes = handoff_sim::collect(catalog, &request, &|ep| bar.inc(match amount { Amount::Episodes(_) => 1, Amount::Steps(_) => ep.len() as u64 }))?;
            bar.finish_and_clear();
            let info = DatasetInfo {
                fps: handoff_sim::CONTROL_HZ as u32,
                action_space: task.action_space,
                embodiment,
                kind,
                task: t.task.clone(),
                variants,
                camera: handoff_sim::camera_info(embodiment),
            };
            Dataset { info, episodes }.write(&s.dir, WriteMode::Overwrite)?;
            Ok(())
        })?;
        Ok(stage)
    }

    fn idm(&mut self, t: &TaskSpec, play: &Stage, masked: bool) -> Result<Stage> {
        let mut config = IdmTrainConfig::from_toml_file(&self.plan.idm_config)?;
        if !masked {
            config.mask = MaskSpec::none();
        }
        let steps = self.plan.spec.idm.steps;
        let inputs = json!({"stage": "idm", "config": config, "digest": file_digest(&self.plan.idm_config)?, "steps": steps, "play": play.key});
        let (stage, inputs) = Stage::new(self.out.join("idm").join(&t.task).join(mask_name(masked)), &inputs)?;
        self.stage(format!("train inverse model {} ({})", t.task, mask_name(masked)), &stage, inputs, |s, resumable| {
            let play = Dataset::read(&play.dir)?;
            handoff_learn::train_idm(&config, &[play], &s.dir, train_options(s, steps, resumable))?;
            Ok(())
        })?;
        Ok(stage)
    }

    fn label(&mut self, t: &TaskSpec, idm: &Stage, human: &Stage, masked: bool) -> Result<Stage> {
        let inputs = json!({"stage": "label", "idm": idm.key, "human": human.key});
        let (stage, inputs) = Stage::new(self.out.join("labeled").join(&t.task).join(mask_name(masked)), &inputs)?;
        self.stage(format!("label human demos {} ({})", t.task, mask_name(masked)), &stage, inputs, |s, _| {
            s.clear()?;
            let human = Dataset::read(&human.dir)?;
            let (labeled, report) = handoff_learn::label(&idm.dir, &human)?;
            labeled.write(&s.path("dataset"), WriteMode::Overwrite)?;
            if let Some(report) = report {
                handoff_learn::write_label_report(&s.dir, &report, &labeled)?;
            }
            Ok(())
        })?;
        Ok(stage)
    }

    fn label_quality(&self, t: &TaskSpec, lab: &Stage, masked: bool) -> Result<LabelQuality> {
        let path = lab.path("label_report.json");
        let text = std::fs::read_to_string(&path).map_err(|source| ExperimentError::Io { path: path.clone(), source })?;
        let r: handoff_learn::LabelReport = serde_json::from_str(&text).map_err(|e| ExperimentError::Record { path: path.clone(), reason: e.to_string() })?;
        let traces = lab.path("label_traces_0.png");
        Ok(LabelQuality {
            task: t.task.clone(),
            masked,
            l1: r.l1_per_dim.iter().map(|&v| v as f64).collect(),
            gripper_accuracy: 100.0 * r.gripper_accuracy as f64,
            sign_agreement: r.sign_agreement.iter().map(|a| 100.0 * a.agreement.unwrap_or(f32::NAN) as f64).collect(),
            traces_png: traces.is_file().then(|| self.rel(&traces)),
        })
    }

    fn bc(&mut self, t: &TaskSpec, method: Method, robot: &Stage, play: &Stage, human: Option<&Stage>) -> Result<Stage> {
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
            (_, None) => return Err(ExperimentError::Record { path: self.out.clone(), reason: format!("{} needs labeled human data", method.key()) }),
        }
        let inputs = json!({"stage": "bc", "method": method, "config": config, "digest": file_digest(&self.plan.bc_config)?, "steps": steps, "data": keys});
        let (stage, inputs) = Stage::new(self.out.join("bc").join(&t.task).join(method.key()), &inputs)?;
        self.stage(format!("train BC {} {}", t.task, method.label()), &stage, inputs, |s, resumable| {
            let datasets = sources.iter().map(|p| Dataset::read(p)).collect::<std::result::Result<Vec<_>, _>>()?;
            handoff_learn::train_bc(&config, &datasets, &s.dir, train_options(s, steps, resumable))?;
            Ok(())
        })?;
        Ok(stage)
    }

    fn eval(&mut self, t: &TaskSpec, method: Method, bc: &Stage) -> Result<Vec<RolloutRecord>> {
        let variants = t.eval_variants();
        let inputs = json!({"stage": "eval", "bc": bc.key, "variants": variants, "trials": t.trials, "seed": self.plan.spec.seed});
        let (stage, inputs) = Stage::new(bc.path("eval"), &inputs)?;
        let records_path = stage.path("rollouts.json");
        let out = self.out.clone();
        let catalog = self.catalog;
        let seed = self.plan.spec.seed;
        self.stage(format!("evaluate {} {}", t.task, method.label()), &stage, inputs, |s, _| {
            let records = rollouts(catalog, t, method, &bc.dir, &s.dir, &out, seed)?;
            let text = serde_json::to_string_pretty(&records).map_err(|e| ExperimentError::Record { path: records_path.clone(), reason: e.to_string() })?;
            handoff_core::media::write_atomic(&records_path, text.as_bytes())?;
            Ok(())
        })?;
        let text = std::fs::read_to_string(&records_path).map_err(|source| ExperimentError::Io { path: records_path.clone(), source })?;
        serde_json::from_str(&text).map_err(|e| ExperimentError::Record { path: records_path, reason: e.to_string() })
    }
}

/// Closed-loop rollouts of the policy in `run_dir` in every evaluation variant of `t`.
pub fn rollouts(catalog: &Catalog, t: &TaskSpec, method: Method, run_dir: &Path, eval_dir: &Path, root: &Path, seed: u64) -> Result<Vec<RolloutRecord>> {
    let task = catalog.task(&t.task)?;
    let mut policy = TrainedPolicy::load(run_dir)?;
    let mut records = vec![];
    let variants = t.eval_variants();
    let bar = crate::progress::bar((variants.len() * t.trials) as u64, &format!("evaluate {}", method.key()));
    for variant in &variants {
        let mut env = SimEnv::new(task, variant, Embodiment::Robot)?;
        let seeds: Vec<u64> = (0..t.trials as u64).map(|i| EVAL_SEED_BASE + seed * 10_000 + i).collect();
        let rolls = handoff_learn::evaluate(&mut env, &mut policy, &seeds, task.horizon, true)?;
        bar.inc(rolls.len() as u64);
        let mut kept = (false, false);
        for r in rolls {
            let slot = if r.success { &mut kept.0 } else { &mut kept.1 };
            let gif = match (&r.frames, *slot) {
                (Some(frames), false) if GIFS_PER_VARIANT > 0 => {
                    *slot = true;
                    let path = eval_dir.join(format!("{variant}_seed{}_{}.gif", r.seed, if r.success { "success" } else { "failure" }));
                    handoff_core::media::write_gif(&path, frames, handoff_sim::CONTROL_HZ as u32, 2)?;
                    Some(path.strip_prefix(root).unwrap_or(&path).to_string_lossy().to_string())
                }
                _ => None,
            };
            records.push(RolloutRecord { task: t.task.clone(), method, variant: variant.clone(), seed: r.seed, success: r.success, steps: r.steps, gif });
        }
    }
    bar.finish_and_clear();
    Ok(records)
}

fn mask_name(masked: bool) -> &'static str {
    if masked { "masked" } else { "unmasked" }
}

fn amount_len(amount: Amount) -> u64 {
    match amount {
        Amount::Episodes(n) | Amount::Steps(n) => n as u64,
    }
}

/// Resume a training run interrupted after a checkpoint; otherwise start it afresh.
fn train_options(stage: &Stage, steps: Option<usize>, resumable: bool) -> RunOptions {
    let resume = resumable && stage.path("checkpoint").join("state.json").is_file();
    RunOptions { overwrite: !resume, resume, steps_override: steps, progress: true }
}
