//! `kernels/volume_render.wgsl`: compositing along rays, forward and backward.

use bytemuck::{Pod, Zeroable};
use yamata_kernelgen::families::VOLUME_RENDER;

use crate::{Buffer, Device, Kernel, Recording, Result};

/// One sample along a ray (the WGSL `Sample`, 24 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Sample {
    pub sigma: f32,
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub delta: f32,
    pub t: f32,
}

/// The forward's output per ray (the WGSL `RayResult`, 32 bytes). `r,g,b`
/// include the background term `transmittance * background`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RayResult {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub opacity: f32,
    pub depth: f32,
    pub transmittance: f32,
    pub samples_used: u32,
    pub pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct RenderParams {
    pub n_rays: u32,
    /// Early termination threshold on transmittance (0 disables it).
    pub min_transmittance: f32,
}

/// Transmittance below which a ray stops in training (instant-ngp, DESIGN.md section 5).
pub const DEFAULT_MIN_TRANSMITTANCE: f32 = 1e-4;

pub struct VolumeRender {
    forward: Kernel,
    backward: Kernel,
}

/// Buffers of a batch of rays.
pub struct RayBatch<'a> {
    /// `Sample` per sample, rays' samples contiguous.
    pub samples: &'a Buffer,
    /// `[first sample, sample count]` (u32 x 2) per ray.
    pub rays: &'a Buffer,
    /// rgb (f32 x 3) per ray.
    pub background: &'a Buffer,
    pub n_rays: u32,
    pub min_transmittance: f32,
}

impl VolumeRender {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self {
            forward: super::kernel(device, &VOLUME_RENDER, "forward")?,
            backward: super::kernel(device, &VOLUME_RENDER, "backward")?,
        })
    }

    fn params(batch: &RayBatch) -> RenderParams {
        RenderParams { n_rays: batch.n_rays, min_transmittance: batch.min_transmittance }
    }

    /// Record the forward: `results` gets a `RayResult` per ray.
    pub fn forward<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, batch: &RayBatch<'a>, results: &'a Buffer) {
        rec.dispatch_items(
            device,
            &self.forward,
            &[batch.samples, batch.rays, batch.background, results],
            &Self::params(batch),
            u64::from(batch.n_rays),
        );
    }

    /// Record the backward: from the forward's `results` and
    /// `grad_results` (`[dL/dr, dL/dg, dL/db, dL/dopacity]` per ray), write
    /// `grad_samples` (`[dL/dsigma, dL/dr, dL/dg, dL/db]` per sample) and
    /// `grad_background` (rgb per ray).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        batch: &RayBatch<'a>,
        results: &'a Buffer,
        grad_results: &'a Buffer,
        grad_samples: &'a Buffer,
        grad_background: &'a Buffer,
    ) {
        rec.dispatch_items(
            device,
            &self.backward,
            &[batch.samples, batch.rays, results, grad_results, grad_samples, grad_background],
            &Self::params(batch),
            u64::from(batch.n_rays),
        );
    }
}
