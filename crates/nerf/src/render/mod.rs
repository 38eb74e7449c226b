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

use yamata_compute::{Buffer, Device, Recording, Result, Specialization};
use yamata_kernels::volume_render::{Backward, Forward, RayRange, ResultGrad, SampleGrad};
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

pub use yamata_kernels::volume_render::{RayResult, RenderParams, Sample};

/// Transmittance below which a ray stops in training and rendering
/// (instant-ngp: 1e-4; the samples behind it change the color by less).
pub const DEFAULT_MIN_TRANSMITTANCE: f32 = 1e-4;

/// The compositing kernels, built once for a device.
pub struct Compositor {
    forward: TypedKernel<Forward<'static>>,
    backward: TypedKernel<Backward<'static>>,
}

impl Compositor {
    pub fn new(device: &dyn Device) -> Result<Self> {
        let spec = Specialization::new();
        Ok(Self { forward: Forward::kernel(device, &spec)?, backward: Backward::kernel(device, &spec)? })
    }
}

/// A batch of rays as packed samples. Untyped buffers, as the field and
/// the trainer hold them; the kernels read them as the elements named here.
pub struct PackedRays<'a> {
    /// A [`Sample`] per sample, each ray's samples contiguous.
    pub samples: &'a Buffer,
    /// `[first sample, sample count]` (a [`RayRange`]: u32 x 2) per ray.
    pub ranges: &'a Buffer,
    /// rgb (f32 x 3) per ray.
    pub background: &'a Buffer,
    pub n_rays: u32,
    /// Early termination threshold on transmittance (0 disables it).
    pub min_transmittance: f32,
}

impl<'a> PackedRays<'a> {
    fn params(&self) -> RenderParams {
        RenderParams { n_rays: self.n_rays, min_transmittance: self.min_transmittance }
    }

    fn samples(&self) -> &'a ArrayView<Sample> {
        ArrayView::assume(self.samples)
    }

    fn ranges(&self) -> &'a ArrayView<RayRange> {
        ArrayView::assume(self.ranges)
    }
}

/// What the backward reads and writes besides the rays.
pub struct CompositeGrads<'a> {
    /// `[dL/dr, dL/dg, dL/db, dL/dopacity]` (a [`ResultGrad`]: f32 x 4) per ray.
    pub d_results: &'a Buffer,
    /// Written: `[dL/dsigma, dL/dr, dL/dg, dL/db]` (a [`SampleGrad`]: f32 x 4) per sample.
    pub d_samples: &'a Buffer,
    /// Written: rgb (f32 x 3) per ray.
    pub d_background: &'a Buffer,
}

/// Record the forward: `results` gets a [`RayResult`] per ray (one
/// invocation per ray).
pub fn composite<'a>(
    rec: &mut Recording<'a>,
    device: &dyn Device,
    kernels: &'a Compositor,
    rays: &PackedRays<'a>,
    results: &'a Buffer,
) {
    let bindings = Forward {
        fw_samples: rays.samples(),
        fw_rays: rays.ranges(),
        fw_background: ArrayView::<f32>::assume(rays.background),
        fw_results: ArrayView::<RayResult>::assume(results),
    };
    kernels.forward.dispatch_items(rec, device, &bindings, &rays.params(), u64::from(rays.n_rays));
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
    let bindings = Backward {
        bw_samples: rays.samples(),
        bw_rays: rays.ranges(),
        bw_results: ArrayView::<RayResult>::assume(results),
        bw_grad_results: ArrayView::<ResultGrad>::assume(grads.d_results),
        bw_grad_samples: ArrayView::<SampleGrad>::assume(grads.d_samples),
        bw_grad_background: ArrayView::<f32>::assume(grads.d_background),
    };
    kernels.backward.dispatch_items(rec, device, &bindings, &rays.params(), u64::from(rays.n_rays));
}
