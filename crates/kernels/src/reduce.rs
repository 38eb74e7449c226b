//! `kernels/reduce.wgsl`: the sum of an f32 array, one float atomic per
//! workgroup into `sum_out[0]` (which must be zeroed first).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    pub struct SumParams {
        pub n: u32,
    }
}

kernel_family! {
    family: REDUCE;

    /// `sum_out[0] += sum(sum_in[..n])`; `sum_out` is `array<atomic<f32>>`.
    Sum = "sum"; params SumParams; {
        sum_in: read f32,
        sum_out: read_write f32,
    }
}
