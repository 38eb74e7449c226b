//! Per-image masks (nerfstudio's `frames[i].mask_path`): which pixels of a
//! view may be trained on and scored. nerfstudio reads the mask image's first
//! channel, 0 = ignore (a passer-by, the photographer), non-zero = keep; we
//! accept 8/16-bit L, LA, RGB and RGBA files and keep a pixel whose first
//! channel is above half its range (> 127 of 255), so a mask saved with
//! anti-aliased or lossy edges still reads as the 0 / 255 it was meant to be.

use std::path::Path;

use super::{one_line, DatasetError, Result};

/// One bool per pixel, row-major, top row first, the size of its image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub keep: Vec<bool>,
}

impl Mask {
    /// Pixels kept.
    pub fn kept(&self) -> usize {
        self.keep.iter().filter(|&&k| k).count()
    }

    /// `n x n` blocks, cropped to `floor(w / n) x floor(h / n)` like the
    /// image: a block is kept only if every source pixel is. A majority
    /// vote would keep blocks whose box-filtered color is part passer-by,
    /// a corrupted target; dropping them costs only the mask's border.
    pub fn downscale(&self, n: u32) -> Mask {
        let n = n.max(1);
        let (nw, nh) = (self.width / n, self.height / n);
        let mut keep = Vec::with_capacity((nw * nh) as usize);
        for y in 0..nh {
            for x in 0..nw {
                let all = (0..n).all(|dy| (0..n).all(|dx| self.keep[((y * n + dy) * self.width + x * n + dx) as usize]));
                keep.push(all);
            }
        }
        Mask { width: nw, height: nh, keep }
    }
}

/// Decodes `path` (`field` the JSON field naming it, e.g.
/// `frames[3].mask_path`) and checks it is `width x height`, the size of its
/// image.
pub(crate) fn load_mask(file: &Path, field: &str, path: &Path, width: u32, height: u32) -> Result<Mask> {
    let err = |msg: String| DatasetError::Image { file: file.to_path_buf(), field: field.to_string(), image: path.to_path_buf(), msg };
    let reader = image::ImageReader::open(path).map_err(|e| err(format!("cannot read mask: {}", one_line(e))))?;
    let reader = reader.with_guessed_format().map_err(|e| err(format!("cannot read mask: {}", one_line(e))))?;
    let img = reader.decode().map_err(|e| err(format!("cannot decode mask: {}", one_line(e))))?;
    if (img.width(), img.height()) != (width, height) {
        return Err(err(format!("mask is {}x{}, its image {width}x{height}", img.width(), img.height())));
    }
    // The first channel (red, or the gray level) at 16 bits covers every
    // depth the decoder gives; converting a colour mask to gray would mix in
    // green and blue.
    let keep = if img.color().has_color() {
        img.to_rgba16().pixels().map(|p| p.0[0] > 32767).collect()
    } else {
        img.to_luma16().pixels().map(|p| p.0[0] > 32767).collect()
    };
    Ok(Mask { width, height, keep })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_block_is_kept_only_when_all_its_pixels_are() {
        // 5x2, downscale 2 -> 2x1 (the last column is cropped).
        let keep = [true, true, true, false, false, true, true, true, true, false].to_vec();
        let m = Mask { width: 5, height: 2, keep };
        assert_eq!(m.downscale(2), Mask { width: 2, height: 1, keep: vec![true, false] });
        assert_eq!(m.downscale(1), m);
        assert_eq!(m.kept(), 7);
    }

    #[test]
    fn masks_read_the_first_channel_and_must_match_the_image() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("transforms.json");
        let gray = dir.path().join("m.png");
        image::GrayImage::from_fn(3, 2, |x, _| image::Luma([[0, 128, 255][x as usize]])).save(&gray).unwrap();
        let m = load_mask(&file, "frames[0].mask_path", &gray, 3, 2).unwrap();
        assert_eq!(m.keep, [false, true, true, false, true, true]);
        // RGBA: red decides, not green or alpha.
        let rgba = dir.path().join("c.png");
        image::RgbaImage::from_fn(2, 1, |x, _| if x == 0 { image::Rgba([255, 0, 0, 0]) } else { image::Rgba([0, 255, 255, 255]) })
            .save(&rgba)
            .unwrap();
        assert_eq!(load_mask(&file, "f", &rgba, 2, 1).unwrap().keep, [true, false]);
        let e = load_mask(&file, "frames[0].mask_path", &gray, 4, 2).unwrap_err().to_string();
        assert!(e.contains("frames[0].mask_path") && e.contains("3x2") && !e.contains('\n'), "{e}");
        let e = load_mask(&file, "frames[1].mask_path", &dir.path().join("none.png"), 3, 2).unwrap_err().to_string();
        assert!(e.contains("frames[1].mask_path") && e.contains("none.png"), "{e}");
    }
}
