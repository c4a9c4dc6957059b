//! Pure image functions of handoff: the fixed embodiment mask, random-shift augmentation and
//! normalization of eye-in-hand frames into CHW `f32` buffers.
//!
//! The same [`MaskSpec`] is recorded with every trained model and applied identically in
//! training, labeling, evaluation and serving. The whole pipeline for one frame is one pass,
//! [`prepare_into`]: mask the top rows (set them to zero), optionally shift the masked image
//! (pad by replicating the edge, crop a window), then map bytes to `x / 255 - 0.5`.
//!
//! ```
//! use handoff_core::Frame;
//! use handoff_vision::{prepare, MaskSpec, Shift};
//! let frame = Frame::black(100, 100);
//! let mask = MaskSpec::paper();
//! assert_eq!(mask.masked_rows(100), 36);
//! let chw = prepare(&frame, &mask, Shift::NONE);
//! assert_eq!(chw.len(), 3 * 100 * 100);
//! assert_eq!(chw[0], -0.5); // black (and masked) pixels normalize to -0.5
//! ```
#![deny(missing_docs)]

use handoff_core::Frame;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Errors from building vision parameters.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// The mask fraction is outside [0, 1] or not finite.
    #[error("mask field `top_fraction`: {value} is not within [0, 1]")]
    MaskFraction {
        /// The offending value.
        value: f32,
    },
    /// The augmentation probability is outside [0, 1] or not finite.
    #[error("augmentation field `probability`: {value} is not within [0, 1]")]
    Probability {
        /// The offending value.
        value: f32,
    },
}

/// The fixed region hidden from every image: the top `top_fraction` of the rows are zeroed.
///
/// The paper zeroes the top 36 rows of a 100×100 image: `top_fraction = 0.36`. The no-mask
/// ablation uses `top_fraction = 0`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaskSpec {
    /// Fraction of the image height, from the top, set to zero.
    pub top_fraction: f32,
}

impl MaskSpec {
    /// The paper's mask: the top 36 % of the rows.
    pub fn paper() -> Self {
        MaskSpec { top_fraction: 0.36 }
    }

    /// No mask (the no-mask ablation).
    pub fn none() -> Self {
        MaskSpec { top_fraction: 0.0 }
    }

    /// Checks that the fraction is within [0, 1].
    pub fn validated(self) -> Result<Self, VisionError> {
        match self.top_fraction.is_finite() && (0.0..=1.0).contains(&self.top_fraction) {
            true => Ok(self),
            false => Err(VisionError::MaskFraction {
                value: self.top_fraction,
            }),
        }
    }

    /// Number of rows zeroed in an image `height` rows tall: `round(top_fraction * height)`.
    pub fn masked_rows(&self, height: u32) -> u32 {
        ((self.top_fraction * height as f32).round() as u32).min(height)
    }

    /// Returns a masked copy of `frame` (top rows set to zero).
    pub fn apply(&self, frame: &Frame) -> Frame {
        let mut out = frame.clone();
        let rows = self.masked_rows(frame.height()) as usize;
        let row_bytes = frame.width() as usize * 3;
        out.pixels_mut()[..rows * row_bytes].fill(0);
        out
    }
}

/// The random-shift augmentation: pad every side by `pad` pixels (replicating the edge) and
/// crop a window of the original size, applied with probability `probability`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShiftSpec {
    /// Padding on each side, in pixels (paper: 4).
    pub pad: u32,
    /// Probability that a sample is shifted at all (paper: 0.8).
    pub probability: f32,
}

impl ShiftSpec {
    /// The paper's augmentation: pad 4, applied with probability 0.8.
    pub fn paper() -> Self {
        ShiftSpec {
            pad: 4,
            probability: 0.8,
        }
    }

    /// No augmentation.
    pub fn none() -> Self {
        ShiftSpec {
            pad: 0,
            probability: 0.0,
        }
    }

    /// Checks that the probability is within [0, 1].
    pub fn validated(self) -> Result<Self, VisionError> {
        match self.probability.is_finite() && (0.0..=1.0).contains(&self.probability) {
            true => Ok(self),
            false => Err(VisionError::Probability {
                value: self.probability,
            }),
        }
    }

    /// Draws one shift. Use the same returned [`Shift`] for both frames of an inverse-model pair.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Shift {
        if self.pad == 0 || rng.random::<f32>() >= self.probability {
            return Shift::NONE;
        }
        let span = 2 * self.pad as i32;
        let dx = rng.random_range(0..=span) - self.pad as i32;
        let dy = rng.random_range(0..=span) - self.pad as i32;
        Shift { dx, dy }
    }
}

/// A crop offset: output pixel `(x, y)` reads the (edge-clamped) input pixel `(x + dx, y + dy)`.
///
/// Cropping the window at offset `(pad + dx, pad + dy)` of the edge-padded image is the same thing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Shift {
    /// Horizontal offset in pixels.
    pub dx: i32,
    /// Vertical offset in pixels.
    pub dy: i32,
}

impl Shift {
    /// No shift.
    pub const NONE: Shift = Shift { dx: 0, dy: 0 };
}

/// Normalizes one byte to [-0.5, 0.5]: `x / 255 - 0.5`.
pub fn normalize_byte(x: u8) -> f32 {
    x as f32 / 255.0 - 0.5
}

/// Masks, shifts and normalizes `frame` into `out`, laid out channel-major (CHW, `3 * h * w`).
///
/// Masking happens before the shift (the paper masks the recorded images, then augments), so
/// the mask boundary moves with the shift; edge replication reads the zeroed rows as zero.
///
/// # Panics
/// When `out.len() != 3 * width * height` (a caller bug: buffers are sized from the frame).
pub fn prepare_into(frame: &Frame, mask: &MaskSpec, shift: Shift, out: &mut [f32]) {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    assert_eq!(
        out.len(),
        3 * w * h,
        "output buffer must hold 3×{h}×{w} values"
    );
    let masked = mask.masked_rows(frame.height()) as usize;
    let pixels = frame.pixels();
    let plane = w * h;
    for y in 0..h {
        let sy = clamp_index(y as i32 + shift.dy, h);
        for x in 0..w {
            let sx = clamp_index(x as i32 + shift.dx, w);
            let src = (sy * w + sx) * 3;
            let dst = y * w + x;
            for c in 0..3 {
                let byte = if sy < masked { 0 } else { pixels[src + c] };
                out[c * plane + dst] = normalize_byte(byte);
            }
        }
    }
}

/// Like [`prepare_into`], allocating the output.
pub fn prepare(frame: &Frame, mask: &MaskSpec, shift: Shift) -> Vec<f32> {
    let mut out = vec![0.0; 3 * frame.width() as usize * frame.height() as usize];
    prepare_into(frame, mask, shift, &mut out);
    out
}

/// Prepares an inverse-model pair with the SAME shift on both frames, into a 6-channel buffer
/// (`[frame_t; frame_t+1]`, early fusion).
pub fn prepare_pair_into(
    first: &Frame,
    second: &Frame,
    mask: &MaskSpec,
    shift: Shift,
    out: &mut [f32],
) {
    let half = out.len() / 2;
    let (a, b) = out.split_at_mut(half);
    prepare_into(first, mask, shift, a);
    prepare_into(second, mask, shift, b);
}

/// Shifts the raw bytes of `frame` (edge replication), without masking or normalization.
pub fn shift_frame(frame: &Frame, shift: Shift) -> Frame {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let mut out = frame.clone();
    let (src, dst) = (frame.pixels(), out.pixels_mut());
    for y in 0..h {
        let sy = clamp_index(y as i32 + shift.dy, h);
        for x in 0..w {
            let sx = clamp_index(x as i32 + shift.dx, w);
            let (s, d) = ((sy * w + sx) * 3, (y * w + x) * 3);
            dst[d..d + 3].copy_from_slice(&src[s..s + 3]);
        }
    }
    out
}

fn clamp_index(i: i32, len: usize) -> usize {
    i.clamp(0, len as i32 - 1) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A 4×4 gray-ramp frame: pixel (x, y) has all channels `10 * (y * 4 + x)`.
    fn ramp() -> Frame {
        let mut f = Frame::black(4, 4);
        for y in 0..4 {
            for x in 0..4 {
                let v = (10 * (y * 4 + x)) as u8;
                f.set(x, y, [v, v, v]);
            }
        }
        f
    }

    fn channel0(f: &Frame) -> Vec<u8> {
        f.pixels().iter().step_by(3).copied().collect()
    }

    #[test]
    fn paper_mask_zeroes_36_rows_of_100() {
        let mut f = Frame::black(100, 100);
        f.pixels_mut().fill(200);
        let m = MaskSpec::paper().apply(&f);
        assert_eq!(MaskSpec::paper().masked_rows(100), 36);
        assert!(m.pixels()[..36 * 300].iter().all(|&b| b == 0));
        assert!(m.pixels()[36 * 300..].iter().all(|&b| b == 200));
    }

    #[test]
    fn mask_golden_4x4() {
        // round(0.5 * 4) = 2 rows.
        let m = MaskSpec { top_fraction: 0.5 }.apply(&ramp());
        assert_eq!(
            channel0(&m),
            vec![0, 0, 0, 0, 0, 0, 0, 0, 80, 90, 100, 110, 120, 130, 140, 150]
        );
    }

    #[test]
    fn shift_golden_4x4() {
        let s = shift_frame(&ramp(), Shift { dx: 1, dy: -1 });
        // Row 0 reads row -1 -> clamped to row 0; columns read x + 1, clamped to 3.
        assert_eq!(
            channel0(&s),
            vec![10, 20, 30, 30, 10, 20, 30, 30, 50, 60, 70, 70, 90, 100, 110, 110]
        );
    }

    #[test]
    fn prepare_masks_then_shifts_then_normalizes() {
        let mask = MaskSpec { top_fraction: 0.25 }; // 1 row
        let out = prepare(&ramp(), &mask, Shift { dx: 0, dy: 1 });
        let expected: Vec<f32> = [
            40u8, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150, 120, 130, 140, 150,
        ]
        .iter()
        .map(|&b| normalize_byte(b))
        .collect();
        assert_eq!(&out[..16], &expected[..]);
        let up = prepare(&ramp(), &mask, Shift { dx: 0, dy: -1 });
        assert_eq!(up[0], -0.5); // the masked row 0 replicates upward as zeros
        assert_eq!(up[4], -0.5);
        assert_eq!(up[8], normalize_byte(40));
    }

    #[test]
    fn normalization_range() {
        assert_eq!(normalize_byte(0), -0.5);
        assert_eq!(normalize_byte(255), 0.5);
    }

    #[test]
    fn pair_gets_the_same_shift_on_both_frames() {
        let a = ramp();
        let b = shift_frame(&ramp(), Shift { dx: 1, dy: 0 });
        let shift = Shift { dx: -1, dy: 1 };
        let mut pair = vec![0.0; 6 * 16];
        prepare_pair_into(&a, &b, &MaskSpec::none(), shift, &mut pair);
        assert_eq!(&pair[..48], &prepare(&a, &MaskSpec::none(), shift)[..]);
        assert_eq!(&pair[48..], &prepare(&b, &MaskSpec::none(), shift)[..]);
    }

    #[test]
    fn sampled_shifts_stay_within_pad_and_respect_probability() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let spec = ShiftSpec::paper();
        let shifts: Vec<Shift> = (0..2000).map(|_| spec.sample(&mut rng)).collect();
        assert!(shifts.iter().all(|s| s.dx.abs() <= 4 && s.dy.abs() <= 4));
        let unshifted = shifts.iter().filter(|s| **s == Shift::NONE).count() as f32 / 2000.0;
        // 20 % not augmented, plus 1/81 of the augmented ones land on (0, 0).
        assert!((unshifted - (0.2 + 0.8 / 81.0)).abs() < 0.04, "{unshifted}");
        assert_eq!(ShiftSpec::none().sample(&mut rng), Shift::NONE);
    }

    #[test]
    fn invalid_specs_are_refused() {
        assert!(MaskSpec { top_fraction: 1.5 }.validated().is_err());
        assert!(ShiftSpec {
            pad: 4,
            probability: f32::NAN
        }
        .validated()
        .is_err());
    }
}
