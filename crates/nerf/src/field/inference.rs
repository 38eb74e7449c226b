//! Inference: rays through a trained field, in chunks that fit the
//! per-batch buffers. Same march as training (without jitter), network
//! inference, compositing with early termination at T < 1e-4 on a fixed
//! background.

use yamata_compute::Recording;

use super::Field;
use crate::march::{RayBackground, RaySource, Views};
use crate::render::{composite, RayResult, DEFAULT_MIN_TRANSMITTANCE};
use crate::train::Result;
use crate::model::network::NetworkBatch;

/// A rendered set of rays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rendered {
    /// rgb per ray (background included).
    pub rgb: Vec<f32>,
    pub depth: Vec<f32>,
    pub opacity: Vec<f32>,
    /// The ground truth composited on the same background (zeros where
    /// the views have no pixels, e.g. a camera path).
    pub target: Vec<f32>,
    /// Samples that went through the network.
    pub samples: u64,
    /// Each ray's origin and unit direction (world space, or NDC for NDC
    /// runs), only from [`Field::render_with_rays`]: `depth` is measured
    /// along them.
    pub origins: Vec<[f32; 3]>,
    pub directions: Vec<[f32; 3]>,
}

impl Rendered {
    pub fn rays(&self) -> usize {
        self.depth.len()
    }
    pub fn samples_per_ray(&self) -> f64 {
        self.samples as f64 / self.rays().max(1) as f64
    }
}

impl Field {
    /// Render rays `0..n` of `source` on `background`. `early_stop`:
    /// composite only until T < 1e-4.
    pub fn render(
        &self,
        views: &Views,
        source: RaySource,
        background: [f32; 3],
        n: u32,
        early_stop: bool,
    ) -> Result<Rendered> {
        self.render_rays(views, source, background, n, early_stop, false)
    }

    /// As [`Field::render`], also reading back every ray's origin and
    /// direction (48 bytes a ray more per chunk).
    pub fn render_with_rays(&self, views: &Views, source: RaySource, background: [f32; 3], n: u32, early_stop: bool) -> Result<Rendered> {
        self.render_rays(views, source, background, n, early_stop, true)
    }

    fn render_rays(
        &self,
        views: &Views,
        source: RaySource,
        background: [f32; 3],
        n: u32,
        early_stop: bool,
        keep_rays: bool,
    ) -> Result<Rendered> {
        let dev = self.device.as_ref();
        let mut out = Rendered::default();
        let (mut first, mut chunk) = (0u32, self.max_rays());
        while first < n {
            let rays = chunk.min(n - first);
            let mut rec = Recording::new();
            self.generator.record(
                &mut rec,
                dev,
                views,
                source,
                RayBackground::Fixed(background),
                self.ndc,
                first,
                rays,
                self.batch.ray_buffers(),
            );
            let min_t = if early_stop { DEFAULT_MIN_TRANSMITTANCE } else { 0.0 };
            let (marched, mut rec, reuse) = self.march_batch(rec, rays, None, early_stop.then_some(min_t))?;
            if marched.wanted > marched.samples && rays > 1 {
                // Too many samples for the buffers: fewer rays per chunk.
                chunk = rays / 2;
                continue;
            }
            let n_samples = marched.samples;
            self.network.record_inference(
                &mut rec,
                dev,
                NetworkBatch {
                    positions: self.marcher.positions.buffer(),
                    directions: self.marcher.directions.buffer(),
                    n: n_samples,
                    sigma: self.batch.sigma.buffer(),
                    rgb: self.batch.rgb.buffer(),
                    reuse,
                },
            )?;
            self.marcher.record_pack(&mut rec, dev, self.batch.sigma.buffer(), self.batch.rgb.buffer(), n_samples);
            let batch = self.packed_rays(rays, min_t);
            composite(&mut rec, dev, &self.compositor, &batch, self.batch.results.buffer());
            rec.submit(dev, Default::default())?;

            let mut results = vec![RayResult::default(); rays as usize];
            dev.read(self.batch.results.buffer(), 0, bytemuck::cast_slice_mut(&mut results))?;
            let mut target = vec![0f32; 3 * rays as usize];
            dev.read(self.batch.targets.buffer(), 0, bytemuck::cast_slice_mut(&mut target))?;
            for r in &results {
                out.rgb.extend([r.r, r.g, r.b]);
                out.depth.push(r.depth);
                out.opacity.push(r.opacity);
            }
            out.target.extend(target);
            if keep_rays {
                let mut rays_read = vec![crate::march::Ray::default(); rays as usize];
                dev.read(self.batch.rays.buffer(), 0, bytemuck::cast_slice_mut(&mut rays_read))?;
                for r in &rays_read {
                    out.origins.push([r.origin[0], r.origin[1], r.origin[2]]);
                    out.directions.push([r.direction[0], r.direction[1], r.direction[2]]);
                }
            }
            out.samples += u64::from(n_samples);
            first += rays;
        }
        Ok(out)
    }

    /// One whole image of `views` (row-major, top row first).
    pub fn render_image(&self, views: &Views, image: u32, background: [f32; 3], early_stop: bool) -> Result<Rendered> {
        self.render(views, RaySource::Image { image }, background, views.pixels_per_image(), early_stop)
    }
}
