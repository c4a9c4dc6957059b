//! The report: tables computed from the rollout records, written as `report.md`, a
//! self-contained `report.html` (images inlined), and printed on the terminal.
use crate::error::Result;
use crate::spec::Method;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One closed-loop rollout, as recorded by the evaluation stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutRecord {
    /// Task name.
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
    /// A GIF of the rollout, relative to the experiment folder, where one was kept.
    pub gif: Option<String>,
}

/// Success rate and standard error over a set of trials, in percent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Rate {
    /// Mean success, %.
    pub mean: f64,
    /// Standard error of the mean, %.
    pub stderr: f64,
    /// Trials.
    pub n: usize,
}

impl Rate {
    /// Binomial mean and standard error of `successes` in `n`.
    pub fn of(outcomes: impl Iterator<Item = bool>) -> Rate {
        let (mut n, mut k) = (0usize, 0usize);
        for s in outcomes {
            n += 1;
            k += usize::from(s);
        }
        let p = if n == 0 { 0.0 } else { k as f64 / n as f64 };
        let stderr = if n == 0 {
            0.0
        } else {
            (p * (1.0 - p) / n as f64).sqrt()
        };
        Rate {
            mean: 100.0 * p,
            stderr: 100.0 * stderr,
            n,
        }
    }

    fn text(&self) -> String {
        format!("{:.1} ± {:.1}", self.mean, self.stderr)
    }
}

/// One task's table: variants as rows, methods as columns.
#[derive(Clone, Debug, Serialize)]
pub struct TaskTable {
    /// Task name.
    pub task: String,
    /// The variant of the robot demos (grey row).
    pub robot_variant: String,
    /// Column order.
    pub methods: Vec<Method>,
    /// Row per variant: name and one rate per method.
    pub rows: Vec<(String, Vec<Rate>)>,
    /// Pooled over the variants the robot demos never showed, one per method.
    pub out_of_distribution: Vec<Rate>,
}

/// Builds the table of one task from its rollout records.
pub fn task_table(
    task: &str,
    robot_variant: &str,
    variants: &[String],
    methods: &[Method],
    records: &[RolloutRecord],
) -> TaskTable {
    let of = |m: Method, keep: &dyn Fn(&str) -> bool| {
        Rate::of(
            records
                .iter()
                .filter(|r| r.task == task && r.method == m && keep(&r.variant))
                .map(|r| r.success),
        )
    };
    let rows = variants
        .iter()
        .map(|v| {
            (
                v.clone(),
                methods.iter().map(|&m| of(m, &|x| x == v)).collect(),
            )
        })
        .collect();
    let out_of_distribution = methods
        .iter()
        .map(|&m| {
            of(m, &|x| {
                x != robot_variant && variants.iter().any(|v| v == x)
            })
        })
        .collect();
    TaskTable {
        task: task.into(),
        robot_variant: robot_variant.into(),
        methods: methods.to_vec(),
        rows,
        out_of_distribution,
    }
}

/// Label quality of one inverse model, as the labeling stage measured it.
#[derive(Clone, Debug, Serialize)]
pub struct LabelQuality {
    /// Task name.
    pub task: String,
    /// Whether the inverse model saw masked images.
    pub masked: bool,
    /// Mean L1 error per action dimension.
    pub l1: Vec<f64>,
    /// Gripper accuracy, %.
    pub gripper_accuracy: f64,
    /// Sign agreement per translation axis on moving steps, %.
    pub sign_agreement: Vec<f64>,
    /// Mean steps from the true first close to the first labeled close (positive: labels lag).
    pub close_lag_steps: Option<f64>,
    /// The traces plot, relative to the experiment folder.
    pub traces_png: Option<String>,
}

/// Everything the report shows.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Experiment name.
    pub name: String,
    /// One table per task.
    pub tables: Vec<TaskTable>,
    /// Label quality per task and inverse model.
    pub labels: Vec<LabelQuality>,
    /// Loss-curve PNGs (title, path relative to the experiment folder).
    pub loss_curves: Vec<(String, String)>,
    /// Rollout GIFs (title, path relative to the experiment folder).
    pub gifs: Vec<(String, String)>,
    /// Wall-clock seconds the run took (stages skipped from cache take ~0).
    pub seconds: f64,
}

/// The best mean of a row; a row where every method failed has no best (nothing is bold).
fn best(rates: &[Rate]) -> f64 {
    let top = rates
        .iter()
        .map(|r| r.mean)
        .fold(f64::NEG_INFINITY, f64::max);
    if top > 0.0 {
        top
    } else {
        f64::NAN
    }
}

/// The paper-style comparison lines: ours against each other method on out-of-distribution variants.
pub fn comparisons(table: &TaskTable) -> Vec<String> {
    let Some(ours) = table.methods.iter().position(|m| *m == Method::Ours) else {
        return vec![];
    };
    let o = table.out_of_distribution[ours].mean;
    table
        .methods
        .iter()
        .zip(&table.out_of_distribution)
        .filter(|(m, _)| **m != Method::Ours)
        .map(|(m, r)| {
            format!(
                "ours − {}: {:+.1} points ({:.1} vs {:.1})",
                m.label(),
                o - r.mean,
                o,
                r.mean
            )
        })
        .collect()
}

/// The terminal text of the report.
pub fn terminal_text(report: &Report) -> String {
    let mut s = String::new();
    for t in &report.tables {
        let _ = writeln!(
            s,
            "\n{} (robot demos in {}; success % ± s.e.)",
            t.task, t.robot_variant
        );
        let _ = write!(s, "{:<22}", "variant");
        for m in &t.methods {
            let _ = write!(s, "{:>16}", m.key());
        }
        let _ = writeln!(s);
        for (v, rates) in t.rows.iter().chain(std::iter::once(&(
            "out-of-distribution".to_string(),
            t.out_of_distribution.clone(),
        ))) {
            let name = if *v == t.robot_variant {
                format!("{v} (robot)")
            } else {
                v.clone()
            };
            let _ = write!(s, "{name:<22}");
            for r in rates {
                let _ = write!(s, "{:>16}", r.text());
            }
            let _ = writeln!(s);
        }
        for c in comparisons(t) {
            let _ = writeln!(s, "  {c}");
        }
    }
    for l in &report.labels {
        let _ = writeln!(s, "\ninverse model ({}, {}): gripper accuracy {:.1}%, first close {} steps late, sign agreement {:?}%, L1 {:?}",
            l.task, if l.masked { "masked" } else { "unmasked" }, l.gripper_accuracy, lag_text(l), round(&l.sign_agreement), round(&l.l1));
    }
    s
}

/// The close lag as a signed number of steps, or `n/a`.
fn lag_text(l: &LabelQuality) -> String {
    l.close_lag_steps
        .map_or_else(|| "n/a".to_string(), |v| format!("{v:+.2}"))
}

fn round(v: &[f64]) -> Vec<f64> {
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
        "**out-of-distribution mean**".to_string(),
        t.out_of_distribution.clone(),
    );
    for (v, rates) in t.rows.iter().chain(std::iter::once(&ood)) {
        let top = best(rates);
        let name = if *v == t.robot_variant {
            format!("*{v} (robot demos)*")
        } else {
            v.clone()
        };
        let cells: Vec<String> = rates
            .iter()
            .map(|r| {
                if r.mean == top {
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
    let _ = writeln!(s, "\n![success rates](bar_plot.svg)\n\n## Inverse-model label quality (held-out human demos)\n");
    let _ = writeln!(s, "| task | images | gripper accuracy % | first close, steps late | sign agreement % (x, y, z) | L1 per dimension |\n|---|---|---|---|---|---|");
    for l in &report.labels {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {} | {:?} | {:?} |",
            l.task,
            if l.masked { "masked" } else { "unmasked" },
            l.gripper_accuracy,
            lag_text(l),
            round(&l.sign_agreement),
            round(&l.l1)
        );
    }
    for l in report
        .labels
        .iter()
        .filter_map(|l| l.traces_png.as_ref().map(|p| (l, p)))
    {
        let _ = writeln!(s, "\n![label traces {} {}]({})", l.0.task, l.0.masked, l.1);
    }
    let _ = writeln!(s, "\n## Loss curves\n");
    for (title, path) in &report.loss_curves {
        let _ = writeln!(s, "![{title}]({path})");
    }
    let _ = writeln!(s, "\n## Rollouts\n");
    for (title, path) in &report.gifs {
        let _ = writeln!(s, "- {title}: ![{title}]({path})");
    }
    let _ = writeln!(s, "\nRun time of this invocation: {:.0} s.", report.seconds);
    s
}

/// A grouped bar plot of out-of-distribution success per method and task, as SVG.
pub fn bar_plot_svg(report: &Report) -> String {
    let colors = [
        "#888888", "#c9a227", "#2a7de1", "#d9534f", "#5cb85c", "#9b59b6",
    ];
    let groups = report.tables.len().max(1);
    let methods = report
        .tables
        .first()
        .map(|t| t.methods.len())
        .unwrap_or(1)
        .max(1);
    let (w, h, left, bottom) = (160.0 * groups as f64 + 80.0, 300.0, 50.0, 40.0);
    let bar = 120.0 / methods as f64;
    let mut s = format!("<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{}' font-family='sans-serif' font-size='11'>", h + 20.0 * methods as f64 + 10.0);
    for y in [0, 25, 50, 75, 100] {
        let py = h - bottom - (h - bottom - 20.0) * y as f64 / 100.0;
        let _ = write!(s, "<line x1='{left}' x2='{w}' y1='{py}' y2='{py}' stroke='#ddd'/><text x='{}' y='{}' text-anchor='end'>{y}</text>", left - 4.0, py + 4.0);
    }
    for (g, t) in report.tables.iter().enumerate() {
        let x0 = left + 20.0 + 160.0 * g as f64;
        for (i, r) in t.out_of_distribution.iter().enumerate() {
            let bh = (h - bottom - 20.0) * r.mean / 100.0;
            let (x, y) = (x0 + bar * i as f64, h - bottom - bh);
            let _ = write!(s, "<rect x='{x:.1}' y='{y:.1}' width='{:.1}' height='{bh:.1}' fill='{}'><title>{}: {}</title></rect>", bar - 2.0, colors[i % colors.len()], t.methods[i].label(), r.text());
        }
        let _ = write!(
            s,
            "<text x='{}' y='{}' text-anchor='middle'>{}</text>",
            x0 + 60.0,
            h - bottom + 16.0,
            t.task
        );
    }
    if let Some(t) = report.tables.first() {
        for (i, m) in t.methods.iter().enumerate() {
            let y = h + 20.0 * i as f64;
            let _ = write!(s, "<rect x='{left}' y='{}' width='12' height='12' fill='{}'/><text x='{}' y='{}'>{}</text>", y - 10.0, colors[i % colors.len()], left + 18.0, y, m.label());
        }
    }
    s.push_str("<text x='10' y='14'>out-of-distribution success (%)</text></svg>");
    s
}

/// `report.html`: self-contained, images inlined as data URIs.
pub fn html(report: &Report, root: &Path) -> String {
    let mut s = format!("<!doctype html><html><head><meta charset='utf-8'><title>handoff experiment {}</title><style>\
        body{{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}} table{{border-collapse:collapse;margin:1em 0}}\
        td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}} td:first-child,th:first-child{{text-align:left}}\
        tr.robot td{{color:#888;font-style:italic}} tr.ood td{{border-top:2px solid #444}} img{{margin:4px;image-rendering:pixelated;min-width:200px}}\
        </style></head><body><h1>Experiment <code>{}</code></h1><p>Success rate (%) ± standard error over closed-loop rollouts. \
        Rows are environment variants; the robot-demo variant is grey; the best method per row is bold.</p>", report.name, report.name);
    for t in &report.tables {
        let _ = write!(s, "<h2>{}</h2>{}<ul>", t.task, html_table(t));
        for c in comparisons(t) {
            let _ = write!(s, "<li>{c}</li>");
        }
        s.push_str("</ul>");
    }
    let _ = write!(
        s,
        "<h2>Out-of-distribution success</h2>{}",
        bar_plot_svg(report)
    );
    s.push_str("<h2>Inverse-model label quality (held-out human demos)</h2><table><tr><th>task</th><th>images</th><th>gripper accuracy %</th><th>first close, steps late</th><th>sign agreement % (x, y, z)</th><th>L1 per dimension</th></tr>");
    for l in &report.labels {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{:?}</td><td>{:?}</td></tr>",
            l.task,
            if l.masked { "masked" } else { "unmasked" },
            l.gripper_accuracy,
            lag_text(l),
            round(&l.sign_agreement),
            round(&l.l1)
        );
    }
    s.push_str("</table>");
    for l in &report.labels {
        if let Some(p) = &l.traces_png {
            s.push_str(&img(
                root,
                p,
                &format!(
                    "label traces {} ({})",
                    l.task,
                    if l.masked { "masked" } else { "unmasked" }
                ),
            ));
        }
    }
    s.push_str("<h2>Loss curves</h2>");
    for (title, path) in &report.loss_curves {
        s.push_str(&img(root, path, title));
    }
    s.push_str("<h2>Rollouts</h2>");
    for (title, path) in &report.gifs {
        s.push_str(&img(root, path, title));
    }
    s.push_str("</body></html>");
    s
}

fn html_table(t: &TaskTable) -> String {
    let mut s = String::from("<table><tr><th>variant</th>");
    for m in &t.methods {
        let _ = write!(s, "<th>{}</th>", m.label());
    }
    s.push_str("</tr>");
    let ood = (
        "out-of-distribution mean".to_string(),
        t.out_of_distribution.clone(),
    );
    for (v, rates) in t.rows.iter().chain(std::iter::once(&ood)) {
        let class = if *v == t.robot_variant {
            " class='robot'"
        } else if v == &ood.0 {
            " class='ood'"
        } else {
            ""
        };
        let _ = write!(s, "<tr{class}><td>{v}</td>");
        let top = best(rates);
        for r in rates {
            if r.mean == top {
                let _ = write!(s, "<td><b>{}</b></td>", r.text());
            } else {
                let _ = write!(s, "<td>{}</td>", r.text());
            }
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    s
}

fn img(root: &Path, rel: &str, title: &str) -> String {
    let path: PathBuf = root.join(rel);
    let mime = if rel.ends_with(".gif") {
        "image/gif"
    } else {
        "image/png"
    };
    match std::fs::read(&path) {
        Ok(bytes) => format!("<figure style='display:inline-block'><img title='{title}' src='data:{mime};base64,{}'><figcaption>{title}</figcaption></figure>", base64(&bytes)),
        Err(_) => format!("<p>missing image {rel}</p>"),
    }
}

/// Standard base64 with padding.
pub fn base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for (i, shift) in [18, 12, 6, 0].iter().enumerate() {
            out.push(if i <= c.len() {
                T[(n >> shift & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    out
}

/// Writes `report.md`, `report.html`, `bar_plot.svg` and `report.json` into `root`.
pub fn write_report(report: &Report, root: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(report).unwrap_or_default();
    for (name, text) in [
        ("report.md", markdown(report)),
        ("report.html", html(report, root)),
        ("bar_plot.svg", bar_plot_svg(report)),
        ("report.json", json),
    ] {
        handoff_core::media::write_atomic(&root.join(name), text.as_bytes())?;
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
            gif: None,
        }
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
        let variants = vec!["base".to_string(), "new".to_string(), "other".to_string()];
        let t = task_table(
            "t",
            "base",
            &variants,
            &[Method::Robot, Method::Ours],
            &records,
        );
        assert_eq!(t.rows[0].1[0].mean, 100.0);
        assert_eq!(t.rows[1].1[0].mean, 50.0);
        assert_eq!(t.rows[2].1[0].n, 0);
        assert!((t.out_of_distribution[1].mean - 75.0).abs() < 1e-9);
        assert!((t.rows[1].1[0].stderr - 35.355).abs() < 1e-2);
        let md = md_table(&t);
        assert!(
            md.contains("| *base (robot demos)* | **100.0 ± 0.0** | 50.0 ± 35.4 |"),
            "{md}"
        );
        assert!(comparisons(&t)[0].starts_with("ours − robot: +25.0 points"));
    }

    #[test]
    fn base64_matches_rfc4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }
}
