//! Resampling recordings to handoff's rate and image size: which source frames become steps,
//! how source actions add up over a step, and the centre-square crop and area resize.
use handoff_core::Frame;
use image::{imageops, RgbImage};

/// The source frames that become the steps of an episode of `source_frames` frames recorded
/// at `source_fps`, resampled to `fps`: step `k` is the source frame nearest to `k / fps`.
/// Steps stop where the nearest frame would lie past the end.
pub fn step_frames(source_frames: usize, source_fps: f64, fps: f64) -> Vec<usize> {
    let ratio = source_fps / fps;
    (0..)
        .map(|k| (k as f64 * ratio).round() as usize)
        .take_while(|&j| j < source_frames)
        .collect()
}

/// The source steps `[from, to)` each output step spans: from its own frame to the next
/// step's frame (the last step runs to the end of the source).
pub fn step_spans(frames: &[usize], source_frames: usize) -> Vec<std::ops::Range<usize>> {
    frames
        .iter()
        .enumerate()
        .map(|(k, &from)| from..frames.get(k + 1).copied().unwrap_or(source_frames))
        .collect()
}

/// The centre square of an RGB image of `width × height`, scaled to `size × size` with a
/// triangle filter whose support grows with the reduction (an area-style, alias-free
/// downscale), as FFmpeg's `crop` + `scale=flags=area` does for videos.
pub fn square_frame(image: RgbImage, size: u32) -> Frame {
    let (w, h) = image.dimensions();
    let side = w.min(h);
    let square = imageops::crop_imm(&image, (w - side) / 2, (h - side) / 2, side, side).to_image();
    let scaled = if side == size {
        square
    } else {
        imageops::resize(&square, size, size, imageops::FilterType::Triangle)
    };
    let pixels = scaled.into_raw();
    debug_assert_eq!(pixels.len(), (size * size * 3) as usize);
    Frame::new(size, size, pixels).expect("a resized image has size × size × 3 bytes")
}

/// Wraps an angle difference into (−π, π].
pub fn wrap_angle(radians: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let wrapped = radians.rem_euclid(tau);
    if wrapped > std::f64::consts::PI {
        wrapped - tau
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thirty_hz_to_five_takes_every_sixth_frame() {
        assert_eq!(step_frames(20, 30.0, 5.0), vec![0, 6, 12, 18]);
        assert_eq!(step_frames(0, 30.0, 5.0), Vec::<usize>::new());
    }

    #[test]
    fn non_integer_ratios_take_the_nearest_frame() {
        // 29.97 fps to 5 Hz: 5.994 source frames per step.
        assert_eq!(step_frames(31, 29.97, 5.0), vec![0, 6, 12, 18, 24, 30]);
        // 20 Hz to 8 Hz: 2.5 source frames per step, halves round up.
        assert_eq!(step_frames(5, 20.0, 8.0), vec![0, 3]);
    }

    #[test]
    fn spans_cover_the_source_without_overlap() {
        let frames = step_frames(20, 30.0, 5.0);
        assert_eq!(step_spans(&frames, 20), vec![0..6, 6..12, 12..18, 18..20]);
    }

    #[test]
    fn square_frame_keeps_the_centre_and_averages_when_shrinking() {
        // 6×4: two red columns left, two blue columns right of a 4×4 green centre.
        let mut img = RgbImage::new(8, 4);
        for (x, _, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb(if x < 2 {
                [255, 0, 0]
            } else if x >= 6 {
                [0, 0, 255]
            } else {
                [0, 200, 0]
            });
        }
        let f = square_frame(img, 2);
        assert_eq!((f.width(), f.height()), (2, 2));
        for y in 0..2 {
            for x in 0..2 {
                assert_eq!(f.get(x, y), [0, 200, 0]);
            }
        }
    }

    #[test]
    fn angles_wrap_into_half_open_pi_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(2.0 * PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.3) - 0.3).abs() < 1e-12);
    }
}
