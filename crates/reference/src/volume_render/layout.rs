//! The host side of `volume_render.wgsl`'s buffers: `#[repr(C)]` structs with
//! exactly the WGSL layouts (every field 4 bytes, no padding), so a slice of
//! them is the buffer's bytes (`bytemuck::cast_slice`).

/// One sample along a ray (WGSL `Sample`, 24 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Sample {
    /// Density, >= 0 in a NeRF (not enforced by the kernel).
    pub sigma: f32,
    pub r: f32,
    pub g: f32,
    pub b: f32,
    /// Length of the segment the sample stands for.
    pub delta: f32,
    /// Distance along the ray (for depth).
    pub t: f32,
}

/// Which samples belong to a ray (WGSL `vec2<u32>` in `fw_rays`/`bw_rays`, 8 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RayRange {
    /// Index of the ray's first sample.
    pub first: u32,
    /// Number of samples.
    pub count: u32,
}

/// What the forward writes per ray (WGSL `RayResult`, 32 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RayResult {
    /// Composited color, background included.
    pub r: f32,
    pub g: f32,
    pub b: f32,
    /// `1 - transmittance`.
    pub opacity: f32,
    /// `sum_i w_i t_i` (not normalised by opacity).
    pub depth: f32,
    /// Transmittance after the last sample used.
    pub transmittance: f32,
    /// Samples marched before early termination (or all of them).
    pub samples_used: u32,
    pub pad: u32,
}

/// Parameter block of `volume_render::forward` and `backward` (WGSL `RenderParams`, 8 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RenderParams {
    pub n_rays: u32,
    /// Early termination threshold; 0 disables it.
    pub min_transmittance: f32,
}

/// The loss gradient w.r.t. one ray's outputs (WGSL `vec4<f32>` in
/// `bw_grad_results`: dL/dC rgb, dL/dopacity; 16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ResultGrad {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub opacity: f32,
}

/// The loss gradient w.r.t. one sample (WGSL `vec4<f32>` in
/// `bw_grad_samples`: dL/dsigma, dL/dc rgb; 16 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SampleGrad {
    pub sigma: f32,
    pub r: f32,
    pub g: f32,
    pub b: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn sizes_match_the_wgsl_strides() {
        assert_eq!(size_of::<Sample>(), 24);
        assert_eq!(size_of::<RayRange>(), 8);
        assert_eq!(size_of::<RayResult>(), 32);
        assert_eq!(size_of::<RenderParams>(), 8);
        assert_eq!(size_of::<ResultGrad>(), 16);
        assert_eq!(size_of::<SampleGrad>(), 16);
    }
}
