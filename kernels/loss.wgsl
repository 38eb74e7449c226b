// Training losses over a batch of N rows x C channels (predicted vs target
// colors), with the gradient w.r.t. the prediction and the loss value
// reduced on the device.
//
// Definition (instant-ngp's convention: the per-ray loss is the mean over
// channels, the batch loss the mean over rays, i.e. the mean over N*C):
//   d_rc = pred_rc - target_rc
//   L    = 1/(N C) sum_r w_r sum_c l(d_rc)
//   dL/dpred_rc = w_r/(N C) l'(d_rc)
// with w_r = weight[r] when `weighted` is set, else 1, and
//   L2 (kind 0):    l(d) = d^2,                                  l'(d) = 2 d
//   Huber (kind 1): l(d) = 0.5 d^2 / delta       for |d| <= delta, l'(d) = d / delta
//                   l(d) = |d| - 0.5 delta       otherwise,        l'(d) = sign(d)
// (instant-ngp's l2_loss and huber_loss, common_device.cuh: no 1/2 on L2;
// the Huber quadratic branch includes |d| == delta, where both branches
// give 0.5 delta and slope 1. instant-ngp's NeRF testbed further divides
// its Huber by 5 so that at delta = 0.1 the quadratic region equals L2;
// that is a constant factor Adam ignores and is not applied here. Its
// gradient also omits the 1/C that its reported loss has; here gradient
// and loss agree.)
//
// Layout: pred[r * pred_stride + c], grad[r * grad_stride + c] (so the
// loss can read a wider row, e.g. the volume renderer's 8-float RayResult,
// and write the renderer's 4-float output gradient directly), target
// packed target[r * C + c], weight[r]. Grad entries at c >= C of a row are
// not written. Without weights (`weighted` = 0) the weight buffer is not
// read: bind any buffer of at least one float.
//
// The loss: each invocation sums w_r l(d) over a grid-strided slice of the
// N*C elements, the workgroup reduces those partial sums in workgroup
// memory (a tree: log2(W) levels), and one invocation per workgroup adds
// the group's sum times 1/(N C) into loss_out[0] with one float atomic
// (as kernels/reduce.wgsl). loss_out[0] must be zeroed before the
// dispatch (the host wrapper records that).
//
// Non-finite input propagates, never passes as finite: a NaN residual
// makes its gradient and the loss NaN; an infinite one gives an infinite
// loss and an infinite (L2) or NaN (Huber) gradient. A loss beyond f32's
// range is +inf (e.g. L2 with |d| > 1.8e19).

override WORKGROUP_SIZE: u32 = 256u;

struct LossParams {
    n_rows: u32,
    channels: u32,
    pred_stride: u32, // floats between rows of pred (>= channels)
    grad_stride: u32, // floats between rows of grad (>= channels)
    kind: u32,        // 0 = L2, 1 = Huber
    weighted: u32,    // 0 = every row weighs 1, else weight[r]
    delta: f32,       // Huber threshold (> 0; unused by L2)
    pad: u32,
}

@group(0) @binding(0) var<storage, read> loss_pred: array<f32>;
@group(0) @binding(1) var<storage, read> loss_target: array<f32>;
@group(0) @binding(2) var<storage, read> loss_weight: array<f32>;
@group(0) @binding(3) var<storage, read_write> loss_grad: array<f32>;
@group(0) @binding(4) var<storage, read_write> loss_out: array<atomic<f32>>;
@group(0) @binding(5) var<uniform> loss_params: LossParams;

var<workgroup> loss_partial: array<f32, WORKGROUP_SIZE>;

// (l(d), l'(d)) for the configured loss.
fn residual_loss(d: f32) -> vec2<f32> {
    if (loss_params.kind == 1u) {
        let delta = loss_params.delta;
        let a = abs(d);
        if (a <= delta) {
            return vec2<f32>((0.5 / delta) * d * d, d / delta);
        }
        // sign(d); the `+ 0.0 * d` keeps a non-finite residual from
        // passing as a finite slope (NaN and +-inf give NaN).
        return vec2<f32>(a - 0.5 * delta, select(-1.0, 1.0, d > 0.0) + 0.0 * d);
    }
    return vec2<f32>(d * d, 2.0 * d);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn loss(@builtin(global_invocation_id) gid: vec3<u32>,
        @builtin(local_invocation_index) lid: u32,
        @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let channels = loss_params.channels;
    let total = loss_params.n_rows * channels;
    // 1/(N C); f32(N C) is exact below 2^24 elements (the host checks).
    // An empty batch adds 0 to the loss.
    let norm = 1.0 / f32(max(total, 1u));
    var acc = 0.0;
    for (var e = gid.x; e < total; e += stride) {
        let row = e / channels;
        let c = e - row * channels;
        let d = loss_pred[row * loss_params.pred_stride + c] - loss_target[e];
        let lg = residual_loss(d);
        var w = 1.0;
        if (loss_params.weighted != 0u) {
            w = loss_weight[row];
        }
        loss_grad[row * loss_params.grad_stride + c] = (w * norm) * lg.y;
        acc += w * lg.x;
    }
    loss_partial[lid] = acc;
    workgroupBarrier();
    // Tree reduction; WORKGROUP_SIZE is a power of two.
    for (var half = WORKGROUP_SIZE / 2u; half > 0u; half /= 2u) {
        if (lid < half) {
            loss_partial[lid] += loss_partial[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        atomicAdd(&loss_out[0], loss_partial[0] * norm);
    }
}
