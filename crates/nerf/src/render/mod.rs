//! Compositing along rays (`kernels/volume_render.wgsl`), forward and
//! backward, as functions over packed samples in the shape of nerfacc's
//! `rendering` / `accumulate_along_rays`: a batch is every ray's samples
//! stored one ray after another plus a `[first, count]` range per ray, and
//! a call records one kernel over all of it.
//!
//! The forward is the quadrature of Max (1995) as NeRF uses it (Mildenhall
//! et al. 2020, eq. 3): with `alpha_i = 1 - exp(-sigma_i delta_i)` and
//! `T_i = prod_{j<i} (1 - alpha_j)`, each ray gets
//! `C = sum_i T_i alpha_i c_i + T_N background`, opacity `sum_i T_i alpha_i`
//! and depth `sum_i T_i alpha_i t_i`. With `min_transmittance > 0` a ray
//! stops once `T` falls below it (instant-ngp's early termination). The
//! backward writes `dL/dsigma` and `dL/dc` per sample and `dL/dbackground`
//! per ray from the forward's results, in one pass back to front.
//!
//! The buffers' element types ([`Sample`], [`RayResult`], [`RenderParams`])
//! are the `#[repr(C)]` twins of the WGSL structs, owned by the kernel's
//! typed module (`yamata_kernels::volume_render`), because the oracle and
//! the cpu device, which sit below this crate, decode the same bytes.

use yamata_compute::{Buffer, Device, Kernel, Recording, Result, Specialization};
use yamata_kernelgen::families::VOLUME_RENDER;

pub use yamata_kernels::volume_render::{RayResult, RenderParams, Sample};

/// Transmittance below which a ray stops in training and rendering
/// (instant-ngp: 1e-4; the samples behind it change the color by less).
pub const DEFAULT_MIN_TRANSMITTANCE: f32 = 1e-4;

/// The compositing kernels, built once for a device.
pub struct Compositor {
    forward: Kernel,
    backward: Kernel,
}

impl Compositor {
    pub fn new(device: &dyn Device) -> Result<Self> {
        let spec = Specialization::new();
        Ok(Self {
            forward: device.kernel(&VOLUME_RENDER, "forward", &spec)?,
            backward: device.kernel(&VOLUME_RENDER, "backward", &spec)?,
        })
    }
}

/// A batch of rays as packed samples.
pub struct PackedRays<'a> {
    /// A [`Sample`] per sample, each ray's samples contiguous.
    pub samples: &'a Buffer,
    /// `[first sample, sample count]` (u32 x 2) per ray.
    pub ranges: &'a Buffer,
    /// rgb (f32 x 3) per ray.
    pub background: &'a Buffer,
    pub n_rays: u32,
    /// Early termination threshold on transmittance (0 disables it).
    pub min_transmittance: f32,
}

impl<'a> PackedRays<'a> {
    /// One invocation per ray.
    fn record(&self, rec: &mut Recording<'a>, device: &dyn Device, kernel: &'a Kernel, buffers: &[&'a Buffer]) {
        let params = RenderParams { n_rays: self.n_rays, min_transmittance: self.min_transmittance };
        rec.dispatch_items(device, kernel, buffers, &params, u64::from(self.n_rays));
    }
}

/// What the backward reads and writes besides the rays.
pub struct CompositeGrads<'a> {
    /// `[dL/dr, dL/dg, dL/db, dL/dopacity]` (f32 x 4) per ray.
    pub d_results: &'a Buffer,
    /// Written: `[dL/dsigma, dL/dr, dL/dg, dL/db]` (f32 x 4) per sample.
    pub d_samples: &'a Buffer,
    /// Written: rgb (f32 x 3) per ray.
    pub d_background: &'a Buffer,
}

/// Record the forward: `results` gets a [`RayResult`] per ray.
pub fn composite<'a>(
    rec: &mut Recording<'a>,
    device: &dyn Device,
    kernels: &'a Compositor,
    rays: &PackedRays<'a>,
    results: &'a Buffer,
) {
    rays.record(rec, device, &kernels.forward, &[rays.samples, rays.ranges, rays.background, results]);
}

/// Record the backward from the forward's `results` (the same rays, the
/// same `min_transmittance`) and the loss gradient per ray.
pub fn composite_backward<'a>(
    rec: &mut Recording<'a>,
    device: &dyn Device,
    kernels: &'a Compositor,
    rays: &PackedRays<'a>,
    results: &'a Buffer,
    grads: &CompositeGrads<'a>,
) {
    let buffers = [rays.samples, rays.ranges, results, grads.d_results, grads.d_samples, grads.d_background];
    rays.record(rec, device, &kernels.backward, &buffers);
}
