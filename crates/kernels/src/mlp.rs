//! `kernels/mlp.wgsl`: the fully fused MLP (tiny-cuda-nn's FullyFusedMLP),
//! forward and backward, their naive one-sample-per-invocation baselines
//! with the same contract, the blocked forward and backward for SIMD CPU
//! drivers, the wide forward (PoCL), the split shape's weight-gradient
//! pass, and the reduction of per-workgroup gradient slices.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// 16 bytes.
    #[derive(Eq)]
    pub struct MlpParams {
        pub n_rows: u32,
        /// Forward: write the training record.
        pub store_activations: u32,
        /// Backward: write dL/dx.
        pub want_d_input: u32,
        /// Backward: gradient slices (>= 1); `reduce_slices`: slices summed.
        pub n_slices: u32,
    }

    /// A tile's 16 rows of one column: an element of the wide kernels'
    /// view of the training record (tiles of 16 samples, column-major).
    pub struct Rows16 {
        pub r0: f32,
        pub r1: f32,
        pub r2: f32,
        pub r3: f32,
        pub r4: f32,
        pub r5: f32,
        pub r6: f32,
        pub r7: f32,
        pub r8: f32,
        pub r9: f32,
        pub r10: f32,
        pub r11: f32,
        pub r12: f32,
        pub r13: f32,
        pub r14: f32,
        pub r15: f32,
    }

    /// Four consecutive columns of one row (WGSL `vec4<f32>`): an element
    /// of the split shape's activation and delta records.
    pub struct ColumnQuad {
        pub c0: f32,
        pub c1: f32,
        pub c2: f32,
        pub c3: f32,
    }
}

kernel_family! {
    family: MLP;

    /// `fw_output = act(W_H relu(... relu(W_0 fw_input)))`, and the training
    /// record (hidden activations, output pre-activations) when asked. The
    /// weights are 32-bit words: the f32s' bits, or f16 pairs with
    /// HALF_WEIGHTS = 1 (`bw_weights` alike).
    /// `forward_blocked`: the same on WIDTH / 4 invocations of four outputs
    /// each (the shape for SIMD CPU drivers). The record is tiles of 16
    /// samples, column-major (see `kernels/mlp.wgsl`).
    Forward = "forward", ForwardNaive = "forward_naive", ForwardBlocked = "forward_blocked"; params MlpParams; {
        fw_input: read f32,
        fw_weights: read u32,
        fw_output: read_write f32,
        fw_record: read_write f32,
    }

    /// `forward_blocked`'s work on tiles of 16 scalar rows (the shape LLVM
    /// vectorises 8 or 16 wide on PoCL), the record seen as its tiles'
    /// columns.
    ForwardWide = "forward_wide"; params MlpParams; {
        fw_input: read f32,
        fw_weights: read u32,
        fw_output: read_write f32,
        fw_record_rows: read_write Rows16,
    }

    /// Weight gradients added into slice `workgroup % n_slices` of
    /// `bw_d_weights` (`array<atomic<f32>>`), and dL/dx when asked; with
    /// STORE_DELTAS = 1 no weight gradient, the deltas and activations
    /// into `bw_deltas` and `bw_acts` instead (for
    /// `weight_grad`). `backward_blocked`: the same
    /// on WIDTH / 4 invocations of four inputs each (the shape for SIMD CPU
    /// drivers).
    Backward = "backward", BackwardBlocked = "backward_blocked"; params MlpParams; {
        bw_input: read f32,
        bw_weights: read u32,
        bw_record: read f32,
        bw_d_output: read f32,
        bw_d_weights: read_write f32,
        bw_d_input: read_write f32,
        bw_deltas: read_write ColumnQuad,
        bw_acts: read_write ColumnQuad,
    }

    /// The baseline backward: `backward`'s contract without the split shape.
    BackwardNaive = "backward_naive"; params MlpParams; {
        bw_input: read f32,
        bw_weights: read u32,
        bw_record: read f32,
        bw_d_output: read f32,
        bw_d_weights: read_write f32,
        bw_d_input: read_write f32,
    }

    /// backward_blocked's work on tiles of 16 scalar rows (the shape LLVM
    /// vectorises 8 or 16 wide on PoCL), the record seen as its tiles'
    /// columns; no split shape.
    BackwardWide = "backward_wide"; params MlpParams; {
        bw_input: read f32,
        bw_weights: read u32,
        bw_record_rows: read Rows16,
        bw_d_output: read f32,
        bw_d_weights: read_write f32,
        bw_d_input: read_write f32,
    }

    /// The split shape's weight gradients: slice `workgroup_id.y` of
    /// `wg_slices` holds every weight's sum over that slice of rows, from
    /// the backward's activation and delta records.
    WeightGrad = "weight_grad"; params MlpParams; {
        wg_acts: read ColumnQuad,
        wg_deltas: read ColumnQuad,
        wg_slices: read_write f32,
    }

    /// `rd_d_weights[p] += sum_i rd_slices[i N_PARAMS + p]`.
    ReduceSlices = "reduce_slices"; params MlpParams; {
        rd_slices: read f32,
        rd_d_weights: read_write f32,
    }
}
