//! Image output: 8-bit conversion, atomic PNG writing, a prediction | ground
//! truth strip and the depth / opacity visualisations.

use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};

use crate::io::{one_line, write_atomic};
use super::{check_rgb, MetricsError, OutputError};

/// Width in pixels of the gap between the two halves of [`side_by_side`].
pub const GAP_PX: u32 = 4;
/// Value of the gap's pixels (mid grey, distinct from the usual white or black
/// backgrounds so the seam stays visible).
pub const GAP_GREY: f32 = 0.5;

/// 8-bit RGB of an `f32` image: clamp to `[0, 1]`, scale by 255, round to
/// nearest. NaN becomes 0.
pub fn to_rgb8(rgb: &[f32]) -> Vec<u8> {
    // `as u8` saturates and maps NaN to 0.
    rgb.iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect()
}

/// Writes a `width x height` RGB image as an 8-bit PNG, atomically (to
/// `<path>.tmp` in the same folder, then renamed). Errors name `path`.
pub fn save_png(path: &Path, width: u32, height: u32, rgb: &[f32]) -> Result<(), OutputError> {
    check_rgb(path, "rgb", width, height, rgb)?;
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes)
        .write_image(&to_rgb8(rgb), width, height, ExtendedColorType::Rgb8)
        .map_err(|e| OutputError::Encode {
            path: path.to_path_buf(),
            msg: one_line(e),
        })?;
    Ok(write_atomic(path, &bytes)?)
}

/// `left | gap | right`: two `width x height` images side by side (prediction
/// left, ground truth right by convention), separated by [`GAP_PX`] columns of
/// [`GAP_GREY`]. Returns the strip and its width `2 * width + GAP_PX`; the
/// height is unchanged.
pub fn side_by_side(
    left: &[f32],
    right: &[f32],
    width: u32,
    height: u32,
) -> Result<(Vec<f32>, u32), MetricsError> {
    let (w, h) = (width as usize, height as usize);
    let expected = w.saturating_mul(h).saturating_mul(3);
    for img in [left, right] {
        if img.len() != expected {
            return Err(MetricsError::Shape {
                len: img.len(),
                width: w,
                height: h,
                expected,
            });
        }
    }
    let out_w = 2 * width + GAP_PX;
    let mut out = Vec::with_capacity(out_w as usize * h * 3);
    for y in 0..h {
        let row = 3 * w * y..3 * w * (y + 1);
        out.extend_from_slice(&left[row.clone()]);
        out.extend(std::iter::repeat_n(GAP_GREY, 3 * GAP_PX as usize));
        out.extend_from_slice(&right[row]);
    }
    Ok((out, out_w))
}

/// Google's Turbo colormap (A. Mikhailov, 2019) through its degree-5
/// polynomial approximation by R. Du (gist mikhailov-work/0d177465a8151eb6ede1768d51d476c7,
/// Apache-2.0 coefficients). `t` is clamped to `[0, 1]`: 0 is near black, 0.1
/// blue, 0.5 green, 1 dark red; the output is clamped to `[0, 1]` (the fit undershoots
/// slightly at the ends).
pub fn turbo(t: f32) -> [f32; 3] {
    const R: [f64; 6] = [
        0.13572138,
        4.61539260,
        -42.66032258,
        132.13108234,
        -152.94239396,
        59.28637943,
    ];
    const G: [f64; 6] = [
        0.09140261,
        2.19418839,
        4.84296658,
        -14.18503333,
        4.27729857,
        2.82956604,
    ];
    const B: [f64; 6] = [
        0.10667330,
        12.64194608,
        -60.58204836,
        110.36276771,
        -89.90310912,
        27.34824973,
    ];
    let x = f64::from(t.clamp(0.0, 1.0));
    // Horner's scheme of c0 + c1 x + ... + c5 x^5.
    let p = |c: &[f64; 6]| {
        c.iter()
            .rev()
            .fold(0.0, |acc, &k| acc * x + k)
            .clamp(0.0, 1.0) as f32
    };
    [p(&R), p(&G), p(&B)]
}

/// Depth visualisation: `(depth - near) / (far - near)` through [`turbo`]
/// (near blue, far red), multiplied by the opacity (accumulated alpha,
/// clamped to `[0, 1]`) so empty space fades to black instead of showing the
/// meaningless depth of a transparent ray. Non-finite depth is drawn black.
/// `depth` and `opacity` hold one float per pixel; the result is RGB.
pub fn depth_image(
    depth: &[f32],
    opacity: &[f32],
    near: f32,
    far: f32,
) -> Result<Vec<f32>, MetricsError> {
    if depth.len() != opacity.len() {
        return Err(MetricsError::LengthMismatch {
            a: depth.len(),
            b: opacity.len(),
        });
    }
    // `!(near < far)` also rejects NaN.
    if !near.is_finite() || !far.is_finite() || near >= far {
        return Err(MetricsError::DepthRange { near, far });
    }
    let mut out = Vec::with_capacity(3 * depth.len());
    for (&d, &a) in depth.iter().zip(opacity) {
        let a = if a.is_nan() { 0.0 } else { a.clamp(0.0, 1.0) };
        let c = if d.is_finite() {
            turbo((d - near) / (far - near))
        } else {
            [0.0; 3]
        };
        out.extend(c.iter().map(|v| v * a));
    }
    Ok(out)
}

/// Opacity (accumulated alpha, one float per pixel) as a grey RGB image,
/// clamped to `[0, 1]`: black is empty space, white fully opaque.
pub fn opacity_image(opacity: &[f32]) -> Vec<f32> {
    opacity
        .iter()
        .flat_map(|&a| {
            let g = if a.is_nan() { 0.0 } else { a.clamp(0.0, 1.0) };
            [g; 3]
        })
        .collect()
}
