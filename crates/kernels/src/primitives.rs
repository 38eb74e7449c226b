//! `kernels/primitives.wgsl`: element-wise fill and axpy over f32 arrays
//! (grid-stride: any number of workgroups covers any `n`).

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
}
