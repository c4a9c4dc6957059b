//! The report: tables computed from the rollout records, written as `report.md`, a
//! self-contained `report.html` (charts inlined as SVG, GIFs as data URIs), `report.json`,
//! `bar_plot.svg`, and printed on the terminal.
mod html;
pub mod svg;

use crate::error::{ExperimentError, Result};
use crate::eval::PolicyRollout;
use crate::layout::ExperimentDir;
use crate::method::{Images, Method};
use crate::rate::paired_difference;
pub use crate::rate::Rate;
use handoff_learn::plot::{BarSeries, Bars, Chart, Marks, PALETTE};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;

pub use html::{html, Page};

/// One closed-loop rollout, as recorded by the evaluation stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutRecord {
    /// Task name (in an experiment's report and `rollouts.json`: the task's entry, its `id`).
    pub task: String,
    /// The method whose policy acted.
    pub method: Method,
    /// Variant evaluated in.
    pub variant: String,
    /// Episode seed.
    pub seed: u64,
    /// Whether the task was solved.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// Whether each of the task's subtasks was done, by name (empty without subtasks).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub subtasks: BTreeMap<String, bool>,
    /// A GIF of the rollout, relative to the experiment folder, where one was kept.
    pub gif: Option<String>,
    /// Beside the GIF, a PNG of the actions the policy commanded at each step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_trace: Option<String>,
}

impl RolloutRecord {
    /// The record of a rollout of `method`'s policy.
    pub fn new(method: Method, r: PolicyRollout) -> Self {
        RolloutRecord {
            task: r.task,
            method,
            variant: r.variant,
            seed: r.seed,
            success: r.success,
            steps: r.steps,
            subtasks: r.subtasks,
            gif: r.gif,
            action_trace: r.action_trace,
        }
    }
}

/// One task's table: variants as rows, methods as columns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskTable {
    /// Task name.
    pub task: String,
    /// The variant of the robot demos (grey row).
    pub robot_variant: String,
    /// Column order.
    pub methods: Vec<Method>,
    /// Task generalization: the subtask the robot demos performed and, per method, how often
    /// its policy did that subtask during the rollouts of the whole task (the paper's grey
    /// italic row). `None`: the robot demos did the whole task.
    pub robot_subtask: Option<(String, Vec<Rate>)>,
    /// Row per variant: name and one rate per method.
    pub rows: Vec<(String, Vec<Rate>)>,
    /// One per method, pooled over what the robot demos never showed: the other variants
    /// (environment generalization), or every variant when the robot demos did only a subtask
    /// (task generalization: the whole task is new to them).
    pub out_of_distribution: Vec<Rate>,
    /// One per method: for each start (episode seed) of the pooled rollouts, the fraction of its
    /// rollouts that succeeded, by seed (what [`comparisons`] pairs).
    #[serde(skip)]
    pub out_of_distribution_by_start: Vec<Vec<(u64, f64)>>,
}

impl TaskTable {
    /// The name of the pooled row.
    fn pooled_name(&self) -> &'static str {
        if self.robot_subtask.is_some() {
            "whole task, every variant"
        } else {
            "out-of-distribution"
        }
    }
}

/// Builds the table of one task from its rollout records; `robot_subtask` names the subtask
/// the robot demos performed (task generalization).
pub fn task_table(
    task: &str,
    robot_variant: &str,
    robot_subtask: Option<&str>,
    variants: &[String],
    methods: &[Method],
    records: &[RolloutRecord],
) -> TaskTable {
    let of_method = |m: Method| {
        records
            .iter()
            .filter(move |r| r.task == task && r.method == m && variants.contains(&r.variant))
    };
    let of = |m: Method, keep: &dyn Fn(&str) -> bool| {
        Rate::of(of_method(m).filter(|r| keep(&r.variant)).map(|r| r.success))
    };
    let robot_subtask = robot_subtask.map(|sub| {
        let rates = methods
            .iter()
            .map(|&m| Rate::of(of_method(m).filter_map(|r| r.subtasks.get(sub).copied())))
            .collect();
        (sub.to_string(), rates)
    });
    let new_to_robot = |x: &str| robot_subtask.is_some() || x != robot_variant;
    let rows = variants
        .iter()
        .map(|v| {
            (
                v.clone(),
                methods.iter().map(|&m| of(m, &|x| x == v)).collect(),
            )
        })
        .collect();
    let out_of_distribution = methods.iter().map(|&m| of(m, &new_to_robot)).collect();
    let out_of_distribution_by_start = methods
        .iter()
        .map(|&m| by_start(of_method(m).filter(|r| new_to_robot(&r.variant))))
        .collect();
    TaskTable {
        task: task.into(),
        robot_variant: robot_variant.into(),
        methods: methods.to_vec(),
        robot_subtask,
        rows,
        out_of_distribution,
        out_of_distribution_by_start,
    }
}

/// Per episode seed (ascending), the fraction of `records` with that seed that succeeded.
fn by_start<'a>(records: impl Iterator<Item = &'a RolloutRecord>) -> Vec<(u64, f64)> {
    let mut counts: BTreeMap<u64, (usize, usize)> = BTreeMap::new();
    for r in records {
        let (n, k) = counts.entry(r.seed).or_default();
        *n += 1;
        *k += usize::from(r.success);
    }
    counts
        .into_iter()
        .map(|(seed, (n, k))| (seed, k as f64 / n as f64))
        .collect()
}

/// The starts two methods share, as (first's fraction, second's fraction) pairs.
fn paired_starts(a: &[(u64, f64)], b: &[(u64, f64)]) -> Vec<(f64, f64)> {
    let b: BTreeMap<u64, f64> = b.iter().copied().collect();
    a.iter()
        .filter_map(|(seed, fa)| Some((*fa, *b.get(seed)?)))
        .collect()
}

/// What a label-quality row's inverse model labeled, and against which truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Labeled {
    /// The human demos, against the simulator's true actions.
    HumanDemos,
    /// The CycleGAN's translations of the human demos (labeled unmasked), against the same.
    Translations,
    /// The robot demos, against the actions they recorded: in the robot's own domain, so where
    /// these labels shrink too the model cannot see the motion, and where only the human rows
    /// do, the person's video differs.
    RobotDemos,
}

/// Label quality of one inverse model, as the labeling stage measured it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LabelQuality {
    /// Task name.
    pub task: String,
    /// The images the inverse model saw.
    pub images: Images,
    /// What the inverse model labeled.
    pub labeled: Labeled,
    /// Mean L1 error per action dimension.
    pub l1: Vec<f64>,
    /// Gripper accuracy, %.
    pub gripper_accuracy_pct: f64,
    /// Sign agreement per translation axis on moving steps, %; none for an axis without any.
    pub sign_agreement_pct: Vec<Option<f64>>,
    /// Slope of the labels on the true command per translation axis (1: magnitudes kept).
    pub slopes: Vec<Option<f64>>,
    /// Mean steps from the true first close to the first labeled close (positive: labels lag).
    pub close_lag_steps: Option<f64>,
    /// The traces plot, relative to the experiment folder.
    pub traces_png: Option<String>,
}

impl LabelQuality {
    /// The quality of `images`' labels of `task`, from the labeling stage's report (fractions
    /// there, percentages here).
    pub fn new(
        task: &str,
        images: Images,
        r: &handoff_learn::LabelReport,
        traces_png: Option<String>,
    ) -> Self {
        LabelQuality {
            task: task.into(),
            images,
            labeled: Labeled::HumanDemos,
            l1: r.l1_per_dim.iter().map(|&v| v as f64).collect(),
            gripper_accuracy_pct: 100.0 * r.gripper_accuracy as f64,
            sign_agreement_pct: r
                .sign_agreement
                .iter()
                .map(|a| a.agreement.map(|f| 100.0 * f as f64))
                .collect(),
            slopes: r
                .sign_agreement
                .iter()
                .map(|a| a.slope.map(f64::from))
                .collect(),
            close_lag_steps: r.mean_close_lag_steps.map(f64::from),
            traces_png,
        }
    }

    /// The same, for the CycleGAN's translations.
    pub fn of_translations(self) -> Self {
        LabelQuality {
            labeled: Labeled::Translations,
            ..self
        }
    }

    /// The same, for the robot demos against their recorded actions.
    pub fn of_robot_demos(self) -> Self {
        LabelQuality {
            labeled: Labeled::RobotDemos,
            ..self
        }
    }

    /// What was labeled, for the tables: the images, the CycleGAN's translations, or the robot
    /// demos.
    pub fn name(&self) -> String {
        match self.labeled {
            Labeled::HumanDemos => self.images.name().to_string(),
            Labeled::Translations => "cyclegan-translated (unmasked)".to_string(),
            Labeled::RobotDemos => format!("{}, robot demos' own actions", self.images.name()),
        }
    }

    /// Sign agreement rounded for the tables (`NaN` for an axis without moving steps).
    pub(crate) fn sign_agreement_text(&self) -> String {
        let pct: Vec<f64> = self
            .sign_agreement_pct
            .iter()
            .map(|a| a.unwrap_or(f64::NAN))
            .collect();
        format!("{:?}", round(&pct))
    }

    /// Label-on-truth slopes with two decimals (`n/a` for an axis whose truth never varies).
    pub(crate) fn slope_text(&self) -> String {
        let parts: Vec<String> = self
            .slopes
            .iter()
            .map(|s| s.map_or("n/a".into(), |v| format!("{v:.2}")))
            .collect();
        format!("[{}]", parts.join(", "))
    }
}

/// A figure of the report: a title and a file relative to the experiment folder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Figure {
    /// Caption.
    pub title: String,
    /// The file (PNG or GIF), relative to the experiment folder.
    pub path: String,
}

/// The loss curve of one training run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LossCurve {
    /// Caption.
    pub title: String,
    /// The run folder, relative to the experiment folder.
    pub run: String,
    /// Its `loss.png`, relative to the experiment folder.
    pub png: String,
}

/// Everything the report shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// Experiment name.
    pub name: String,
    /// One table per task: the paper's methods only.
    pub tables: Vec<TaskTable>,
    /// One table per task of the diagnostic methods (simulator ground truth), where the spec
    /// has any; never part of [`Report::tables`] or the bar chart.
    pub diagnostics: Vec<TaskTable>,
    /// Label quality per task and inverse model.
    pub labels: Vec<LabelQuality>,
    /// Loss curves of every training run.
    pub loss_curves: Vec<LossCurve>,
    /// Rollout GIFs.
    pub gifs: Vec<Figure>,
    /// CycleGAN contact sheets (human | translated | masked), one per task with the method.
    pub translations: Vec<Figure>,
    /// Wall-clock seconds the run took (stages skipped from cache take ~0).
    pub seconds: f64,
    /// The stages' own seconds, summed over every stage of the experiment, whichever run
    /// computed it: what the experiment cost from nothing, in stage time (stages run up to
    /// `jobs::WORKERS` at a time, so its wall clock from nothing is less).
    pub stage_seconds: f64,
}

impl Report {
    /// The report of experiment `name` before anything is added to it.
    pub fn empty(name: &str) -> Report {
        Report {
            name: name.into(),
            tables: vec![],
            diagnostics: vec![],
            labels: vec![],
            loss_curves: vec![],
            gifs: vec![],
            translations: vec![],
            seconds: 0.0,
            stage_seconds: 0.0,
        }
    }
}

/// The best mean of a row; a row where every method failed has no best (nothing is bold).
fn best(rates: &[Rate]) -> f64 {
    let top = rates
        .iter()
        .map(|r| r.mean_pct)
        .fold(f64::NEG_INFINITY, f64::max);
    if top > 0.0 {
        top
    } else {
        f64::NAN
    }
}

/// The paper-style comparison lines: ours against each other method on out-of-distribution
/// variants, the interval over the starts both were evaluated from ([`paired_difference`]).
pub fn comparisons(table: &TaskTable) -> Vec<String> {
    let Some(ours) = table.methods.iter().position(|m| *m == Method::Ours) else {
        return vec![];
    };
    let o = table.out_of_distribution[ours];
    let starts = &table.out_of_distribution_by_start;
    (0..table.methods.len())
        .filter(|&i| i != ours)
        .map(|i| {
            let (m, r) = (table.methods[i], table.out_of_distribution[i]);
            let pairs = paired_starts(&starts[ours], &starts[i]);
            format!(
                "ours − {}: {} over {} starts ({:.1} vs {:.1})",
                m.label(),
                paired_difference(&pairs).text(),
                pairs.len(),
                o.mean_pct,
                r.mean_pct
            )
        })
        .collect()
}

/// The paper's last rows (Table 1): per method, the mean over a group's tasks of each task's
/// pooled success (out of distribution, or the whole task for task generalization).
#[derive(Clone, Debug, PartialEq)]
pub struct GroupAverage {
    /// "environment generalization" or "task generalization".
    pub group: &'static str,
    /// What each task's pooled rate is: "out-of-distribution" or "whole-task".
    pub pooled: &'static str,
    /// The tasks averaged.
    pub tasks: Vec<String>,
    /// Column order.
    pub methods: Vec<Method>,
    /// Per method: the mean of the tasks' pooled rates, % (each task counts once, as in the
    /// paper), and its standard error, √(Σ s.e.²) / tasks.
    pub rates: Vec<(f64, f64)>,
    /// What the paper reports for its four tasks, as (method, %), for the methods it ran.
    pub paper: &'static [(Method, f64)],
}

/// The paper's environment-generalization averages over its four tasks (Table 1, left).
const PAPER_ENV_GEN: &[(Method, f64)] = &[
    (Method::Robot, 5.23),
    (Method::RobotPlay, 23.75),
    (Method::CycleGan, 37.92),
    (Method::Ours, 63.64),
];
/// The paper's task-generalization averages over its four tasks (Table 1, right).
const PAPER_TASK_GEN: &[(Method, f64)] = &[
    (Method::Robot, 0.0),
    (Method::RobotPlay, 8.75),
    (Method::CycleGan, 12.5),
    (Method::Ours, 58.75),
];

/// The averages of each group with two or more tasks that share their methods.
pub fn averages(report: &Report) -> Vec<GroupAverage> {
    group_averages(&report.tables, true)
}

/// The same averages over the diagnostic tables (no paper row: the paper could not run them).
pub fn diagnostic_averages(report: &Report) -> Vec<GroupAverage> {
    group_averages(&report.diagnostics, false)
}

/// The averages of `tables` per group, with the paper's rows where `paper` is set.
fn group_averages(tables: &[TaskTable], paper: bool) -> Vec<GroupAverage> {
    let groups = [
        (
            "environment generalization",
            "out-of-distribution",
            false,
            PAPER_ENV_GEN,
        ),
        ("task generalization", "whole-task", true, PAPER_TASK_GEN),
    ];
    groups
        .into_iter()
        .filter_map(|(group, pooled, task_gen, paper_rows)| {
            let tables: Vec<&TaskTable> = tables
                .iter()
                .filter(|t| t.robot_subtask.is_some() == task_gen)
                .collect();
            let methods = tables.first()?.methods.clone();
            if tables.len() < 2 || tables.iter().any(|t| t.methods != methods) {
                return None;
            }
            let k = tables.len() as f64;
            let rates = (0..methods.len())
                .map(|i| {
                    let rates = tables.iter().map(|t| t.out_of_distribution[i]);
                    let mean = rates.clone().map(|r| r.mean_pct).sum::<f64>() / k;
                    let se = rates.map(|r| r.stderr_pct.powi(2)).sum::<f64>().sqrt() / k;
                    (mean, se)
                })
                .collect();
            Some(GroupAverage {
                group,
                pooled,
                tasks: tables.iter().map(|t| t.task.clone()).collect(),
                methods,
                rates,
                paper: if paper { paper_rows } else { &[] },
            })
        })
        .collect()
}

impl GroupAverage {
    /// Per method, the mean ± standard error as the tables show rates.
    fn cells(&self) -> Vec<String> {
        self.rates
            .iter()
            .map(|(m, se)| format!("{m:.1} ± {se:.1}"))
            .collect()
    }

    /// Per method, the paper's average, or "–" for a method it did not run.
    fn paper_cells(&self) -> Vec<String> {
        self.methods
            .iter()
            .map(|m| {
                self.paper
                    .iter()
                    .find(|(p, _)| p == m)
                    .map_or("–".into(), |(_, v)| format!("{v:.2}"))
            })
            .collect()
    }

    /// The line under the table: what was averaged, and what the paper's row is.
    fn note(&self) -> String {
        let paper = if self.paper.is_empty() {
            ""
        } else {
            "; the paper's row is its average over its own four tasks"
        };
        format!(
            "Mean over the {} {} tasks ({}) of each task's {} rate, each task counting once as in \
             the paper's last row{paper}.",
            self.tasks.len(),
            self.group,
            self.tasks.join(", "),
            self.pooled
        )
    }
}

/// The heading of the averages.
pub const AVERAGES_TITLE: &str = "Averages over tasks";

fn md_averages(a: &GroupAverage) -> String {
    let labels: Vec<&str> = a.methods.iter().map(|m| m.label()).collect();
    let paper = if a.paper.is_empty() {
        String::new()
    } else {
        format!("| the paper | {} |\n", a.paper_cells().join(" | "))
    };
    format!(
        "| {} | {} |\n|---|{}\n| average | {} |\n{paper}\n{}\n",
        a.group,
        labels.join(" | "),
        "---|".repeat(a.methods.len()),
        a.cells().join(" | "),
        a.note()
    )
}

/// The terminal text of the report.
pub fn terminal_text(report: &Report) -> String {
    let mut s = String::new();
    for t in &report.tables {
        terminal_table(&mut s, t, "");
        for c in comparisons(t) {
            let _ = writeln!(s, "  {c}");
        }
    }
    for a in averages(report) {
        let _ = writeln!(s, "\n{} average over {} tasks:", a.group, a.tasks.len());
        for ((m, cell), paper) in a.methods.iter().zip(a.cells()).zip(a.paper_cells()) {
            let _ = writeln!(s, "  {:<16}{cell:>14}   (paper {paper})", m.key());
        }
    }
    for t in &report.diagnostics {
        terminal_table(&mut s, t, &format!("{DIAGNOSTICS_TITLE}: "));
    }
    for l in &report.labels {
        let _ = writeln!(s, "\ninverse model ({}, {}): gripper accuracy {:.1}%, first close {} steps late, sign agreement {}%, slope of labels on truth {}, L1 {:?}",
            l.task, l.name(), l.gripper_accuracy_pct, lag_text(l), l.sign_agreement_text(), l.slope_text(), round(&l.l1));
    }
    s
}

/// The heading of the label-quality table.
pub const LABELS_TITLE: &str = "Inverse-model label quality";

/// What the label-quality table's rows measure.
pub const LABELS_NOTE: &str = "Each inverse model labels the held-out human demos, judged \
    against the simulator's true actions, and the robot demos (rows marked \"robot demos' own \
    actions\"), judged against the actions the robot recorded. The robot demos are the robot's \
    own domain: where their labels are good and the human demos' are not, the person's video \
    differs from the robot's; where both shrink (slope below 1), the model cannot see the motion \
    in the image.";

/// The heading of the diagnostic tables.
pub const DIAGNOSTICS_TITLE: &str = "Diagnostics (simulator ground truth)";

/// One table on the terminal, its heading prefixed by `prefix`.
fn terminal_table(s: &mut String, t: &TaskTable, prefix: &str) {
    let _ = writeln!(
        s,
        "\n{prefix}{} (robot demos in {}; success % ± s.e.)",
        t.task, t.robot_variant
    );
    // A column fits its method's key and two spaces (at least 16 wide).
    let widths: Vec<usize> = t
        .methods
        .iter()
        .map(|m| (m.key().len() + 2).max(16))
        .collect();
    let _ = write!(s, "{:<22}", "variant");
    for (m, w) in t.methods.iter().zip(&widths) {
        let _ = write!(s, "{:>w$}", m.key());
    }
    let _ = writeln!(s);
    let ood = (t.pooled_name().to_string(), t.out_of_distribution.clone());
    let subtask = t
        .robot_subtask
        .as_ref()
        .map(|(sub, rates)| (format!("({sub}: robot demos' task)"), rates.clone()));
    for (v, rates) in subtask.iter().chain(&t.rows).chain(std::iter::once(&ood)) {
        let name = if *v == t.robot_variant && t.robot_subtask.is_none() {
            format!("{v} (robot)")
        } else {
            v.clone()
        };
        let _ = write!(s, "{name:<22}");
        for (r, w) in rates.iter().zip(&widths) {
            let _ = write!(s, "{:>w$}", r.text());
        }
        let _ = writeln!(s);
    }
}

/// The close lag as a signed number of steps, or `n/a`.
fn lag_text(l: &LabelQuality) -> String {
    l.close_lag_steps
        .map_or_else(|| "n/a".to_string(), |v| format!("{v:+.2}"))
}

pub(crate) fn round(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1000.0).round() / 1000.0).collect()
}

fn md_table(t: &TaskTable) -> String {
    let mut s = format!(
        "| variant | {} |\n|---|{}\n",
        t.methods
            .iter()
            .map(|m| m.label())
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(t.methods.len())
    );
    let ood = (
        format!("**{} mean**", t.pooled_name()),
        t.out_of_distribution.clone(),
    );
    if let Some((sub, rates)) = &t.robot_subtask {
        // The paper's grey italic row: the robot demos' shorter task, never bold.
        let cells: Vec<String> = rates.iter().map(|r| format!("*{}*", r.text())).collect();
        let _ = writeln!(
            s,
            "| *{sub} (the robot demos' task)* | {} |",
            cells.join(" | ")
        );
    }
    for (v, rates) in t.rows.iter().chain(std::iter::once(&ood)) {
        let top = best(rates);
        let name = if *v == t.robot_variant && t.robot_subtask.is_none() {
            format!("*{v} (robot demos)*")
        } else {
            v.clone()
        };
        let cells: Vec<String> = rates
            .iter()
            .map(|r| {
                if r.mean_pct == top {
                    format!("**{}**", r.text())
                } else {
                    r.text()
                }
            })
            .collect();
        let _ = writeln!(s, "| {name} | {} |", cells.join(" | "));
    }
    s
}

/// What the diagnostic tables are, under their heading.
pub const DIAGNOSTICS_NOTE: &str = "Methods only a simulator allows, kept out of the comparison \
    above: robot + human demos with the simulator's true actions and grasp states (an upper \
    bound for the inverse model's labels), as many robot demos spread over the robot and every \
    human variant (an upper bound for coverage), and the labeled human demos alone.";

/// The heading of the CycleGAN contact sheets.
pub const TRANSLATIONS_TITLE: &str = "CycleGAN translations";

/// What the contact sheets show, under their heading.
pub const TRANSLATIONS_NOTE: &str = "Each row: a human frame, its CycleGAN translation into the \
    robot domain (what the unmasked inverse model labels and the cyclegan policy trains on), and \
    the same human frame masked as the paper's method sees it.";

/// `report.md`, with images referenced by relative path.
pub fn markdown(report: &Report) -> String {
    let mut s = format!("# Experiment `{}`\n\nSuccess rate (%) ± standard error over closed-loop rollouts; rows are environment variants, \
        the robot-demo variant is in italics, the best method per row in bold. Computed from `rollouts.json`.\n", report.name);
    for t in &report.tables {
        let _ = writeln!(s, "\n## {}\n\n{}", t.task, md_table(t));
        for c in comparisons(t) {
            let _ = writeln!(s, "- {c}");
        }
    }
    let averages = averages(report);
    if !averages.is_empty() {
        let _ = writeln!(s, "\n## {AVERAGES_TITLE}\n");
        for a in &averages {
            let _ = writeln!(s, "{}", md_averages(a));
        }
    }
    let _ = writeln!(s, "\n![success rates](bar_plot.svg)");
    if !report.diagnostics.is_empty() {
        let _ = writeln!(s, "\n## {DIAGNOSTICS_TITLE}\n\n{DIAGNOSTICS_NOTE}");
        for t in &report.diagnostics {
            let _ = writeln!(s, "\n### {}\n\n{}", t.task, md_table(t));
        }
        for a in diagnostic_averages(report) {
            let _ = writeln!(
                s,
                "\n### {}: {AVERAGES_TITLE}\n\n{}",
                a.group,
                md_averages(&a)
            );
        }
    }
    let _ = writeln!(s, "\n## {LABELS_TITLE}\n\n{LABELS_NOTE}\n");
    let _ = writeln!(s, "| task | images | gripper accuracy % | first close, steps late | sign agreement % (x, y, z) | slope of labels on truth (x, y, z) | L1 per dimension |\n|---|---|---|---|---|---|---|");
    for l in &report.labels {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {} | {} | {} | {:?} |",
            l.task,
            l.name(),
            l.gripper_accuracy_pct,
            lag_text(l),
            l.sign_agreement_text(),
            l.slope_text(),
            round(&l.l1)
        );
    }
    for l in report
        .labels
        .iter()
        .filter_map(|l| l.traces_png.as_ref().map(|p| (l, p)))
    {
        let _ = writeln!(s, "\n![label traces {} {}]({})", l.0.task, l.0.name(), l.1);
    }
    if !report.translations.is_empty() {
        let _ = writeln!(s, "\n## {TRANSLATIONS_TITLE}\n\n{TRANSLATIONS_NOTE}\n");
        for f in &report.translations {
            let _ = writeln!(s, "![{0}]({1})", f.title, f.path);
        }
    }
    let _ = writeln!(s, "\n## Loss curves\n");
    for c in &report.loss_curves {
        let _ = writeln!(s, "![{}]({})", c.title, c.png);
    }
    let _ = writeln!(s, "\n## Rollouts\n");
    for g in &report.gifs {
        let _ = writeln!(s, "- {0}: ![{0}]({1})", g.title, g.path);
    }
    let _ = writeln!(
        s,
        "\nRun time of this invocation: {:.0} s. The stages' own time, summed over every stage \
         whichever run computed it: {:.0} s (up to {} run at a time).",
        report.seconds,
        report.stage_seconds,
        crate::jobs::WORKERS
    );
    s
}

/// The bar chart of out-of-distribution success per task (groups) and method (bars).
pub fn bar_chart(report: &Report) -> Chart {
    let methods = report
        .tables
        .first()
        .map(|t| t.methods.clone())
        .unwrap_or_default();
    let series = methods
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let rates: Vec<Rate> = report
                .tables
                .iter()
                .map(|t| t.out_of_distribution[i])
                .collect();
            BarSeries {
                label: m.label().into(),
                color: PALETTE[i % PALETTE.len()],
                values: rates.iter().map(|r| r.mean_pct as f32).collect(),
                notes: rates
                    .iter()
                    .map(|r| format!("{}: {}", m.label(), r.text()))
                    .collect(),
            }
        })
        .collect();
    Chart {
        title: "out-of-distribution success (%)".into(),
        x_label: String::new(),
        y_range: Some((0.0, 100.0)),
        y_grid: vec![0.0, 25.0, 50.0, 75.0, 100.0],
        marks: Marks::Bars(Bars {
            groups: report
                .tables
                .iter()
                .map(|t| match t.robot_subtask {
                    Some(_) => format!("{} (new task)", t.task),
                    None => t.task.clone(),
                })
                .collect(),
            series,
        }),
    }
}

/// Writes `report.md`, `report.html`, `bar_plot.svg` and `report.json` into the experiment
/// folder; the HTML reads the charts' data (metrics, labeled datasets) and GIFs from it.
pub fn write_report(report: &Report, dir: &ExperimentDir) -> Result<()> {
    let json_path = dir.file("report.json");
    let json = serde_json::to_string_pretty(report).map_err(|e| ExperimentError::Record {
        path: json_path.clone(),
        reason: e.to_string(),
    })?;
    let page = Page::load(report, dir)?;
    for (path, text) in [
        (dir.file("report.md"), markdown(report)),
        (dir.file("report.html"), html(&page)),
        (
            dir.file("bar_plot.svg"),
            svg::standalone(&bar_chart(report)),
        ),
        (json_path, json),
    ] {
        handoff_core::media::write_atomic(&path, text.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(method: Method, variant: &str, success: bool) -> RolloutRecord {
        RolloutRecord {
            task: "t".into(),
            method,
            variant: variant.into(),
            seed: 0,
            success,
            steps: 3,
            subtasks: BTreeMap::new(),
            gif: None,
            action_trace: None,
        }
    }

    #[test]
    fn task_generalization_tables_show_the_subtask_and_pool_every_variant() {
        let with_grasp = |method, success, grasp| RolloutRecord {
            subtasks: [("grasp".to_string(), grasp)].into(),
            ..rec(method, "base", success)
        };
        let records = vec![
            with_grasp(Method::Robot, false, true),
            with_grasp(Method::Robot, false, true),
            with_grasp(Method::Ours, true, true),
            with_grasp(Method::Ours, false, false),
        ];
        let variants = vec!["base".to_string()];
        let methods = [Method::Robot, Method::Ours];
        let t = task_table("t", "base", Some("grasp"), &variants, &methods, &records);
        let (sub, grasp) = t.robot_subtask.as_ref().unwrap();
        assert_eq!(sub, "grasp");
        assert_eq!((grasp[0].mean_pct, grasp[1].mean_pct), (100.0, 50.0));
        // The robot demos never did the whole task: every variant is out of distribution.
        assert_eq!(t.out_of_distribution[0].n, 2);
        assert_eq!(t.out_of_distribution[1].mean_pct, 50.0);
        let md = md_table(&t);
        assert!(
            md.contains("| *grasp (the robot demos' task)* | *100.0"),
            "{md}"
        );
        assert!(md.contains("whole task, every variant"), "{md}");
        let env_gen = task_table("t", "base", None, &variants, &methods, &records);
        assert!(env_gen.robot_subtask.is_none());
        assert_eq!(env_gen.out_of_distribution[0].n, 0);
    }

    /// The environment-generalization table of robot-only and ours, robot demos in "base".
    fn robot_and_ours(variants: &[&str], records: &[RolloutRecord]) -> TaskTable {
        let variants: Vec<String> = variants.iter().map(|v| v.to_string()).collect();
        let methods = [Method::Robot, Method::Ours];
        task_table("t", "base", None, &variants, &methods, records)
    }

    #[test]
    fn table_is_computed_from_records() {
        let records = vec![
            rec(Method::Robot, "base", true),
            rec(Method::Robot, "base", true),
            rec(Method::Robot, "new", false),
            rec(Method::Robot, "new", true),
            rec(Method::Ours, "base", true),
            rec(Method::Ours, "base", false),
            rec(Method::Ours, "new", true),
            rec(Method::Ours, "new", true),
            rec(Method::Ours, "other", true),
            rec(Method::Ours, "other", false),
        ];
        let t = robot_and_ours(&["base", "new", "other"], &records);
        assert_eq!(t.rows[0].1[0].mean_pct, 100.0);
        assert_eq!(t.rows[1].1[0].mean_pct, 50.0);
        assert_eq!(t.rows[2].1[0].n, 0);
        assert!((t.out_of_distribution[1].mean_pct - 75.0).abs() < 1e-9);
        assert!((t.rows[1].1[0].stderr_pct - 35.355).abs() < 1e-2);
        let md = md_table(&t);
        assert!(
            md.contains("| *base (robot demos)* | **100.0 ± 0.0** | 50.0 ± 35.4 |"),
            "{md}"
        );
        assert!(comparisons(&t)[0].starts_with("ours − robot: +25.0 points"));
    }

    #[test]
    fn comparisons_pair_the_methods_start_by_start() {
        let at = |method, variant: &str, seed, success| RolloutRecord {
            seed,
            ..rec(method, variant, success)
        };
        // Per start, ours − robot over the new variants: 0, +100, 0 (start 9 only ours tried).
        let records = vec![
            at(Method::Robot, "new", 1, true),
            at(Method::Robot, "new", 2, false),
            at(Method::Robot, "new", 3, false),
            at(Method::Robot, "base", 2, true),
            at(Method::Ours, "new", 1, true),
            at(Method::Ours, "new", 2, true),
            at(Method::Ours, "new", 3, false),
            at(Method::Ours, "new", 9, true),
        ];
        let t = robot_and_ours(&["base", "new"], &records);
        assert_eq!(
            t.out_of_distribution_by_start[1],
            vec![(1, 1.0), (2, 1.0), (3, 0.0), (9, 1.0)]
        );
        // Mean +33.3, sd 57.7, s.e. 33.3, half width 65.3.
        assert_eq!(
            comparisons(&t),
            vec!["ours − robot: +33.3 points, 95 % interval [-32.0, +98.7] (includes zero) over 3 starts (75.0 vs 33.3)"]
        );
    }

    /// A report of `tables` and nothing else.
    fn report_of(tables: Vec<TaskTable>) -> Report {
        Report {
            tables,
            ..Report::empty("r")
        }
    }

    #[test]
    fn diagnostics_get_their_own_table_after_the_paper_comparison() {
        let records = vec![
            rec(Method::Ours, "base", true),
            rec(Method::HumanOnly, "base", false),
            rec(Method::HumanOnly, "new", true),
        ];
        let variants = vec!["base".to_string(), "new".to_string()];
        let table =
            |methods: &[Method]| task_table("t", "base", None, &variants, methods, &records);
        let mut report = report_of(vec![table(&[Method::Ours])]);
        let plain = markdown(&report);
        assert!(!plain.contains(DIAGNOSTICS_TITLE), "{plain}");
        report.diagnostics.push(table(&[Method::HumanOnly]));
        let md = markdown(&report);
        let (paper, diagnostics) = md
            .split_once(DIAGNOSTICS_TITLE)
            .expect("a diagnostics section");
        assert!(!paper.contains(Method::HumanOnly.label()), "{md}");
        assert!(paper.contains("![success rates](bar_plot.svg)"));
        assert!(
            diagnostics.contains("| *base (robot demos)* | 0.0 ± 0.0 |")
                && diagnostics.contains("| new | **100.0 ± 0.0** |"),
            "{md}"
        );
        let Marks::Bars(bars) = bar_chart(&report).marks else {
            panic!("a bar chart")
        };
        assert_eq!(
            bars.series.len(),
            1,
            "the bar chart shows the paper's methods"
        );
        let text = terminal_text(&report);
        assert!(text.contains(&format!("{DIAGNOSTICS_TITLE}: t")), "{text}");
    }

    #[test]
    fn averages_weigh_each_task_once_per_group_like_the_papers_last_row() {
        let on = |task: &str, method, variant: &str, success| RolloutRecord {
            task: task.into(),
            ..rec(method, variant, success)
        };
        // Task a: ours 1 of 2 out of distribution; task b: ours 4 of 4 (its robot variant's
        // rollouts do not count).
        let mut records = vec![
            on("a", Method::Ours, "new", true),
            on("a", Method::Ours, "new", false),
        ];
        records.extend((0..4).map(|_| on("b", Method::Ours, "new", true)));
        records.push(on("b", Method::Ours, "base", false));
        let variants = vec!["base".to_string(), "new".to_string()];
        let env_gen = |task| task_table(task, "base", None, &variants, &[Method::Ours], &records);
        let task_gen = task_table(
            "c",
            "base",
            Some("grasp"),
            &variants,
            &[Method::Ours],
            &records,
        );
        let mut report = report_of(vec![env_gen("a"), task_gen]);
        assert!(
            averages(&report).is_empty(),
            "one task per group is no average"
        );
        report.tables.push(env_gen("b"));
        let a = averages(&report);
        assert_eq!(
            a.len(),
            1,
            "the task-generalization group still has one task"
        );
        assert_eq!(a[0].group, "environment generalization");
        assert_eq!(a[0].tasks, ["a", "b"]);
        // (50 + 100) / 2; s.e. √(25² + 0²) / 2 (task a: √(0.25 / 2) = 35.4 %).
        let (mean, se) = a[0].rates[0];
        assert!((mean - 75.0).abs() < 1e-9, "{mean}");
        assert!((se - 35.355_339 / 2.0).abs() < 1e-4, "{se}");
        let md = markdown(&report);
        assert!(
            md.contains("| average | 75.0 ± 17.7 |") && md.contains("| the paper | 63.64 |"),
            "{md}"
        );
        assert!(terminal_text(&report).contains("environment generalization average over 2 tasks"));
        // The diagnostics average the same way, without a paper row.
        let diagnostic = |task| {
            task_table(
                task,
                "base",
                None,
                &variants,
                &[Method::HumanOnly],
                &records,
            )
        };
        assert!(diagnostic_averages(&report).is_empty());
        report.diagnostics = vec![diagnostic("a"), diagnostic("b")];
        let d = diagnostic_averages(&report);
        assert_eq!(
            (d.len(), d[0].methods.as_slice()),
            (1, &[Method::HumanOnly][..])
        );
        let md = markdown(&report);
        let (_, diagnostics) = md.split_once(DIAGNOSTICS_TITLE).unwrap();
        assert!(
            diagnostics.contains("environment generalization: Averages over tasks")
                && !diagnostics.contains("the paper |"),
            "{diagnostics}"
        );
    }
}
