//! Plots as data: a [`Chart`] is a title, axes, a legend and its marks (lines or grouped bars).
//! One model feeds two backends: [`write_png`] rasterizes charts with the `image` crate (text in a
//! built-in 3×5 pixel font, so there is no font dependency; stacked charts make one PNG), and the
//! experiment report writes the same charts as SVG (text drawn by the browser).
//!
//! [`label_trace_charts`] (here) and `metrics::loss_chart` build the charts of
//! `label_traces_<episode>.png` and `loss.png`, so a report can draw them again from the run's
//! data; [`action_trace_charts`] those of an evaluation rollout's action trace.
mod raster;

use crate::error::Result;
use handoff_core::{Action, Episode};
use std::path::Path;

/// Red: predictions / training loss.
pub const RED: [u8; 3] = [214, 39, 40];
/// Blue: ground truth / validation loss.
pub const BLUE: [u8; 3] = [31, 119, 180];
/// Colours of bar series, in order (cycled).
pub const PALETTE: [[u8; 3]; 6] = [
    [0x88, 0x88, 0x88],
    [0xc9, 0xa2, 0x27],
    [0x2a, 0x7d, 0xe1],
    [0xd9, 0x53, 0x4f],
    [0x5c, 0xb8, 0x5c],
    [0x9b, 0x59, 0xb6],
];

/// One line: `(x, y)` points, a colour and a legend label.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points in data coordinates.
    pub points: Vec<(f32, f32)>,
    /// RGB colour.
    pub color: [u8; 3],
}

/// One series of a grouped bar chart: a value per group.
#[derive(Clone, Debug, PartialEq)]
pub struct BarSeries {
    /// Legend text.
    pub label: String,
    /// RGB colour.
    pub color: [u8; 3],
    /// One value per group, in the order of [`Bars::groups`].
    pub values: Vec<f32>,
    /// One note per group (a tooltip in SVG; may be empty).
    pub notes: Vec<String>,
}

/// Grouped bars: one group per category, one bar per series in each group.
#[derive(Clone, Debug, PartialEq)]
pub struct Bars {
    /// Group names, drawn under the x axis.
    pub groups: Vec<String>,
    /// The series, drawn left to right within each group.
    pub series: Vec<BarSeries>,
}

/// What a chart draws inside its axes.
#[derive(Clone, Debug, PartialEq)]
pub enum Marks {
    /// Lines, drawn in order.
    Lines(Vec<Series>),
    /// Grouped bars.
    Bars(Bars),
}

/// One chart: a title, axes, a legend (the marks' labels) and the marks.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Drawn above the chart on the left.
    pub title: String,
    /// Drawn under the x axis.
    pub x_label: String,
    /// The y range; `None`: the data's range, padded so flat lines are visible.
    pub y_range: Option<(f32, f32)>,
    /// Values of horizontal grid lines with labels; empty: only the range's ends are labelled.
    pub y_grid: Vec<f32>,
    /// Lines or bars.
    pub marks: Marks,
}

/// A chart's data ranges: the x range maps to the plot's width, the y range to its height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Left end of the x range.
    pub x0: f32,
    /// Right end of the x range.
    pub x1: f32,
    /// Bottom of the y range.
    pub y0: f32,
    /// Top of the y range.
    pub y1: f32,
}

impl Bounds {
    /// Where `x` lies across the range: 0 at `x0`, 1 at `x1`.
    pub fn x_fraction(&self, x: f32) -> f32 {
        (x - self.x0) / (self.x1 - self.x0)
    }

    /// Where `y` lies up the range: 0 at `y0`, 1 at `y1`.
    pub fn y_fraction(&self, y: f32) -> f32 {
        (y - self.y0) / (self.y1 - self.y0)
    }

    /// Whether the y range spans zero (a zero line is drawn).
    pub fn spans_zero(&self) -> bool {
        self.y0 < 0.0 && self.y1 > 0.0
    }
}

impl Chart {
    /// A line chart with the data's y range.
    pub fn lines(
        title: impl Into<String>,
        x_label: impl Into<String>,
        series: Vec<Series>,
    ) -> Chart {
        Chart {
            title: title.into(),
            x_label: x_label.into(),
            y_range: None,
            y_grid: vec![],
            marks: Marks::Lines(series),
        }
    }

    /// The legend entries: label and colour of every line or bar series, in drawing order.
    pub fn legend(&self) -> Vec<(&str, [u8; 3])> {
        match &self.marks {
            Marks::Lines(series) => series.iter().map(|s| (s.label.as_str(), s.color)).collect(),
            Marks::Bars(bars) => bars
                .series
                .iter()
                .map(|s| (s.label.as_str(), s.color))
                .collect(),
        }
    }

    /// The data ranges: bars span one unit per group; lines their finite points.
    pub fn bounds(&self) -> Bounds {
        let (x0, x1, y0, y1) = match &self.marks {
            Marks::Lines(series) => line_bounds(series),
            Marks::Bars(bars) => bar_bounds(bars),
        };
        let (y0, y1) = self.y_range.unwrap_or((y0, y1));
        Bounds { x0, x1, y0, y1 }
    }
}

/// Data bounds over all finite points, padded so that flat lines are visible.
fn line_bounds(series: &[Series]) -> (f32, f32, f32, f32) {
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for &(x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return (0.0, 1.0, -1.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    (x0, x1.max(x0 + 1e-3), y0 - pad, y1 + pad)
}

fn bar_bounds(bars: &Bars) -> (f32, f32, f32, f32) {
    let top = bars
        .series
        .iter()
        .flat_map(|s| s.values.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max);
    (0.0, bars.groups.len().max(1) as f32, 0.0, top.max(1e-3))
}

/// One bar: its series, its group and its span in data coordinates (x from `x0` to `x1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BarPlace {
    /// Index of the series.
    pub series: usize,
    /// Index of the group.
    pub group: usize,
    /// Left edge (data units: group `g` spans `g..g + 1`).
    pub x0: f32,
    /// Right edge.
    pub x1: f32,
    /// The value (bar height).
    pub value: f32,
}

impl Bars {
    /// Every bar's place: the bars of a group fill its middle 80 %, a small gap between bars.
    pub fn places(&self) -> Vec<BarPlace> {
        let n = self.series.len().max(1) as f32;
        let width = 0.8 / n;
        let mut out = vec![];
        for (group, _) in self.groups.iter().enumerate() {
            for (series, s) in self.series.iter().enumerate() {
                let Some(&value) = s.values.get(group) else {
                    continue;
                };
                let x0 = group as f32 + 0.1 + width * series as f32;
                out.push(BarPlace {
                    series,
                    group,
                    x0,
                    x1: x0 + width * 0.9,
                    value,
                });
            }
        }
        out
    }
}

/// A short label for an axis value: integers as integers, otherwise three significant digits.
pub fn format_number(v: f32) -> String {
    let a = v.abs();
    if (v == v.round() && a < 1e6) || a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
}

/// Draws `charts` stacked vertically (each with its own ranges) and writes a PNG.
pub fn write_png(path: &Path, charts: &[Chart]) -> Result<()> {
    raster::write(path, charts)
}

/// The charts of `label_traces_<index>.png`: one per action component (`names`), the true
/// action in blue and the label in red, against the step.
pub fn label_trace_charts(index: usize, episode: &Episode, names: &[&str]) -> Vec<Chart> {
    let series = |d: usize, truth: bool, color| Series {
        label: if truth { "true" } else { "predicted" }.into(),
        points: episode
            .steps
            .iter()
            .enumerate()
            .filter_map(|(t, s)| {
                let action = if truth { s.true_action? } else { s.action? };
                Some((t as f32, action.to_vec()[d]))
            })
            .collect(),
        color,
    };
    let chart = |(d, name): (usize, &&str)| {
        Chart::lines(
            format!("episode {index}: {name}"),
            "step",
            vec![series(d, true, BLUE), series(d, false, RED)],
        )
    };
    names.iter().enumerate().map(chart).collect()
}

/// The charts of a rollout's action trace: one per action component (`names`), the commanded
/// value against the step, on the actions' range [-1, 1] (a little wider, so that a command at
/// either end stays visible).
pub fn action_trace_charts(title: &str, actions: &[Action], names: &[&str]) -> Vec<Chart> {
    let chart = |(d, name): (usize, &&str)| Chart {
        y_range: Some((-1.1, 1.1)),
        y_grid: vec![-1.0, 0.0, 1.0],
        ..Chart::lines(
            format!("{title}: {name}"),
            "step",
            vec![Series {
                label: "commanded".into(),
                points: actions
                    .iter()
                    .enumerate()
                    .filter_map(|(t, a)| Some((t as f32, *a.to_vec().get(d)?)))
                    .collect(),
                color: RED,
            }],
        )
    };
    names.iter().enumerate().map(chart).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_traces_draw_each_component_per_step() {
        let actions = [
            Action::position([0.5, -0.25, -1.0], 1.0),
            Action::position([0.0, 0.25, 0.5], -1.0),
        ];
        let names = ["delta_x", "delta_y", "delta_z", "gripper"];
        let charts = action_trace_charts("white_seed7_failure", &actions, &names);
        assert_eq!(charts.len(), 4);
        assert_eq!(charts[3].title, "white_seed7_failure: gripper");
        let Marks::Lines(lines) = &charts[2].marks else {
            panic!("lines expected");
        };
        assert_eq!(lines[0].points, vec![(0.0, -1.0), (1.0, 0.5)]);
        let b = charts[3].bounds();
        assert!(b.y0 < -1.0 && b.y1 > 1.0, "{b:?}");
    }

    #[test]
    fn line_bounds_pad_the_data_and_ignore_non_finite_points() {
        let chart = Chart::lines(
            "t",
            "step",
            vec![Series {
                label: "a".into(),
                points: vec![(0.0, 1.0), (10.0, 3.0), (5.0, f32::NAN)],
                color: RED,
            }],
        );
        let b = chart.bounds();
        assert_eq!((b.x0, b.x1), (0.0, 10.0));
        assert!(
            (b.y0 - 0.9).abs() < 1e-6 && (b.y1 - 3.1).abs() < 1e-6,
            "{b:?}"
        );
        assert!(!b.spans_zero());
        assert_eq!(b.x_fraction(5.0), 0.5);
    }

    #[test]
    fn bars_of_a_group_stay_inside_it_in_series_order() {
        let bars = Bars {
            groups: vec!["a".into(), "b".into()],
            series: (0..3)
                .map(|i| BarSeries {
                    label: format!("s{i}"),
                    color: PALETTE[i],
                    values: vec![10.0 * i as f32, 50.0],
                    notes: vec![],
                })
                .collect(),
        };
        let places = bars.places();
        assert_eq!(places.len(), 6);
        for p in &places {
            assert!(
                p.x0 >= p.group as f32 && p.x1 <= p.group as f32 + 1.0,
                "{p:?}"
            );
        }
        assert!(places[0].x1 < places[1].x0 && places[1].x1 < places[2].x0);
        assert_eq!(places[2].value, 20.0);
        let chart = Chart {
            title: "t".into(),
            x_label: String::new(),
            y_range: Some((0.0, 100.0)),
            y_grid: vec![0.0, 50.0, 100.0],
            marks: Marks::Bars(bars),
        };
        assert_eq!(chart.bounds().y1, 100.0);
        assert_eq!(chart.legend()[1], ("s1", PALETTE[1]));
    }

    #[test]
    fn axis_numbers_are_short() {
        assert_eq!(format_number(3000.0), "3000");
        assert_eq!(format_number(0.1234), "0.12");
        assert_eq!(format_number(-1.05), "-1.05");
        assert_eq!(format_number(12.34), "12.3");
        assert_eq!(format_number(0.00123), "1.2e-3");
    }
}
