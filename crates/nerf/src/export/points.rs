//! The point cloud of a run's views: for every pixel, the expected surface
//! point along its ray, `o + (depth / opacity) d`, where
//! `depth = sum_i T_i alpha_i t_i` and `opacity = sum_i T_i alpha_i` are the
//! compositor's (so depth / opacity is the mean termination distance of the
//! rays that terminate), coloured with the field's own colour there, the
//! background taken out: `c = (rgb - (1 - opacity) bg) / opacity`.

use super::ply::PointCloud;
use crate::dataset::Dataset;
use crate::error::RunError;
use crate::field::Field;
use crate::march::{RaySource, Views};
use crate::run::scaled_camera;
use crate::train::Result;

/// Which pixels become points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointOptions {
    /// Render the views at 1 / downscale of their size (fewer points, faster).
    pub downscale: u32,
    /// Pixels whose rays are less opaque than this hit nothing (background).
    pub min_opacity: f32,
}

impl Default for PointOptions {
    fn default() -> Self {
        Self { downscale: 2, min_opacity: 0.5 }
    }
}

/// Points from every view of `views` and how many pixels gave none.
pub fn surface_points(field: &Field, views: &Dataset, opts: PointOptions, progress: &mut dyn FnMut(usize, usize)) -> Result<(PointCloud, u64)> {
    if field.ndc {
        return Err(RunError::Invalid(
            "export points: this run lives in NDC space (a forward-facing scene); points are only exported from runs in world space".into(),
        ));
    }
    if opts.downscale == 0 {
        return Err(RunError::Invalid("--downscale 0: expected a factor of at least 1".into()));
    }
    if !(opts.min_opacity > 0.0 && opts.min_opacity <= 1.0) {
        return Err(RunError::Invalid(format!("--min-opacity {}: expected a value in (0, 1]", opts.min_opacity)));
    }
    let s = 1.0 / opts.downscale as f32;
    let (w, h) = ((views.width / opts.downscale).max(1), (views.height / opts.downscale).max(1));
    let cameras: Vec<_> = views.cameras.iter().map(|c| scaled_camera(c, s)).collect();
    let device_views = Views::cameras_only(field.device.as_ref(), &cameras, w, h)?;
    // Black behind, so the background term vanishes from the colour.
    let bg = [0.0f32; 3];
    let mut cloud = PointCloud::default();
    let mut empty = 0u64;
    for i in 0..cameras.len() {
        let r = field.render_with_rays(&device_views, RaySource::Image { image: i as u32 }, bg, w * h, true)?;
        for k in 0..r.rays() {
            let a = r.opacity[k];
            // NaN opacity counts as background too.
            let opaque = a >= opts.min_opacity;
            if !opaque || !r.depth[k].is_finite() {
                empty += 1;
                continue;
            }
            let t = r.depth[k] / a;
            let (o, d) = (r.origins[k], r.directions[k]);
            cloud.positions.push([0, 1, 2].map(|c| o[c] + t * d[c]));
            cloud.colors.push([0, 1, 2].map(|c| ((r.rgb[3 * k + c] / a).clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        progress(i + 1, cameras.len());
    }
    Ok((cloud, empty))
}
