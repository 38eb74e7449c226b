//! `kernels/primitives.wgsl`: element-wise fill and axpy over f32 arrays,
//! and the packing of an f32 array into IEEE binary16 pairs (grid-stride:
//! any number of workgroups covers any `n`).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    pub struct FillParams {
        pub n: u32,
        pub value: f32,
    }

    pub struct AxpyParams {
        pub n: u32,
        pub a: f32,
    }

    #[derive(Eq)]
    pub struct PackHalfParams {
        /// f32 values in `pack_src` (`pack_dst` holds `ceil(n / 2)` u32).
        pub n: u32,
        pub pad: u32,
    }
}

kernel_family! {
    family: PRIMITIVES;

    /// `fill_out[i] = value` for i < n.
    Fill = "fill"; params FillParams; {
        fill_out: read_write f32,
    }

    /// `axpy_y[i] = a * axpy_x[i] + axpy_y[i]` for i < n (BLAS saxpy).
    Axpy = "axpy"; params AxpyParams; {
        axpy_x: read f32,
        axpy_y: read_write f32,
    }

    /// `pack_dst[i]` = binary16 bits of `pack_src[2i]` (low half) and
    /// `pack_src[2i + 1]` (high half, 0 past `n`): round to a neighbouring
    /// half; NaN stays NaN, a magnitude >= 65520 becomes infinity.
    PackHalf = "pack_half"; params PackHalfParams; {
        pack_src: read f32,
        pack_dst: read_write u32,
    }
}
