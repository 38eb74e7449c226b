//! `kernels/loss.wgsl`: L2 and Huber losses over N rows x C channels, the
//! gradient w.r.t. the prediction, and the loss reduced on the device.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// 32 bytes.
    pub struct LossParams {
        pub n_rows: u32,
        pub channels: u32,
        /// Floats between rows of the prediction (>= channels).
        pub pred_stride: u32,
        /// Floats between rows of the gradient (>= channels).
        pub grad_stride: u32,
        /// 0: L2, 1: Huber.
        pub kind: u32,
        /// 0: every row weighs 1, else `loss_weight[r]`.
        pub weighted: u32,
        /// The Huber threshold (> 0; unused by L2).
        pub delta: f32,
        pub pad: u32,
    }
}

kernel_family! {
    family: LOSS;

    /// `loss_grad[r grad_stride + c] = dL/dpred` and `loss_out[0] += L`
    /// (`array<atomic<f32>>`, zeroed first). The prediction and gradient
    /// rows may be wider than C: the compositor's `RayResult` rows and its
    /// `ResultGrad` rows are read and written as f32
    /// ([`ArrayView::reinterpret`](crate::ArrayView::reinterpret)).
    Loss = "loss"; params LossParams; {
        loss_pred: read f32,
        loss_target: read f32,
        loss_weight: read f32,
        loss_grad: read_write f32,
        loss_out: read_write f32,
    }
}
