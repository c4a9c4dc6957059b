//! Helpers of the import tests: fixture paths, and videos encoded by FFmpeg's own encoder.
#![allow(dead_code)]
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The fixture folder (files written by h5py and by LeRobot itself, see its README.md).
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Grey level of source frame `n` in [`encode_grey_ramp`] videos.
pub fn grey(n: usize) -> u8 {
    (4 * n).min(252) as u8
}

/// Encodes `frames` frames of `width × height` at `fps` with libx264 (lossless, so grey levels
/// survive): frame `n` is grey [`grey`]`(n)` inside the centre square and pure red in the
/// side bands a centre crop removes. `extra` goes before the output name (e.g. timestamps).
pub fn encode_grey_ramp(
    path: &Path,
    frames: usize,
    width: u32,
    height: u32,
    fps: u32,
    extra: &[&str],
) {
    let side = width.min(height);
    let x0 = (width - side) / 2;
    let mut raw = Vec::with_capacity(frames * (width * height * 3) as usize);
    for n in 0..frames {
        for _y in 0..height {
            for x in 0..width {
                let inside = x >= x0 && x < x0 + side;
                let g = grey(n);
                raw.extend_from_slice(&if inside { [g, g, g] } else { [255, 0, 0] });
            }
        }
    }
    let size = format!("{width}x{height}");
    let mut child = Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &size,
        ])
        .args(["-r", &fps.to_string(), "-i", "pipe:0"])
        .args([
            "-c:v",
            "libx264",
            "-qp",
            "0",
            "-preset",
            "ultrafast",
            "-pix_fmt",
            "yuv444p",
        ])
        .args(extra)
        .arg(path)
        .stdin(Stdio::piped())
        .spawn()
        .expect("ffmpeg is installed (README set-up)");
    child.stdin.take().unwrap().write_all(&raw).unwrap();
    assert!(
        child.wait().unwrap().success(),
        "ffmpeg failed to encode {}",
        path.display()
    );
}

/// Mean of one channel of a frame.
pub fn mean(frame: &handoff_core::Frame, channel: usize) -> f64 {
    let px = frame.pixels();
    px.iter()
        .skip(channel)
        .step_by(3)
        .map(|&v| v as f64)
        .sum::<f64>()
        / (px.len() / 3) as f64
}
