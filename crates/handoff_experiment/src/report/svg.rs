//! The SVG backend of [`handoff_learn::plot::Chart`]: the same charts as the PNGs, with text
//! drawn by the browser. Written with `maud`, so every label is escaped.
use handoff_learn::plot::{format_number, Bars, Bounds, Chart, Marks, Series};
use maud::{html, Markup};

const WIDTH: f32 = 668.0;
const LEFT: f32 = 56.0;
const RIGHT: f32 = 12.0;
const TOP: f32 = 24.0;
const PLOT_H: f32 = 160.0;
const BOTTOM: f32 = 30.0;
const HEIGHT: f32 = TOP + PLOT_H + BOTTOM;

/// A chart as an inline `<svg>` element.
pub fn chart(chart: &Chart) -> Markup {
    let frame = Frame {
        bounds: chart.bounds(),
    };
    html! {
        svg xmlns="http://www.w3.org/2000/svg" class="chart" width=(WIDTH) height=(HEIGHT)
            viewBox={"0 0 " (WIDTH) " " (HEIGHT)} font-family="sans-serif" font-size="11" {
            title { (chart.title) }
            text x=(LEFT) y="14" font-weight="bold" { (chart.title) }
            text x=(WIDTH - RIGHT) y="14" text-anchor="end" {
                @for (label, color) in chart.legend() {
                    tspan fill=(hex(color)) dx="12" { "■ " } tspan { (label) }
                }
            }
            (grid(chart, &frame))
            rect x=(LEFT) y=(TOP) width=(num(WIDTH - LEFT - RIGHT)) height=(PLOT_H)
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

/// Maps data coordinates to the SVG's.
struct Frame {
    bounds: Bounds,
}

impl Frame {
    fn x(&self, x: f32) -> f32 {
        LEFT + self.bounds.x_fraction(x) * (WIDTH - LEFT - RIGHT)
    }

    fn y(&self, y: f32) -> f32 {
        TOP + (1.0 - self.bounds.y_fraction(y)) * PLOT_H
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
    let y = TOP + PLOT_H + 14.0;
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
