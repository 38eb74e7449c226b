//! `kernels/spherical_harmonics.wgsl`: the direction encoding (real
//! spherical harmonics in tiny-cuda-nn's order), forward only.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// 32 bytes; `pad` is the WGSL's `pad0, pad1, pad2`.
    #[derive(Eq)]
    pub struct ShParams {
        /// Samples.
        pub n: u32,
        /// Bands, 1..=4 (degree^2 values per direction).
        pub degree: u32,
        /// Floats between consecutive directions (>= 3).
        pub in_stride: u32,
        /// Floats between consecutive output rows (>= out_offset + degree^2).
        pub out_stride: u32,
        /// First output float of a row.
        pub out_offset: u32,
        pub pad: [u32; 3],
    }
}

kernel_family! {
    family: SPHERICAL_HARMONICS;

    /// `sh_out[s out_stride + out_offset + k] = Y_k(sh_dirs[s in_stride ..][..3])`.
    Encode = "encode"; params ShParams; {
        sh_dirs: read f32,
        sh_out: read_write f32,
    }
}
