//! Host-side evaluation and output: image metrics, PNG/GIF writing and the
//! PSNR-over-time plot.
//!
//! Images here are packed `f32` RGB, row-major, top row first, 3 floats per
//! pixel, nominally in `[0, 1]`, with the width and height passed alongside.
//!
//! * [`metrics`]: [`mse`], [`psnr`], [`psnr_from_mse`], [`ssim`] (Wang et al.
//!   2004, the skimage / nerfstudio convention).
//! * [`images`]: 8-bit conversion, atomic PNG writing, prediction | ground
//!   truth strips, depth (turbo colormap) and opacity visualisations.
//! * [`plot`]: the [`CurvePoint`] training curve, [`crossing_seconds`] and an
//!   SVG plot of test PSNR against training seconds.
//! * [`gif`]: an animated, forever-looping GIF of rendered frames.
//!
//! Every file is written atomically ([`crate::io::write_atomic`]), so a
//! reader (or a crash) never sees half a file.
//!
//! Errors: [`MetricsError`] for in-memory images of the wrong shape (the
//! metrics and the image helpers), [`OutputError`] for anything that writes a
//! file; both one line, the latter naming the file.

pub mod gif;
pub mod images;
pub mod metrics;
pub mod plot;
#[cfg(test)]
mod tests;

pub use self::gif::save_gif;
pub use images::{
    depth_image, opacity_image, save_png, side_by_side, to_rgb8, turbo, GAP_GREY, GAP_PX,
};
pub use metrics::{masked_squared_error, mse, psnr, psnr_from_mse, ssim};
pub use plot::{crossing_seconds, plot_psnr_curve, CurvePoint};

use std::path::{Path, PathBuf};

/// In-memory images that cannot be measured or combined as asked. One line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("image length mismatch: {a} floats vs {b} floats")]
    LengthMismatch { a: usize, b: usize },
    #[error("image has {len} floats, expected {expected} for {width}x{height} RGB")]
    Shape {
        len: usize,
        width: usize,
        height: usize,
        expected: usize,
    },
    #[error("image is empty (or its length {len} is not a multiple of 3 RGB floats)")]
    NotRgb { len: usize },
    #[error("depth range [{near}, {far}] is not finite with near < far")]
    DepthRange { near: f32, far: f32 },
}

/// A file that could not be written. One line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error(transparent)]
    Io(#[from] crate::io::WriteError),
    #[error("{}: cannot encode: {msg}", path.display())]
    Encode { path: PathBuf, msg: String },
    #[error("{}: bad input `{field}`: {msg}", path.display())]
    Input {
        path: PathBuf,
        field: String,
        msg: String,
    },
}

/// Checks that `rgb` holds `width x height` RGB pixels, for the file writers.
pub(crate) fn check_rgb(
    path: &Path,
    field: &str,
    width: u32,
    height: u32,
    rgb: &[f32],
) -> Result<(), OutputError> {
    let bad = |msg: String| OutputError::Input {
        path: path.to_path_buf(),
        field: field.to_string(),
        msg,
    };
    if width == 0 || height == 0 {
        return Err(bad(format!("size {width}x{height} is empty")));
    }
    let expected = (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| bad(format!("size {width}x{height} overflows")))?;
    if rgb.len() != expected {
        return Err(bad(format!(
            "{} floats, expected {expected} for {width}x{height} RGB",
            rgb.len()
        )));
    }
    Ok(())
}
