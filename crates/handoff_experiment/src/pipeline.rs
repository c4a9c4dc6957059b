//! Running an experiment: claim the folder, plan every stage, run them phase by phase, and
//! write the report from what the stages left (see [`crate::layout`] for the folder).
use crate::error::Result;
use crate::eval::ROLLOUTS_FILE;
use crate::jobs::{checks_idm, plan_jobs, run_jobs};
use crate::layout::ExperimentDir;
use crate::method::{Images, Method};
use crate::report::{
    task_table, write_report, Figure, LabelQuality, LossCurve, Report, RolloutRecord,
};
use crate::spec::{Plan, TaskPlan};
use crate::stage::{read_json, write_json, Stage};
use handoff_sim::Catalog;
use std::path::Path;
use std::time::Instant;

/// How a run went: the report and which stages ran or came from the cache.
pub struct Outcome {
    /// The report written to the experiment folder.
    pub report: Report,
    /// Stages that ran, in plan order.
    pub ran: Vec<String>,
    /// Stages skipped because their inputs had not changed, in plan order.
    pub cached: Vec<String>,
}

/// Methods whose rollout GIFs the report inlines (all GIFs stay in each method's `eval/` folder).
const REPORT_GIF_METHODS: [Method; 2] = [Method::Robot, Method::Ours];

/// Runs (or resumes) the experiment of `plan` in `out`.
///
/// The folder is claimed first (locked, marked as an experiment); every stage's key is computed
/// up front from its typed inputs and its upstream stages' keys; then the stages run phase by
/// phase, each skipped when its record matches and its outputs are there.
pub fn run_experiment(plan: &Plan, catalog: &Catalog, out: &Path) -> Result<Outcome> {
    let started = Instant::now();
    let dir = ExperimentDir::new(out);
    let _lock = dir.claim()?;
    let jobs = plan_jobs(plan, &dir)?;
    let stages: Vec<Stage> = jobs.iter().map(|j| j.stage.clone()).collect();
    let log = run_jobs(jobs, catalog)?;
    let mut report = Report::empty(&plan.name);
    report.stage_seconds = stages.iter().filter_map(Stage::recorded_seconds).sum();
    let mut all_records = vec![];
    for task in &plan.tasks {
        all_records.extend(add_task(&mut report, plan, task, &dir)?);
    }
    write_json(&dir.file(ROLLOUTS_FILE), &all_records)?;
    report.seconds = started.elapsed().as_secs_f64();
    write_report(&report, &dir)?;
    Ok(Outcome {
        report,
        ran: log.ran,
        cached: log.cached,
    })
}

/// Adds one task's tables (the paper's methods, then the diagnostics), label quality, loss curves and GIFs; returns its rollout records.
fn add_task(
    report: &mut Report,
    plan: &Plan,
    task: &TaskPlan,
    dir: &ExperimentDir,
) -> Result<Vec<RolloutRecord>> {
    let name = &task.id;
    let mut records: Vec<RolloutRecord> = vec![];
    for &m in &plan.methods {
        records.extend(read_json::<Vec<RolloutRecord>>(
            &dir.eval(name, m).join(ROLLOUTS_FILE),
        )?);
    }
    // Records name the entry (its id), so two entries of one task stay apart.
    for r in &mut records {
        r.task.clone_from(name);
    }
    let (diagnostics, paper): (Vec<Method>, Vec<Method>) =
        plan.methods.iter().partition(|m| m.is_diagnostic());
    let table = |methods: &[Method]| {
        task_table(
            name,
            &task.robot_variant,
            task.robot_subtask.as_deref(),
            &task.eval.variants,
            methods,
            &records,
        )
    };
    report.tables.push(table(&paper));
    if !diagnostics.is_empty() {
        report.diagnostics.push(table(&diagnostics));
    }
    for images in plan.idm_images() {
        report.labels.push(label_quality(name, images, dir)?);
        if checks_idm(plan) {
            let check = dir.idm_check(name, images);
            let quality = label_quality_at(name, images, &check, dir)?;
            report.labels.push(quality.of_robot_demos());
        }
        if task.play_from.is_some() {
            continue; // the inverse model is the other task's, and its curve is shown there
        }
        let run = dir.idm(name, images);
        report.loss_curves.push(loss_curve(
            format!("{name} inverse model ({})", images.name()),
            &run,
            dir,
        ));
    }
    if plan.uses_cyclegan() {
        let labels = dir.translated_labels(name);
        report
            .labels
            .push(label_quality_at(name, Images::Unmasked, &labels, dir)?.of_translations());
        let run = dir.cyclegan(name);
        report.loss_curves.push(loss_curve(
            format!("{name} CycleGAN (validation: cycle L1)"),
            &run,
            dir,
        ));
        report.translations.push(Figure {
            title: format!(
                "{name}: human | CycleGAN translation | masked ({})",
                cyclegan_size(plan)
            ),
            path: dir.rel(&dir.translation_sheet(name)),
        });
    }
    for &m in &plan.methods {
        let title = format!("{name} BC {}", m.label());
        report
            .loss_curves
            .push(loss_curve(title, &dir.bc(name, m), dir));
    }
    let shown = records
        .iter()
        .filter(|r| REPORT_GIF_METHODS.contains(&r.method));
    report.gifs.extend(shown.filter_map(gif_figure));
    Ok(records)
}

/// The CycleGAN's size and training length, as the report states them.
fn cyclegan_size(plan: &Plan) -> String {
    let Some(c) = &plan.cyclegan else {
        return String::new();
    };
    format!(
        "CycleGAN of {} generator filters, {} residual blocks, {} discriminator filters; {} steps of batch {}",
        c.network.generator_filters,
        c.network.residual_blocks,
        c.network.discriminator_filters,
        c.train.steps,
        c.train.batch_size
    )
}

fn label_quality(task: &str, images: Images, dir: &ExperimentDir) -> Result<LabelQuality> {
    label_quality_at(task, images, &dir.labels(task, images), dir)
}

/// The label quality recorded in the labeling stage folder `labels`.
fn label_quality_at(
    task: &str,
    images: Images,
    labels: &Path,
    dir: &ExperimentDir,
) -> Result<LabelQuality> {
    let files = handoff_learn::LabelReportFiles::new(labels);
    let r: handoff_learn::LabelReport = read_json(&files.report())?;
    let traces = files.traces(0);
    let traces_png = traces.is_file().then(|| dir.rel(&traces));
    Ok(LabelQuality::new(task, images, &r, traces_png))
}

fn loss_curve(title: String, run: &Path, dir: &ExperimentDir) -> LossCurve {
    LossCurve {
        title,
        run: dir.rel(run),
        png: dir.rel(&handoff_learn::RunDir::new(run).loss_plot()),
    }
}

fn gif_figure(r: &RolloutRecord) -> Option<Figure> {
    let outcome = if r.success { "success" } else { "failure" };
    r.gif.clone().map(|path| Figure {
        title: format!(
            "{} {} {} seed {} ({outcome})",
            r.task,
            r.method.key(),
            r.variant,
            r.seed
        ),
        path,
    })
}
