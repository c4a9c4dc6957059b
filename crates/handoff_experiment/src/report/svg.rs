//! The SVG backend of [`handoff_learn::plot::Chart`]: the same charts as the PNGs, with text
//! drawn by the browser. Written with `maud`, so every label is escaped.
use handoff_learn::plot::{format_number, Bars, Bounds, Chart, Marks, Series};
use maud::{html, Markup};

const WIDTH: f32 = 668.0;
const LEFT: f32 = 56.0;
const RIGHT: f32 = 12.0;
/// Height of the title row and of each legend row.
const ROW_H: f32 = 14.0;
const PLOT_H: f32 = 160.0;
const BOTTOM: f32 = 30.0;
/// Estimated width of one character at the charts' 11 px sans-serif font (a little generous,
/// so the estimate errs towards wrapping).
const CHAR_W: f32 = 6.4;
const LEGEND_GAP: f32 = 12.0;

/// A chart as an inline `<svg>` element.
pub fn chart(chart: &Chart) -> Markup {
    let legend = legend_layout(&chart.title, &chart.legend());
    let rows = legend.iter().map(|item| item.row + 1).max().unwrap_or(0);
    let frame = Frame {
        bounds: chart.bounds(),
        top: ROW_H * (1.0 + rows.max(1) as f32) - 4.0,
    };
    let height = frame.top + PLOT_H + BOTTOM;
    html! {
        svg xmlns="http://www.w3.org/2000/svg" class="chart" width=(WIDTH) height=(num(height))
            viewBox={"0 0 " (WIDTH) " " (num(height))} font-family="sans-serif" font-size="11" {
            title { (chart.title) }
            text x=(LEFT) y="14" font-weight="bold" { (chart.title) }
            @for item in &legend {
                text x=(num(item.x)) y=(num(ROW_H * (1.0 + item.row as f32))) {
                    tspan fill=(hex(item.color)) { "■ " } tspan { (item.label) }
                }
            }
            (grid(chart, &frame))
            rect x=(LEFT) y=(num(frame.top)) width=(num(WIDTH - LEFT - RIGHT)) height=(PLOT_H)
                fill="none" stroke="#000" {}
            @match &chart.marks {
                Marks::Lines(series) => {
                    @for s in series { (line(s, &frame)) }
                }
                Marks::Bars(bars) => { (bar_marks(bars, &frame)) }
            }
            (x_axis(chart, &frame))
        }
    }
}

/// A chart as a standalone SVG file.
pub fn standalone(c: &Chart) -> String {
    chart(c).into_string()
}

/// One legend entry placed on the chart.
#[derive(Clone, Debug, PartialEq)]
struct LegendItem<'a> {
    label: &'a str,
    color: [u8; 3],
    /// Left edge, in SVG units.
    x: f32,
    /// 0: beside the title; 1, 2, …: rows below it.
    row: usize,
}

/// Places the legend right-aligned beside the title when it fits there; otherwise in rows of
/// their own under the title, left to right, wrapping at the chart's width.
fn legend_layout<'a>(title: &str, entries: &[(&'a str, [u8; 3])]) -> Vec<LegendItem<'a>> {
    let width = |label: &str| (label.chars().count() + 2) as f32 * CHAR_W;
    let total: f32 = entries.iter().map(|(l, _)| width(l) + LEGEND_GAP).sum();
    let title_end = LEFT + title.chars().count() as f32 * (CHAR_W + 0.6) + LEGEND_GAP;
    let right = WIDTH - RIGHT;
    if right - total >= title_end {
        let mut x = right - total + LEGEND_GAP;
        return entries
            .iter()
            .map(|&(label, color)| {
                let item = LegendItem {
                    label,
                    color,
                    x,
                    row: 0,
                };
                x += width(label) + LEGEND_GAP;
                item
            })
            .collect();
    }
    let (mut x, mut row) = (LEFT, 1);
    let mut items = Vec::with_capacity(entries.len());
    for &(label, color) in entries {
        if x > LEFT && x + width(label) > right {
            (x, row) = (LEFT, row + 1);
        }
        items.push(LegendItem {
            label,
            color,
            x,
            row,
        });
        x += width(label) + LEGEND_GAP;
    }
    items
}

/// Maps data coordinates to the SVG's.
struct Frame {
    bounds: Bounds,
    /// Top edge of the plot area (under the title and legend rows).
    top: f32,
}

impl Frame {
    fn x(&self, x: f32) -> f32 {
        LEFT + self.bounds.x_fraction(x) * (WIDTH - LEFT - RIGHT)
    }

    fn y(&self, y: f32) -> f32 {
        self.top + (1.0 - self.bounds.y_fraction(y)) * PLOT_H
    }
}

/// Grid lines with labels, or the range's ends and the zero line.
fn grid(chart: &Chart, frame: &Frame) -> Markup {
    let b = frame.bounds;
    let mut marks: Vec<(f32, bool)> = chart.y_grid.iter().map(|&y| (y, true)).collect();
    if chart.y_grid.is_empty() {
        marks = vec![(b.y0, false), (b.y1, false)];
        if b.spans_zero() {
            marks.push((0.0, true));
        }
    }
    html! {
        @for (y, line) in marks {
            @if line {
                line x1=(LEFT) x2=(num(WIDTH - RIGHT)) y1=(num(frame.y(y))) y2=(num(frame.y(y)))
                    stroke="#ccc" {}
            }
            text x=(LEFT - 4.0) y=(num(frame.y(y) + 4.0)) text-anchor="end" { (format_number(y)) }
        }
    }
}

/// A series as polylines, broken where a point is not finite.
fn line(series: &Series, frame: &Frame) -> Markup {
    let runs = series
        .points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|run| !run.is_empty());
    html! {
        @for run in runs {
            polyline fill="none" stroke=(hex(series.color)) stroke-width="1.5"
                points=(points(run, frame)) {}
        }
    }
}

fn points(run: &[(f32, f32)], frame: &Frame) -> String {
    let xy: Vec<String> = run
        .iter()
        .map(|&(x, y)| format!("{},{}", num(frame.x(x)), num(frame.y(y))))
        .collect();
    xy.join(" ")
}

fn bar_marks(bars: &Bars, frame: &Frame) -> Markup {
    let y0 = frame.bounds.y0;
    html! {
        @for p in bars.places() {
            @let s = &bars.series[p.series];
            @let top = frame.y(p.value.max(y0));
            rect x=(num(frame.x(p.x0))) y=(num(top)) width=(num(frame.x(p.x1) - frame.x(p.x0)))
                height=(num(frame.y(y0) - top)) fill=(hex(s.color)) {
                @if let Some(note) = s.notes.get(p.group) { title { (note) } }
            }
        }
    }
}

fn x_axis(chart: &Chart, frame: &Frame) -> Markup {
    let b = frame.bounds;
    let y = frame.top + PLOT_H + 14.0;
    html! {
        @match &chart.marks {
            Marks::Lines(_) => {
                text x=(LEFT) y=(y) { (format_number(b.x0)) }
                text x=(num(WIDTH - RIGHT)) y=(y) text-anchor="end" { (format_number(b.x1)) }
            }
            Marks::Bars(bars) => {
                @for (g, name) in bars.groups.iter().enumerate() {
                    text x=(num(frame.x(g as f32 + 0.5))) y=(y) text-anchor="middle" { (name) }
                }
            }
        }
        text x=(num((LEFT + WIDTH - RIGHT) / 2.0)) y=(y + 12.0) text-anchor="middle" {
            (chart.x_label)
        }
    }
}

/// `#rrggbb`.
fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// A coordinate with one decimal.
fn num(v: f32) -> String {
    format!("{v:.1}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use handoff_learn::plot::{BarSeries, BLUE, RED};

    #[test]
    fn lines_become_polylines_split_at_gaps_and_labels_are_escaped() {
        let s = Series {
            label: "train <loss>".into(),
            points: vec![
                (0.0, 1.0),
                (1.0, 2.0),
                (2.0, f32::NAN),
                (3.0, 1.0),
                (4.0, 0.5),
            ],
            color: RED,
        };
        let svg = standalone(&Chart::lines("a & b", "step", vec![s]));
        assert_eq!(svg.matches("<polyline").count(), 2, "{svg}");
        assert!(
            svg.contains("train &lt;loss&gt;") && svg.contains("a &amp; b"),
            "{svg}"
        );
        assert!(svg.contains("stroke=\"#d62728\""), "{svg}");
        assert!(!svg.contains("NaN"), "{svg}");
    }

    #[test]
    fn a_legend_too_long_for_the_title_row_wraps_into_rows_below_it() {
        let red = [255, 0, 0];
        let short = legend_layout("loss", &[("train", red), ("validation", red)]);
        assert!(short.iter().all(|i| i.row == 0), "{short:?}");
        assert!(
            short[0].x > LEFT + 40.0,
            "right-aligned beside the title: {short:?}"
        );
        let long_names = [
            "robot",
            "robot + play",
            "robot + human w/ mask (ours)",
            "robot + human, no mask",
            "robot + human w/ mask, no grasp state",
        ];
        let entries: Vec<_> = long_names.iter().map(|&n| (n, red)).collect();
        let long = legend_layout("out-of-distribution success (%)", &entries);
        assert!(long.iter().all(|i| i.row >= 1), "below the title: {long:?}");
        assert!(long.iter().any(|i| i.row >= 2), "wrapped: {long:?}");
        for pair in long.windows(2).filter(|p| p[0].row == p[1].row) {
            let end = pair[0].x + (pair[0].label.len() + 2) as f32 * CHAR_W;
            assert!(end <= pair[1].x, "entries overlap: {pair:?}");
        }
        for item in &long {
            let end = item.x + (item.label.len() + 2) as f32 * CHAR_W;
            assert!(end <= WIDTH - RIGHT || item.x == LEFT, "{item:?}");
        }
    }

    #[test]
    fn bars_carry_their_notes_and_fill_their_share() {
        let chart = Chart {
            title: "success".into(),
            x_label: String::new(),
            y_range: Some((0.0, 100.0)),
            y_grid: vec![0.0, 100.0],
            marks: Marks::Bars(Bars {
                groups: vec!["reaching".into()],
                series: vec![BarSeries {
                    label: "ours".into(),
                    color: BLUE,
                    values: vec![50.0],
                    notes: vec!["ours: 50.0 ± 15.8".into()],
                }],
            }),
        };
        let svg = standalone(&chart);
        assert!(svg.contains("<title>ours: 50.0 ± 15.8</title>"), "{svg}");
        assert!(
            svg.contains(&format!("height=\"{:.1}\"", PLOT_H / 2.0)),
            "{svg}"
        );
        assert!(svg.contains(">reaching</text>"), "{svg}");
    }
}
