//! Minimal line plots drawn with the `image` crate: stacked panels, each with a title, a legend,
//! its y range, its x range and a zero line. Text uses a built-in 3×5 pixel font (upper case,
//! digits and a few signs), so there is no font dependency.
use crate::error::{LearnError, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// Red: predictions / training loss.
pub const RED: [u8; 3] = [214, 39, 40];
/// Blue: ground truth / validation loss.
pub const BLUE: [u8; 3] = [31, 119, 180];

/// One line of a panel: `(x, y)` points, a colour and a legend label.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points in data coordinates.
    pub points: Vec<(f32, f32)>,
    /// RGB colour.
    pub color: [u8; 3],
}

/// One panel: a title, an x-axis label and its lines.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Drawn above the panel on the left.
    pub title: String,
    /// Drawn under the panel, between the x range's ends.
    pub x_label: String,
    /// The lines, drawn in order; their labels form the legend above the panel on the right.
    pub series: Vec<Series>,
}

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

/// Draws `panels` stacked vertically (each with its own y range) and writes a PNG.
pub fn write_panels(path: &Path, panels: &[Panel]) -> Result<()> {
    let block = TITLE_H + PANEL_H + AXIS_H + GAP;
    let height = block * panels.len().max(1) as u32 + GAP;
    let mut img = RgbImage::from_pixel(LEFT + PANEL_W + RIGHT, height, Rgb([255, 255, 255]));
    for (i, panel) in panels.iter().enumerate() {
        let top = GAP + i as u32 * block + TITLE_H;
        draw_panel(&mut img, top, panel);
    }
    img.save(path).map_err(|source| LearnError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn draw_panel(img: &mut RgbImage, top: u32, panel: &Panel) {
    let (x0, x1, y0, y1) = bounds(&panel.series);
    let to_px = |x: f32, y: f32| {
        let px = LEFT as f32 + (x - x0) / (x1 - x0) * (PANEL_W - 1) as f32;
        let py = top as f32 + (1.0 - (y - y0) / (y1 - y0)) * (PANEL_H - 1) as f32;
        (px, py)
    };
    if y0 < 0.0 && y1 > 0.0 {
        let (_, zy) = to_px(x0, 0.0);
        line(
            img,
            (LEFT as f32, zy),
            ((LEFT + PANEL_W - 1) as f32, zy),
            GREY,
        );
        text_right(img, LEFT - 4, zy as u32 - 2 * SCALE, "0", BLACK);
    }
    draw_box(img, top);
    for series in &panel.series {
        for w in series.points.windows(2) {
            line(
                img,
                to_px(w[0].0, w[0].1),
                to_px(w[1].0, w[1].1),
                series.color,
            );
        }
    }
    draw_labels(img, top, panel, (x0, x1, y0, y1));
}

fn draw_labels(
    img: &mut RgbImage,
    top: u32,
    panel: &Panel,
    (x0, x1, y0, y1): (f32, f32, f32, f32),
) {
    let title_y = top - TITLE_H + 2;
    text(img, LEFT, title_y, &panel.title, BLACK);
    let mut right = LEFT + PANEL_W;
    for series in panel.series.iter().rev() {
        right = text_right(img, right, title_y, &series.label, series.color)
            .saturating_sub(3 * GLYPH_ADVANCE);
    }
    text_right(img, LEFT - 4, top, &format_number(y1), BLACK);
    text_right(
        img,
        LEFT - 4,
        top + PANEL_H - 5 * SCALE,
        &format_number(y0),
        BLACK,
    );
    let axis_y = top + PANEL_H + 4;
    text(img, LEFT, axis_y, &format_number(x0), BLACK);
    text_right(img, LEFT + PANEL_W, axis_y, &format_number(x1), BLACK);
    let label_w = text_width(&panel.x_label);
    text(
        img,
        LEFT + (PANEL_W.saturating_sub(label_w)) / 2,
        axis_y,
        &panel.x_label,
        BLACK,
    );
}

fn draw_box(img: &mut RgbImage, top: u32) {
    let (l, r) = (LEFT as f32, (LEFT + PANEL_W - 1) as f32);
    let (t, b) = (top as f32, (top + PANEL_H - 1) as f32);
    line(img, (l, t), (r, t), BLACK);
    line(img, (l, b), (r, b), BLACK);
    line(img, (l, t), (l, b), BLACK);
    line(img, (r, t), (r, b), BLACK);
}

/// Data bounds over all finite points, padded so that flat lines are visible.
fn bounds(series: &[Series]) -> (f32, f32, f32, f32) {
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

/// A short label for an axis end: integers as integers, otherwise three significant digits.
fn format_number(v: f32) -> String {
    let a = v.abs();
    if v == v.round() && a < 1e6 {
        format!("{v:.0}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.2}")
    } else {
        format!("{v:.1e}")
    }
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
    use super::*;

    fn panel(series: Vec<Series>) -> Panel {
        Panel {
            title: "delta_x".into(),
            x_label: "step".into(),
            series,
        }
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
        write_panels(&path, &[panel(vec![s])]).unwrap();
        let img = image::open(&path).unwrap().into_rgb8();
        assert!(img.pixels().any(|p| p.0 == RED));
        // The title is drawn in black above the panel box.
        let title_band = (GAP..GAP + TITLE_H).flat_map(|y| (LEFT..LEFT + 60).map(move |x| (x, y)));
        assert!(title_band
            .into_iter()
            .any(|(x, y)| img.get_pixel(x, y).0 == BLACK));
    }

    #[test]
    fn every_character_of_the_labels_has_a_glyph() {
        for c in "0123456789abcdefghijklmnopqrstuvwxyz.,-+:/_()%=|".chars() {
            assert_ne!(glyph(c), [0; 5], "{c}");
        }
        assert_eq!(glyph(' '), [0; 5]);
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
