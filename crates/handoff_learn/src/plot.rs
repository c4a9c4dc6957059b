//! Minimal line plots drawn with the `image` crate: stacked panels, axes, a zero line, coloured
//! lines. No text (no font dependency): the file name and a legend in the caller's docs say
//! what is drawn.
use crate::error::{LearnError, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// Red: predictions / training loss.
pub const RED: [u8; 3] = [214, 39, 40];
/// Blue: ground truth / validation loss.
pub const BLUE: [u8; 3] = [31, 119, 180];

/// One line of a panel: `(x, y)` points and a colour.
#[derive(Clone, Debug)]
pub struct Series {
    /// Points in data coordinates.
    pub points: Vec<(f32, f32)>,
    /// RGB colour.
    pub color: [u8; 3],
}

const PANEL_W: u32 = 600;
const PANEL_H: u32 = 160;
const MARGIN: u32 = 12;

/// Draws `panels` stacked vertically (each with its own y range) and writes a PNG.
pub fn write_panels(path: &Path, panels: &[Vec<Series>]) -> Result<()> {
    let height = (PANEL_H + MARGIN) * panels.len().max(1) as u32 + MARGIN;
    let mut img = RgbImage::from_pixel(PANEL_W + 2 * MARGIN, height, Rgb([255, 255, 255]));
    for (i, panel) in panels.iter().enumerate() {
        let top = MARGIN + i as u32 * (PANEL_H + MARGIN);
        draw_panel(&mut img, top, panel);
    }
    img.save(path).map_err(|source| LearnError::Image { path: path.to_path_buf(), source })
}

fn draw_panel(img: &mut RgbImage, top: u32, panel: &[Series]) {
    let (x0, x1, y0, y1) = bounds(panel);
    let to_px = |x: f32, y: f32| {
        let px = MARGIN as f32 + (x - x0) / (x1 - x0) * (PANEL_W - 1) as f32;
        let py = top as f32 + (1.0 - (y - y0) / (y1 - y0)) * (PANEL_H - 1) as f32;
        (px, py)
    };
    let grey = [200, 200, 200];
    if y0 < 0.0 && y1 > 0.0 {
        let (_, zy) = to_px(x0, 0.0);
        line(img, (MARGIN as f32, zy), ((MARGIN + PANEL_W - 1) as f32, zy), grey);
    }
    draw_box(img, top);
    for series in panel {
        for w in series.points.windows(2) {
            line(img, to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), series.color);
        }
    }
}

fn draw_box(img: &mut RgbImage, top: u32) {
    let (l, r) = (MARGIN as f32, (MARGIN + PANEL_W - 1) as f32);
    let (t, b) = (top as f32, (top + PANEL_H - 1) as f32);
    let black = [0, 0, 0];
    line(img, (l, t), (r, t), black);
    line(img, (l, b), (r, b), black);
    line(img, (l, t), (l, b), black);
    line(img, (r, t), (r, b), black);
}

/// Data bounds over all finite points, padded so that flat lines are visible.
fn bounds(panel: &[Series]) -> (f32, f32, f32, f32) {
    let pts = panel.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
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

/// Draws a line by sampling it densely (clipped to the image).
fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), color: [u8; 3]) {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f32 / n as f32;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, Rgb(color));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_draws_coloured_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.png");
        let s = Series { points: vec![(0.0, 0.0), (1.0, 1.0)], color: RED };
        write_panels(&path, &[vec![s]]).unwrap();
        let img = image::open(&path).unwrap().into_rgb8();
        assert!(img.pixels().any(|p| p.0 == RED));
    }
}
