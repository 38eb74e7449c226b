//! `kernels/adam.wgsl`: the fused Adam step (Kingma & Ba, as tiny-cuda-nn's
//! adam_step), which also clears the gradient for the next step; with the
//! f16 storage, the same step keeping the parameters' binary16 copy.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// 32 bytes.
    pub struct AdamParams {
        /// Elements in the group.
        pub n: u32,
        /// 1: skip elements whose gradient is exactly 0 (lazy Adam).
        pub sparse: u32,
        /// The bias-corrected learning rate `lr sqrt(1 - beta2^t) / (1 - beta1^t)`.
        pub lr_t: f32,
        pub beta1: f32,
        pub beta2: f32,
        pub epsilon: f32,
        /// L2 regularisation strength.
        pub weight_decay: f32,
        /// The dispatch's first element: invocation k of the grid steps
        /// element `first + k` (`update_half`: pair `first / 2 + k`, so
        /// `first` is even there).
        pub first: u32,
    }

    /// Four consecutive elements of a group's buffer (WGSL `vec4<f32>`):
    /// an element of `update_quads`' views of them.
    pub struct ElementQuad {
        pub e0: f32,
        pub e1: f32,
        pub e2: f32,
        pub e3: f32,
    }
}

kernel_family! {
    family: ADAM;

    /// One step over a parameter group: parameter, gradient (cleared),
    /// first moment and the gradient's running RMS `r = sqrt(v)`.
    Update = "update"; params AdamParams; {
        adam_param: read_write f32,
        adam_grad: read_write f32,
        adam_m: read_write f32,
        adam_r: read_write f32,
    }

    /// The same step, straight-line: every invocation of the grid has an
    /// element below `n` (the caller dispatches whole workgroups inside the
    /// group only), and a skipped element stores back its own bits.
    UpdateBlocks = "update_blocks"; params AdamParams; {
        adam_param: read_write f32,
        adam_grad: read_write f32,
        adam_m: read_write f32,
        adam_r: read_write f32,
    }

    /// The same step, one invocation per four consecutive elements, each
    /// buffer read and written as one `vec4<f32>` (`first` a multiple of 4;
    /// the elements past the last whole quad are left to `update`).
    UpdateQuads = "update_quads"; params AdamParams; {
        aq_param: read_write ElementQuad,
        aq_grad: read_write ElementQuad,
        aq_m: read_write ElementQuad,
        aq_r: read_write ElementQuad,
    }

    /// The same step, one invocation per pair of elements, rewriting word
    /// `k` of the binary16 copy `ah_half` (the f16 storage's layout) from
    /// the updated pair `2k, 2k + 1` when either changed.
    UpdateHalf = "update_half"; params AdamParams; {
        ah_param: read_write f32,
        ah_grad: read_write f32,
        ah_m: read_write f32,
        ah_r: read_write f32,
        ah_half: read_write u32,
    }

    /// `update_half` straight-line, as `update_blocks` is `update`: whole
    /// workgroups of complete pairs (`2k + 1 < n` everywhere) only.
    UpdateHalfBlocks = "update_half_blocks"; params AdamParams; {
        ah_param: read_write f32,
        ah_grad: read_write f32,
        ah_m: read_write f32,
        ah_r: read_write f32,
        ah_half: read_write u32,
    }
}
