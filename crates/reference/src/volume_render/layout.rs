//! The host side of `volume_render.wgsl`'s buffers: `#[repr(C)]` structs with
//! exactly the WGSL layouts (every field 4 bytes, no padding), so a slice of
//! them is the buffer's bytes (`bytemuck::cast_slice`).

// The structs are the kernel's typed module's (`yamata_kernels::volume_render`),
// re-exported so the oracle takes exactly what a caller uploads: one type per
// WGSL struct in the tree.
pub use yamata_kernels::volume_render::{RayRange, RayResult, RenderParams, ResultGrad, Sample, SampleGrad};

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
