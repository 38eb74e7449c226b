//! The buffer layouts of `kernels/volume_render.wgsl` (compositing along
//! rays): `#[repr(C)]` twins of its WGSL structs, shared by the host
//! wrapper (the NeRF crate's `render` module), the oracle and the cpu
//! device, so all of them read and write the same bytes.

use bytemuck::{Pod, Zeroable};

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

/// The kernels' parameter block (the WGSL `RenderParams`, 8 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct RenderParams {
    pub n_rays: u32,
    /// Early termination threshold on transmittance (0 disables it).
    pub min_transmittance: f32,
}
