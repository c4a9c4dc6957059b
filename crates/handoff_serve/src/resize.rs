//! Fitting a camera image of any size to the network's input size: center-crop to the input's
//! aspect ratio, then resize (bilinear, `image`'s triangle filter). An image already of the
//! input size is passed through untouched, so it reaches the network exactly as in training.
use handoff_core::Frame;
use image::imageops::{self, FilterType};
use image::RgbImage;

/// `frame` center-cropped to the aspect ratio of `[height, width]` and resized to it.
pub fn fit(frame: Frame, [height, width]: [u32; 2]) -> Frame {
    if (frame.width(), frame.height()) == (width, height) {
        return frame;
    }
    let (x, y, crop_w, crop_h) = center_crop(frame.width(), frame.height(), width, height);
    let (src_w, src_h) = (frame.width(), frame.height());
    let image = RgbImage::from_raw(src_w, src_h, frame.pixels().to_vec())
        .expect("a Frame holds width * height * 3 bytes");
    let cropped = imageops::crop_imm(&image, x, y, crop_w, crop_h).to_image();
    let resized = match (crop_w, crop_h) == (width, height) {
        true => cropped,
        false => imageops::resize(&cropped, width, height, FilterType::Triangle),
    };
    Frame::new(width, height, resized.into_raw()).expect("resized to width x height RGB")
}

/// The largest centered window `(x, y, w, h)` of a `src_w`×`src_h` image with the aspect ratio
/// of `dst_w`×`dst_h`.
fn center_crop(src_w: u32, src_h: u32, dst_w: u32, dst_h: u32) -> (u32, u32, u32, u32) {
    let (sw, sh, dw, dh) = (src_w as u64, src_h as u64, dst_w as u64, dst_h as u64);
    if sw * dh > sh * dw {
        let w = ((sh * dw + dh / 2) / dh).clamp(1, sw) as u32;
        ((src_w - w) / 2, 0, w, src_h)
    } else {
        let h = ((sw * dh + dw / 2) / dw).clamp(1, sh) as u32;
        (0, (src_h - h) / 2, src_w, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_of_the_input_size_is_untouched() {
        let frame = Frame::new(3, 2, (0..18).collect()).unwrap();
        assert_eq!(fit(frame.clone(), [2, 3]), frame);
    }

    #[test]
    fn crops_keep_the_center_and_the_aspect_ratio() {
        assert_eq!(center_crop(200, 100, 10, 10), (50, 0, 100, 100));
        assert_eq!(center_crop(100, 300, 10, 10), (0, 100, 100, 100));
        assert_eq!(center_crop(640, 480, 100, 100), (80, 0, 480, 480));
        assert_eq!(center_crop(100, 100, 10, 10), (0, 0, 100, 100));
    }

    #[test]
    fn a_wide_image_loses_its_sides_and_is_scaled_down() {
        // Left and right thirds red, middle third blue: the crop keeps the blue square.
        let mut frame = Frame::new(30, 10, vec![0; 900]).unwrap();
        for y in 0..10 {
            for x in 0..30 {
                let blue = (10..20).contains(&x);
                frame.set(x, y, if blue { [0, 0, 255] } else { [255, 0, 0] });
            }
        }
        let fitted = fit(frame, [5, 5]);
        assert_eq!((fitted.width(), fitted.height()), (5, 5));
        assert!(fitted.pixels().chunks(3).all(|p| p == [0, 0, 255]));
    }

    #[test]
    fn a_uniform_image_stays_uniform_at_any_size() {
        let frame = Frame::new(7, 13, vec![77; 7 * 13 * 3]).unwrap();
        let fitted = fit(frame, [24, 24]);
        assert!(fitted.pixels().iter().all(|&p| p == 77));
    }
}
