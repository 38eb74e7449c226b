//! The host side of `volume_render.wgsl`'s buffers: `#[repr(C)]` structs with
//! exactly the WGSL layouts (every field 4 bytes, no padding), so a slice of
//! them is the buffer's bytes (`bytemuck::cast_slice`).

// `Sample`, `RayResult` and `RenderParams` are the device API's own host
// types (`yamata_compute::ops::volume_render`), re-exported so the oracle
// takes exactly what a caller uploads: one type per WGSL struct in the tree.
pub use yamata_compute::ops::volume_render::{RayResult, RenderParams, Sample};

/// Which samples belong to a ray (WGSL `vec2<u32>` in `fw_rays`/`bw_rays`, 8 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RayRange {
    /// Index of the ray's first sample.
    pub first: u32,
    /// Number of samples.
    pub count: u32,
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
