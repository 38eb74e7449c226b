//! The PSNR-vs-seconds curve's test pixels: what each point of a run's
//! curve renders, so that the curve estimates the figure the run ends with.
//!
//! The final evaluation ([`super::evaluate_with`]) pools the squared error
//! (unclamped) of every pixel of the first `eval_views` test views. A curve
//! point renders from those same views and pools the same error:
//! - every pixel of them, when they have no more than `curve_rays` pixels:
//!   the last point is then the final PSNR itself (the bench's two 100x100
//!   views);
//! - else `curve_rays` random pixels of them, one fixed draw for the whole
//!   run, each ray through its pixel's center as the evaluation shoots it.
//!
//! Before, a point was 1024 (bench) or 2048 (CLI) random pixels of the
//! whole test split, each ray through a random point of its pixel (the
//! training rays' jitter) and compared with the pixel's colour. On the
//! bench scene that curve ended 4.3 dB under the final PSNR of its two
//! views (25.5 against 29.8 on opencl, bench of 2026-12-24). Jitter makes a
//! ray see another point than the one its target is the colour of: an error
//! no field can train away. And few pixels scatter: the per-pixel errors
//! are heavy-tailed (edges), so a pooled MSE of few of them is noisy, and a
//! fixed draw keeps its luck for the whole run. Resampling the whole-view
//! errors of a 60 s demo run (20 views of 200x200, 27.58 dB pooled), the
//! 10th to 90th percentiles of the estimate were 26.3 to 29.5 dB at 2048
//! pixel centers, 26.9 to 28.4 at 8192 and 27.1 to 28.0 at 32768; that
//! run's 2048-center curve ended at 29.6.

use yamata_compute::Device;

use crate::dataset::{Dataset, Image};
use crate::eval;
use crate::field::{Field, Rendered};
use crate::march::{RaySource, Views};

use super::{Result, RunError};

/// The curve's fixed draw of test pixels: one seed for every run.
const CURVE_SEED: u32 = 0x00c0_ffee;

/// The views a curve point renders from, and how.
pub struct CurvePixels {
    /// The split's first `n_views` views, uploaded.
    views: Views,
    n_views: usize,
    /// `None`: every pixel of every view; `Some(n)`: n random pixel centers.
    sample: Option<u32>,
    /// Pixels of the views.
    pixels: u64,
}

impl CurvePixels {
    /// The curve of a run evaluated on the first `eval_views` views of
    /// `test` (all of them when `None`), with at most `curve_rays` rays per
    /// point.
    pub fn new(device: &dyn Device, test: &Dataset, eval_views: Option<usize>, curve_rays: u32) -> Result<Self> {
        let n_views = eval_views.unwrap_or(test.images.len()).min(test.images.len());
        let evaluated = &test.images[..n_views];
        if evaluated.is_empty() {
            return Err(RunError::Invalid("the evaluation split has no images".into()));
        }
        if evaluated.iter().all(|im| (0..im.pixel_count()).all(|p| !im.kept(p))) {
            return Err(RunError::Invalid(format!(
                "the masks of the first {n_views} evaluation view(s) exclude every pixel: no pixel to score the PSNR on (evaluate more views with --eval-views)"
            )));
        }
        let pixels: u64 = evaluated.iter().map(|im| im.pixel_count() as u64).sum();
        let sample = (pixels > u64::from(curve_rays)).then_some(curve_rays.max(1));
        // Only a part of the split: upload a copy of that part alone.
        let views = if n_views < test.images.len() {
            Views::upload(device, &test.first_views(n_views))?
        } else {
            Views::upload(device, test)?
        };
        Ok(Self { views, n_views, sample, pixels })
    }

    /// Whether a point measures what the final evaluation does (every
    /// pixel of the evaluated views): the last point is then the final
    /// evaluation's PSNR and need not be rendered twice.
    pub fn is_final_measure(&self) -> bool {
        self.sample.is_none()
    }

    /// The rays a point renders.
    pub fn rays(&self) -> u64 {
        self.sample.map_or(self.pixels, u64::from)
    }

    /// What a point renders, for the log and the run's record (a resumed
    /// run whose curve was measured otherwise says so).
    pub fn describe(&self) -> String {
        let views = self.n_views;
        match self.sample {
            None => format!("every pixel of the first {views} test view(s)"),
            Some(n) => format!("{n} fixed random pixel centers of the first {views} test view(s)"),
        }
    }

    /// The field's PSNR on these pixels of `test` (the split given to
    /// [`Self::new`]): the pooled squared error, as the final evaluation's.
    pub fn psnr(&self, field: &Field, test: &Dataset, background: [f32; 3]) -> Result<f64> {
        let (mut se, mut count) = (0.0f64, 0usize);
        match self.sample {
            Some(n) => {
                let r = field.render(&self.views, RaySource::RandomCenters { seed: CURVE_SEED }, background, n, true)?;
                se += eval::mse(&r.rgb, &r.target)? * r.rgb.len() as f64;
                count += r.rgb.len();
            }
            None => {
                for (i, image) in test.images[..self.n_views].iter().enumerate() {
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
