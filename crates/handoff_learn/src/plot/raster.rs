//! The PNG backend of [`Chart`]: stacked charts drawn pixel by pixel, text in a built-in 3×5
//! pixel font (upper case, digits and a few signs).
use super::{format_number, Bars, Bounds, Chart, Marks};
use crate::error::{LearnError, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

const PANEL_W: u32 = 600;
const PANEL_H: u32 = 160;
const LEFT: u32 = 56;
const RIGHT: u32 = 12;
const TITLE_H: u32 = 16;
const AXIS_H: u32 = 16;
const GAP: u32 = 8;
/// Font scale: each font pixel is drawn as a SCALE × SCALE square.
const SCALE: u32 = 2;
const GLYPH_ADVANCE: u32 = 4 * SCALE;
const BLACK: [u8; 3] = [0, 0, 0];
const GREY: [u8; 3] = [200, 200, 200];

/// Draws `charts` stacked vertically and writes a PNG.
pub(super) fn write(path: &Path, charts: &[Chart]) -> Result<()> {
    render(charts)
        .save(path)
        .map_err(|source| LearnError::Image {
            path: path.to_path_buf(),
            source,
        })
}

fn render(charts: &[Chart]) -> RgbImage {
    let block = TITLE_H + PANEL_H + AXIS_H + GAP;
    let height = block * charts.len().max(1) as u32 + GAP;
    let mut img = RgbImage::from_pixel(LEFT + PANEL_W + RIGHT, height, Rgb([255, 255, 255]));
    for (i, chart) in charts.iter().enumerate() {
        let top = GAP + i as u32 * block + TITLE_H;
        draw_chart(&mut img, top, chart);
    }
    img
}

/// Maps data coordinates of one chart to pixels.
struct Frame {
    top: u32,
    bounds: Bounds,
}

impl Frame {
    fn px(&self, x: f32, y: f32) -> (f32, f32) {
        let px = LEFT as f32 + self.bounds.x_fraction(x) * (PANEL_W - 1) as f32;
        let py = self.top as f32 + (1.0 - self.bounds.y_fraction(y)) * (PANEL_H - 1) as f32;
        (px, py)
    }
}

fn draw_chart(img: &mut RgbImage, top: u32, chart: &Chart) {
    let frame = Frame {
        top,
        bounds: chart.bounds(),
    };
    draw_grid(img, &frame, chart);
    draw_box(img, top);
    match &chart.marks {
        Marks::Lines(series) => {
            for series in series {
                for w in series.points.windows(2) {
                    let (a, b) = (frame.px(w[0].0, w[0].1), frame.px(w[1].0, w[1].1));
                    line(img, a, b, series.color);
                }
            }
        }
        Marks::Bars(bars) => draw_bars(img, &frame, bars),
    }
    draw_labels(img, &frame, chart);
}

/// The zero line (where the range spans zero) and the grid lines with their labels.
fn draw_grid(img: &mut RgbImage, frame: &Frame, chart: &Chart) {
    let b = frame.bounds;
    let mut grid: Vec<(f32, String)> = chart
        .y_grid
        .iter()
        .map(|&y| (y, format_number(y)))
        .collect();
    if chart.y_grid.is_empty() && b.spans_zero() {
        grid.push((0.0, "0".into()));
    }
    for (y, text) in grid {
        let (_, py) = frame.px(b.x0, y);
        line(
            img,
            (LEFT as f32, py),
            ((LEFT + PANEL_W - 1) as f32, py),
            GREY,
        );
        text_right(
            img,
            LEFT - 4,
            (py as u32).saturating_sub(2 * SCALE),
            &text,
            BLACK,
        );
    }
}

fn draw_bars(img: &mut RgbImage, frame: &Frame, bars: &Bars) {
    for place in bars.places() {
        let color = bars.series[place.series].color;
        let (l, t) = frame.px(place.x0, place.value.max(frame.bounds.y0));
        let (r, b) = frame.px(place.x1, frame.bounds.y0);
        for y in t.round() as i64..=b.round() as i64 {
            line(img, (l, y as f32), (r, y as f32), color);
        }
    }
}

fn draw_labels(img: &mut RgbImage, frame: &Frame, chart: &Chart) {
    let (top, b) = (frame.top, frame.bounds);
    let title_y = top - TITLE_H + 2;
    text(img, LEFT, title_y, &chart.title, BLACK);
    let mut right = LEFT + PANEL_W;
    for (label, color) in chart.legend().into_iter().rev() {
        right = text_right(img, right, title_y, label, color).saturating_sub(3 * GLYPH_ADVANCE);
    }
    if chart.y_grid.is_empty() {
        text_right(img, LEFT - 4, top, &format_number(b.y1), BLACK);
        let bottom = top + PANEL_H - 5 * SCALE;
        text_right(img, LEFT - 4, bottom, &format_number(b.y0), BLACK);
    }
    let axis_y = top + PANEL_H + 4;
    match &chart.marks {
        Marks::Lines(_) => {
            text(img, LEFT, axis_y, &format_number(b.x0), BLACK);
            text_right(img, LEFT + PANEL_W, axis_y, &format_number(b.x1), BLACK);
        }
        Marks::Bars(bars) => {
            for (g, name) in bars.groups.iter().enumerate() {
                let (cx, _) = frame.px(g as f32 + 0.5, b.y0);
                let x = (cx as u32).saturating_sub(text_width(name) / 2);
                text(img, x, axis_y, name, BLACK);
            }
        }
    }
    let label_w = text_width(&chart.x_label);
    let x = LEFT + (PANEL_W.saturating_sub(label_w)) / 2;
    text(img, x, axis_y, &chart.x_label, BLACK);
}

fn draw_box(img: &mut RgbImage, top: u32) {
    let (l, r) = (LEFT as f32, (LEFT + PANEL_W - 1) as f32);
    let (t, b) = (top as f32, (top + PANEL_H - 1) as f32);
    line(img, (l, t), (r, t), BLACK);
    line(img, (l, b), (r, b), BLACK);
    line(img, (l, t), (l, b), BLACK);
    line(img, (r, t), (r, b), BLACK);
}

/// Draws a line by sampling it densely (clipped to the image).
fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), color: [u8; 3]) {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f32 / n as f32;
        put(
            img,
            (a.0 + t * (b.0 - a.0)) as i64,
            (a.1 + t * (b.1 - a.1)) as i64,
            color,
        );
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, color: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(color));
    }
}

fn text_width(s: &str) -> u32 {
    (s.chars().count() as u32 * GLYPH_ADVANCE).saturating_sub(SCALE)
}

/// Draws `s` with its top-left corner at `(x, y)`.
fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, color: [u8; 3]) {
    for (i, c) in s.chars().enumerate() {
        let rows = glyph(c);
        let left = x + i as u32 * GLYPH_ADVANCE;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3u32 {
                if bits >> (2 - col) & 1 == 1 {
                    for (dx, dy) in (0..SCALE).flat_map(|dx| (0..SCALE).map(move |dy| (dx, dy))) {
                        let px = left + col * SCALE + dx;
                        put(img, px as i64, (y + r as u32 * SCALE + dy) as i64, color);
                    }
                }
            }
        }
    }
}

/// Draws `s` ending at `right`; returns the x where it starts.
fn text_right(img: &mut RgbImage, right: u32, y: u32, s: &str, color: [u8; 3]) -> u32 {
    let x = right.saturating_sub(text_width(s));
    text(img, x, y, s, color);
    x
}

/// The 3×5 bitmap of a character (rows top to bottom, bit 2 = left column); lower case draws as
/// upper case and anything unknown as a blank.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        ':' => [0, 2, 0, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        '_' => [0, 0, 0, 0, 7],
        '(' => [2, 4, 4, 4, 2],
        ')' => [2, 1, 1, 1, 2],
        '%' => [5, 1, 2, 4, 5],
        '=' => [0, 7, 0, 7, 0],
        '|' => [2, 2, 2, 2, 2],
        _ => [0; 5],
    }
}

#[cfg(test)]
mod tests {
    use super::super::{write_png, BarSeries, Series, BLUE, RED};
    use super::*;

    fn panel(series: Vec<Series>) -> Chart {
        Chart::lines("delta_x", "step", series)
    }

    #[test]
    fn plot_draws_coloured_lines_and_labels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.png");
        let s = Series {
            label: "predicted".into(),
            points: vec![(0.0, 0.0), (1.0, 1.0)],
            color: RED,
        };
        write_png(&path, &[panel(vec![s])]).unwrap();
        let img = image::open(&path).unwrap().into_rgb8();
        assert!(img.pixels().any(|p| p.0 == RED));
        // The title is drawn in black above the panel box.
        let title_band = (GAP..GAP + TITLE_H).flat_map(|y| (LEFT..LEFT + 60).map(move |x| (x, y)));
        assert!(title_band
            .into_iter()
            .any(|(x, y)| img.get_pixel(x, y).0 == BLACK));
    }

    #[test]
    fn bars_fill_their_share_of_the_height() {
        let chart = Chart {
            title: "success".into(),
            x_label: String::new(),
            y_range: Some((0.0, 100.0)),
            y_grid: vec![0.0, 50.0, 100.0],
            marks: Marks::Bars(Bars {
                groups: vec!["a".into()],
                series: vec![BarSeries {
                    label: "half".into(),
                    color: BLUE,
                    values: vec![50.0],
                    notes: vec![],
                }],
            }),
        };
        let img = render(&[chart]);
        let top = GAP + TITLE_H;
        let column = |x: u32| {
            (top..top + PANEL_H)
                .filter(|&y| img.get_pixel(x, y).0 == BLUE)
                .count()
        };
        let filled = column(LEFT + PANEL_W / 2) as i64;
        assert!((filled - PANEL_H as i64 / 2).abs() <= 2, "{filled}");
        assert_eq!(column(LEFT + 2), 0);
    }

    #[test]
    fn every_character_of_the_labels_has_a_glyph() {
        for c in "0123456789abcdefghijklmnopqrstuvwxyz.,-+:/_()%=|".chars() {
            assert_ne!(glyph(c), [0; 5], "{c}");
        }
        assert_eq!(glyph(' '), [0; 5]);
    }
}
