//! The PSNR-vs-seconds curve's test pixels: what each point of a run's
//! curve renders, so that the curve estimates the figure the run ends with.
//!
//! The final evaluation ([`super::evaluate_with`]) pools the squared error
//! of every pixel of the first `eval_views` test views. A curve point
//! renders from those same views:
//! - every pixel of them, when they have no more than `curve_rays` pixels:
//!   the last point is then the final PSNR itself (the bench's 2 views of
//!   100x100);
//! - else `curve_rays` random pixels of them, one fixed draw for the whole
//!   run, each ray through its pixel's center as the evaluation shoots it.
//!
//! Why centers: a ray through a random point of its pixel, compared with
//! the pixel's colour, carries the pixel's own variation as an error no
//! field can train away. On the bench's 100x100 scene the jittered curve
//! stalled near 25 dB while the whole views scored 29.8 (the 12-24 bench).
//! Why so many pixels: the per-pixel errors are heavy-tailed (edges), so a
//! pooled MSE of few pixels scatters. Resampling the whole-view errors of a
//! 60 s demo run (20 views of 200x200, 27.58 dB pooled), the 10th to 90th
//! percentiles of the estimate were 26.3 to 29.5 dB at 2048 pixels, 26.9 to
//! 28.4 at 8192 and 27.1 to 28.0 at 32768; a fixed draw keeps its luck for
//! the whole run (that run's 2048-pixel curve ended at 29.6).

use yamata_compute::Device;

use crate::dataset::{Dataset, Image};
use crate::eval;
use crate::field::{Field, Rendered};
use crate::march::{RaySource, Views};

use super::{Result, RunError};

/// The curve's fixed draw of test pixels: one seed for every run.
const CURVE_SEED: u32 = 0x00c0_ffee;

/// The views a curve point renders from, and how.
pub(crate) struct CurvePixels {
    /// The evaluated views (the split's first `eval_views`), for their masks.
    split: Dataset,
    views: Views,
    /// `None`: every pixel of every view; `Some(n)`: n random pixel centers.
    sample: Option<u32>,
}

impl CurvePixels {
    /// The curve of a run evaluated on the first `eval_views` views of
    /// `test` (all of them when `None`), with at most `curve_rays` rays per
    /// point.
    pub(crate) fn new(device: &dyn Device, test: &Dataset, eval_views: Option<usize>, curve_rays: u32) -> Result<Self> {
        let n = eval_views.unwrap_or(test.images.len()).min(test.images.len());
        if n == 0 {
            return Err(RunError::Invalid("the evaluation split has no images".into()));
        }
        let mut split = test.clone();
        split.images.truncate(n);
        split.cameras.truncate(n);
        let pixels: u64 = split.images.iter().map(|im| im.pixel_count() as u64).sum();
        let sample = (pixels > u64::from(curve_rays)).then_some(curve_rays.max(1));
        let views = Views::upload(device, &split)?;
        Ok(Self { split, views, sample })
    }

    /// One line for the log: what a point renders.
    pub(crate) fn describe(&self) -> String {
        let views = self.split.images.len();
        match self.sample {
            None => format!("every pixel of the {views} evaluated view(s)"),
            Some(n) => format!("{n} random pixel centers of the {views} evaluated view(s)"),
        }
    }

    /// The field's PSNR on these pixels (pooled squared error, as the final
    /// evaluation's).
    pub(crate) fn psnr(&self, field: &Field, background: [f32; 3]) -> Result<f64> {
        let (mut se, mut count) = (0.0f64, 0usize);
        match self.sample {
            Some(n) => {
                let r = field.render(&self.views, RaySource::RandomCenters { seed: CURVE_SEED }, background, n, true)?;
                se += eval::mse(&r.rgb, &r.target)? * r.rgb.len() as f64;
                count += r.rgb.len();
            }
            None => {
                for (i, image) in self.split.images.iter().enumerate() {
                    let r = field.render_image(&self.views, i as u32, background, true)?;
                    let (view_se, view_count) = view_squared_error(image, &r)?;
                    se += view_se;
                    count += view_count;
                }
            }
        }
        Ok(eval::psnr_from_mse(se / count.max(1) as f64))
    }
}

/// A whole rendered view's share of a pooled MSE: its squared error summed
/// over its floats, and how many; only the kept pixels of a masked view.
pub(crate) fn view_squared_error(image: &Image, r: &Rendered) -> Result<(f64, usize)> {
    Ok(match &image.mask {
        Some(m) => eval::masked_squared_error(&r.rgb, &r.target, &m.keep)?,
        None => (eval::mse(&r.rgb, &r.target)? * r.rgb.len() as f64, r.rgb.len()),
    })
}
