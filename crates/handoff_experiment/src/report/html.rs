//! `report.html`: one self-contained page, written with `maud` (every value escaped). Charts
//! are inline SVG drawn from the runs' data; GIFs are data URIs.
use super::{
    averages, bar_chart, comparisons, diagnostic_averages, lag_text, round, GroupAverage, Labeled,
    Report, TaskTable, AVERAGES_TITLE, DIAGNOSTICS_NOTE, DIAGNOSTICS_TITLE, LABELS_NOTE,
    LABELS_TITLE, TRANSLATIONS_NOTE, TRANSLATIONS_TITLE,
};
use crate::error::{ExperimentError, Result};
use crate::layout::ExperimentDir;
use base64::Engine as _;
use handoff_core::Dataset;
use handoff_learn::metrics::loss_chart;
use handoff_learn::plot::{label_trace_charts, Chart};
use maud::{html, Markup, PreEscaped, DOCTYPE};

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}\
    table{border-collapse:collapse;margin:1em 0}\
    td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}\
    td:first-child,th:first-child{text-align:left}\
    tr.robot td{color:#888;font-style:italic} tr.ood td{border-top:2px solid #444}\
    figure{display:inline-block;margin:4px} img{image-rendering:pixelated;min-width:200px}";

/// What the page shows beyond the report's numbers: charts and GIFs, loaded from the folder.
#[derive(Clone, Debug)]
pub struct Page<'a> {
    /// The numbers.
    pub report: &'a Report,
    /// Out-of-distribution success per task and method.
    pub bar_chart: Chart,
    /// Label traces (caption, one chart per action component) per inverse model.
    pub traces: Vec<(String, Vec<Chart>)>,
    /// Label traces of the robot-demo checks (caption, PNG bytes): a check keeps no labeled
    /// dataset to draw them from.
    pub check_traces: Vec<(String, Vec<u8>)>,
    /// Loss curves (caption, chart).
    pub loss: Vec<(String, Chart)>,
    /// Rollout GIFs (caption, file bytes).
    pub gifs: Vec<(String, Vec<u8>)>,
    /// CycleGAN contact sheets (caption, PNG bytes).
    pub translations: Vec<(String, Vec<u8>)>,
}

impl<'a> Page<'a> {
    /// Reads the metrics of every run, the labeled datasets and the GIFs the report names.
    pub fn load(report: &'a Report, dir: &ExperimentDir) -> Result<Page<'a>> {
        let mut loss = vec![];
        for c in &report.loss_curves {
            let rows = handoff_learn::metrics::MetricsLog::open_existing(
                &handoff_learn::RunDir::new(dir.root().join(&c.run)),
            )
            .rows()?;
            let mut chart = loss_chart(&rows);
            chart.title = c.title.clone();
            loss.push((c.title.clone(), chart));
        }
        let mut traces = vec![];
        for l in &report.labels {
            let path = match l.labeled {
                Labeled::HumanDemos => dir.labeled_dataset(&l.task, l.images),
                Labeled::Translations => dir.translated_labeled_dataset(&l.task),
                Labeled::RobotDemos => continue, // its traces are PNGs beside its report
            };
            let labeled = Dataset::read(&path)?;
            let names = labeled.info.action_space.names();
            let first = labeled
                .episodes
                .iter()
                .enumerate()
                .find(|(_, e)| e.steps.iter().any(|s| s.true_action.is_some()));
            if let Some((index, episode)) = first {
                let title = format!("label traces {} ({})", l.task, l.name());
                traces.push((title, label_trace_charts(index, episode, &names)));
            }
        }
        Ok(Page {
            report,
            bar_chart: bar_chart(report),
            traces,
            check_traces: read_figures(&check_trace_figures(report), dir)?,
            loss,
            gifs: read_figures(&report.gifs, dir)?,
            translations: read_figures(&report.translations, dir)?,
        })
    }
}

/// The trace PNG of every robot-demo check row that has one.
fn check_trace_figures(report: &Report) -> Vec<super::Figure> {
    report
        .labels
        .iter()
        .filter(|l| l.labeled == Labeled::RobotDemos)
        .filter_map(|l| {
            let path = l.traces_png.clone()?;
            let title = format!("label traces {} ({})", l.task, l.name());
            Some(super::Figure { title, path })
        })
        .collect()
}

/// The caption and bytes of each figure's file.
fn read_figures(figures: &[super::Figure], dir: &ExperimentDir) -> Result<Vec<(String, Vec<u8>)>> {
    figures
        .iter()
        .map(|f| {
            let path = dir.root().join(&f.path);
            let bytes =
                std::fs::read(&path).map_err(|source| ExperimentError::Io { path, source })?;
            Ok((f.title.clone(), bytes))
        })
        .collect()
}

/// The page as HTML.
pub fn html(page: &Page) -> String {
    let r = page.report;
    let markup = html! {
        (DOCTYPE)
        html {
            head {
                meta charset="utf-8";
                title { "handoff experiment " (r.name) }
                style { (PreEscaped(STYLE)) }
            }
            body {
                h1 { "Experiment " code { (r.name) } }
                p {
                    "Success rate (%) ± standard error over closed-loop rollouts. Rows are \
                     environment variants; the robot-demo variant is grey; the best method per \
                     row is bold."
                }
                @for t in &r.tables {
                    h2 { (t.task) }
                    (table(t))
                    ul { @for c in comparisons(t) { li { (c) } } }
                }
                @let averages = averages(r);
                @if !averages.is_empty() {
                    h2 { (AVERAGES_TITLE) }
                    @for a in &averages { (averages_table(a)) p { (a.note()) } }
                }
                h2 { "Out-of-distribution success" }
                (super::svg::chart(&page.bar_chart))
                @if !r.diagnostics.is_empty() {
                    h2 { (DIAGNOSTICS_TITLE) }
                    p { (DIAGNOSTICS_NOTE) }
                    @for t in &r.diagnostics {
                        h3 { (t.task) }
                        (table(t))
                    }
                    @for a in &diagnostic_averages(r) {
                        h3 { (a.group) ": " (AVERAGES_TITLE) }
                        (averages_table(a)) p { (a.note()) }
                    }
                }
                (labels(page))
                @if !page.translations.is_empty() {
                    h2 { (TRANSLATIONS_TITLE) }
                    p { (TRANSLATIONS_NOTE) }
                    @for (title, bytes) in &page.translations {
                        figure {
                            img title=(title) alt=(title) src=(data_uri("image/png", bytes));
                            figcaption { (title) }
                        }
                    }
                }
                h2 { "Loss curves" }
                @for (title, chart) in &page.loss {
                    figure { (super::svg::chart(chart)) figcaption { (title) } }
                }
                h2 { "Rollouts" }
                @for (title, bytes) in &page.gifs {
                    figure {
                        img title=(title) alt=(title) src=(data_uri("image/gif", bytes));
                        figcaption { (title) }
                    }
                }
            }
        }
    };
    markup.into_string()
}

fn labels(page: &Page) -> Markup {
    html! {
        h2 { (LABELS_TITLE) }
        p { (LABELS_NOTE) }
        table {
            tr {
                th { "task" } th { "images" } th { "gripper accuracy %" }
                th { "first close, steps late" } th { "sign agreement % (x, y, z)" }
                th { "slope of labels on truth (x, y, z)" } th { "L1 per dimension" }
            }
            @for l in &page.report.labels {
                tr {
                    td { (l.task) } td { (l.name()) }
                    td { (format!("{:.1}", l.gripper_accuracy_pct)) } td { (lag_text(l)) }
                    td { (l.sign_agreement_text()) } td { (l.slope_text()) }
                    td { (format!("{:?}", round(&l.l1))) }
                }
            }
        }
        @for (title, charts) in &page.traces {
            figure {
                @for c in charts { (super::svg::chart(c)) }
                figcaption { (title) }
            }
        }
        @for (title, bytes) in &page.check_traces {
            figure {
                img title=(title) alt=(title) src=(data_uri("image/png", bytes));
                figcaption { (title) }
            }
        }
    }
}

fn table(t: &TaskTable) -> Markup {
    let ood = (
        format!("{} mean", t.pooled_name()),
        t.out_of_distribution.clone(),
    );
    html! {
        table {
            tr { th { "variant" } @for m in &t.methods { th { (m.label()) } } }
            @if let Some((sub, rates)) = &t.robot_subtask {
                tr class="robot" {
                    td { (sub) " (the robot demos' task)" }
                    @for r in rates { td { (r.text()) } }
                }
            }
            @for (v, rates) in t.rows.iter().chain(std::iter::once(&ood)) {
                @let class = if *v == t.robot_variant && t.robot_subtask.is_none() { Some("robot") } else if *v == ood.0 { Some("ood") } else { None };
                @let top = super::best(rates);
                tr class=[class] {
                    td { (v) }
                    @for r in rates {
                        td { @if r.mean_pct == top { b { (r.text()) } } @else { (r.text()) } }
                    }
                }
            }
        }
    }
}

fn averages_table(a: &GroupAverage) -> Markup {
    html! {
        table {
            tr { th { (a.group) } @for m in &a.methods { th { (m.label()) } } }
            tr { td { "average" } @for c in a.cells() { td { (c) } } }
            @if !a.paper.is_empty() {
                tr class="robot" { td { "the paper" } @for c in a.paper_cells() { td { (c) } } }
            }
        }
    }
}

fn data_uri(mime: &str, bytes: &[u8]) -> String {
    let data = base64::engine::general_purpose::STANDARD.encode(bytes);
    format!("data:{mime};base64,{data}")
}

#[cfg(test)]
mod tests {
    use super::super::{task_table, LabelQuality, RolloutRecord};
    use super::*;
    use crate::method::{Images, Method};

    fn report(name: &str, variant: &str) -> Report {
        let rec = RolloutRecord {
            task: "t<1>".into(),
            method: Method::Ours,
            variant: variant.into(),
            seed: 0,
            success: true,
            steps: 1,
            subtasks: Default::default(),
            gif: None,
            action_trace: None,
        };
        let table = task_table(
            "t<1>",
            variant,
            None,
            &[variant.into()],
            &[Method::Ours],
            &[rec],
        );
        Report {
            name: name.into(),
            tables: vec![table],
            diagnostics: vec![],
            labels: vec![LabelQuality {
                task: "t<1>".into(),
                images: Images::Masked,
                labeled: Labeled::HumanDemos,
                l1: vec![0.5],
                gripper_accuracy_pct: 90.0,
                sign_agreement_pct: vec![Some(50.0), None],
                slopes: vec![Some(0.91), None],
                close_lag_steps: None,
                traces_png: None,
            }],
            loss_curves: vec![],
            gifs: vec![],
            translations: vec![],
            seconds: 0.0,
            stage_seconds: 0.0,
        }
    }

    fn page(report: &Report) -> Page<'_> {
        Page {
            report,
            bar_chart: bar_chart(report),
            traces: vec![],
            check_traces: vec![],
            loss: vec![],
            gifs: vec![("a \"gif\"".into(), b"GIF89a".to_vec())],
            translations: vec![],
        }
    }

    #[test]
    fn names_from_specs_and_catalogs_are_escaped() {
        let r = report("<script>alert(1)</script>", "a&b");
        let html = html(&page(&r));
        assert!(!html.contains("<script>"), "{html}");
        assert!(html.contains("&lt;script&gt;alert(1)&lt;/script&gt;"));
        assert!(html.contains("<td>a&amp;b</td>") && html.contains("t&lt;1&gt;"));
        assert!(html.contains("title=\"a &quot;gif&quot;\""), "{html}");
    }

    #[test]
    fn the_page_inlines_the_bar_chart_gifs_and_label_quality() {
        let r = report("toy", "white");
        let html = html(&page(&r));
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(
            html.contains("src=\"data:image/gif;base64,R0lGODlh\""),
            "{html}"
        );
        assert!(html.contains("<svg") && html.contains("out-of-distribution success (%)"));
        assert!(html.contains("<tr class=\"robot\"><td>white</td><td><b>100.0 ± 0.0</b></td>"));
        assert!(html.contains("<td>[50.0, NaN]</td>"), "{html}");
        assert!(html.contains("<td>[0.91, n/a]</td>"), "{html}");
    }
}
