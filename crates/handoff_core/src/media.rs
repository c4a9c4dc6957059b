//! Pictures a person can look at: PNG files, animated GIFs and contact sheets of frames.
//! Every file is written under a temporary name and renamed into place.
use crate::data::Frame;
use crate::error::{CoreError, Result};
use std::path::Path;

/// Writes `bytes` to `path` atomically (temporary sibling, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| CoreError::io(parent, e))?;
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| CoreError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| CoreError::io(path, e))
}

/// Writes a frame as a PNG file.
pub fn write_png(path: &Path, frame: &Frame) -> Result<()> {
    write_atomic(path, &frame.to_png()?)
}

/// Writes frames as an animated, looping GIF at `fps` frames per second, each scaled up by `scale`.
pub fn write_gif(path: &Path, frames: &[Frame], fps: u32, scale: u32) -> Result<()> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        let gif_err = |source| CoreError::Image {
            what: format!("GIF {}", path.display()),
            source,
        };
        enc.set_repeat(Repeat::Infinite).map_err(gif_err)?;
        let delay = image::Delay::from_numer_denom_ms(1000, fps.max(1));
        for f in frames {
            let big = upscale(f, scale.max(1));
            let rgba = image::RgbImage::from_raw(big.width(), big.height(), big.pixels().to_vec())
                .map(|rgb| image::DynamicImage::ImageRgb8(rgb).into_rgba8())
                .ok_or_else(|| {
                    CoreError::invalid("GIF frame", "pixel buffer does not match its size")
                })?;
            enc.encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .map_err(gif_err)?;
        }
    }
    write_atomic(path, &bytes)
}

/// Nearest-neighbour upscaling by an integer factor.
pub fn upscale(frame: &Frame, scale: u32) -> Frame {
    let (w, h) = (frame.width() * scale, frame.height() * scale);
    let mut out = Frame::black(w, h);
    for y in 0..h {
        for x in 0..w {
            out.set(x, y, frame.get(x / scale, y / scale));
        }
    }
    out
}

/// Tiles rows of frames into one image with a `gap`-pixel grey border; short rows are padded.
pub fn contact_sheet(rows: &[Vec<Frame>], gap: u32) -> Result<Frame> {
    let first = rows
        .iter()
        .flatten()
        .next()
        .ok_or_else(|| CoreError::invalid("contact sheet", "no frames"))?;
    let (fw, fh) = (first.width(), first.height());
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let (w, h) = (
        cols * (fw + gap) + gap,
        rows.len() as u32 * (fh + gap) + gap,
    );
    let mut sheet = Frame::new(w, h, vec![96; (w * h * 3) as usize])?;
    for (r, row) in rows.iter().enumerate() {
        for (c, f) in row.iter().enumerate() {
            if (f.width(), f.height()) != (fw, fh) {
                return Err(CoreError::invalid(
                    "contact sheet",
                    format!("frame {}x{} among {fw}x{fh} frames", f.width(), f.height()),
                ));
            }
            blit(
                &mut sheet,
                f,
                gap + c as u32 * (fw + gap),
                gap + r as u32 * (fh + gap),
            );
        }
    }
    Ok(sheet)
}

/// Copies `src` into `dst` with its top-left corner at (`x0`, `y0`).
pub fn blit(dst: &mut Frame, src: &Frame, x0: u32, y0: u32) {
    for y in 0..src.height().min(dst.height().saturating_sub(y0)) {
        for x in 0..src.width().min(dst.width().saturating_sub(x0)) {
            dst.set(x0 + x, y0 + y, src.get(x, y));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sheet_places_frames_on_a_grid() {
        let mut a = Frame::black(4, 3);
        a.set(0, 0, [255, 0, 0]);
        let sheet = contact_sheet(&[vec![a.clone(), a.clone()], vec![a]], 1).unwrap();
        assert_eq!((sheet.width(), sheet.height()), (11, 9));
        assert_eq!(sheet.get(1, 1), [255, 0, 0]);
        assert_eq!(sheet.get(6, 1), [255, 0, 0]);
        assert_eq!(sheet.get(6, 5), [96, 96, 96]);
    }

    #[test]
    fn gif_and_png_are_written_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let frames = vec![Frame::black(5, 5), Frame::new(5, 5, vec![200; 75]).unwrap()];
        write_gif(&dir.path().join("a.gif"), &frames, 5, 2).unwrap();
        write_png(&dir.path().join("a.png"), &frames[1]).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        assert!(image::open(dir.path().join("a.gif")).is_ok());
    }
}
