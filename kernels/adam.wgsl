// Adam (Kingma & Ba), fused: one pass over a parameter group reads the
// parameter, its gradient and both moments, writes the updated three, and
// clears the gradient for the next step.
//
// Per element i, at step t (t = 1 for the first step), as tiny-cuda-nn's
// adam_step (optimizers/adam.h) computes it:
//   g  = grad_i + wd * p_i                  (L2 regularisation, only when wd != 0)
//   m  = beta1 m + (1 - beta1) g
//   v  = beta2 v + (1 - beta2) g^2
//   p  = p - lr_t m / (sqrt(v) + eps),      lr_t = lr sqrt(1 - beta2^t) / (1 - beta1^t)
// The bias correction is folded into lr_t, which the host computes from
// the step counter (in f64) and passes; eps is added to sqrt(v) itself (not
// to the bias-corrected root), as tiny-cuda-nn does.
//
// The second-moment buffer holds r = sqrt(v), the gradient's running RMS,
// not v: v = g^2 overflows f32 for |g| > 1.8e19 and underflows below
// 1e-19, while r has the gradient's own range. It is updated without
// forming g^2 or r^2:
//   r' = sqrt(beta2 r^2 + (1 - beta2) g^2) = b sqrt(beta2 q^2 + (1 - beta2))   if r < |g|
//                                          = b sqrt(beta2 + (1 - beta2) q^2)   otherwise
// with b = max(r, |g|), q = min(r, |g|) / b in [0, 1] (r' = 0 when b = 0),
// so gradients of 1e-30 or 1e30 give finite moments and a step of about
// lr, as Adam means. Moments start at 0 (r >= 0 always).
//
// Sparse (lazy) mode, for the hash table: where grad_i is exactly 0 the
// element's parameter and moments are left untouched (as instant-ngp and
// tiny-cuda-nn do for non-matrix parameters). In dense mode a zero
// gradient still decays the moments (and applies weight decay).
//
// The gradient buffer: every element with a non-zero gradient is set to
// 0.0 after use; elements already +-0 are not written (so the buffer is all
// zeros for the next step's accumulation without a second pass).
//
// Non-finite gradients propagate: a NaN or infinite gradient (after weight
// decay) makes that element's parameter and r NaN, and m NaN or infinite.
// The moments must be finite with r >= 0 on input (they start at 0).
//
// Grid: one element per invocation, workgroups numbered x + y * groups.x
// (a 2-D grid past 65535 workgroups; the host covers n). No grid-stride
// loop: CPU drivers (PoCL) vectorise a workgroup across its invocations
// only when the body has no loop of unknown trip count, and with the loop
// PoCL ran this kernel scalar, 2-3x slower.

override WORKGROUP_SIZE: u32 = 256u;

struct AdamParams {
    n: u32,            // elements in the group
    sparse: u32,       // 1: skip elements whose gradient is exactly 0
    lr_t: f32,         // bias-corrected learning rate (see above)
    beta1: f32,
    beta2: f32,
    epsilon: f32,
    weight_decay: f32, // L2 regularisation strength (0 for the hash table)
    pad: u32,
}

@group(0) @binding(0) var<storage, read_write> adam_param: array<f32>;
@group(0) @binding(1) var<storage, read_write> adam_grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> adam_m: array<f32>;
@group(0) @binding(3) var<storage, read_write> adam_r: array<f32>;
@group(0) @binding(4) var<uniform> adam_params: AdamParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn update(@builtin(local_invocation_index) lid: u32,
        @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) groups: vec3<u32>) {
    let beta1 = adam_params.beta1;
    let beta2 = adam_params.beta2;
    let wd = adam_params.weight_decay;
    let n = adam_params.n;
    // One element per invocation, workgroups numbered x + y * groups.x
    // (a 2-D grid for more than 65535 workgroups; spare ones return).
    // Compared as offsets so that no index wraps for n near 2^32.
    let block = wid.x + wid.y * groups.x;
    if (n == 0u || block > (n - 1u) / WORKGROUP_SIZE || lid >= n - block * WORKGROUP_SIZE) {
        return;
    }
    let i = block * WORKGROUP_SIZE + lid;
    let g0 = adam_grad[i];
    if (g0 == 0.0) {
        if (adam_params.sparse != 0u) {
            return;
        }
    } else {
        adam_grad[i] = 0.0;
    }
    let p = adam_param[i];
    var g = g0;
    if (wd != 0.0) {
        g += wd * p;
    }
    let m = beta1 * adam_m[i] + (1.0 - beta1) * g;
    let r = adam_r[i];
    let a = abs(g);
    let b = max(r, a);
    var r_new = 0.0;
    if (b > 0.0) {
        let q = min(r, a) / b;
        let q2 = q * q;
        var inner = beta2 + (1.0 - beta2) * q2;
        if (r < a) {
            inner = beta2 * q2 + (1.0 - beta2);
        }
        r_new = b * sqrt(inner);
    }
    // max()/min() may drop a NaN operand and comparisons with NaN differ
    // between APIs: `+ 0.0 * g` makes r' NaN for any non-finite g and
    // adds nothing (+-0) otherwise.
    r_new += 0.0 * g;
    adam_m[i] = m;
    adam_r[i] = r_new;
    adam_param[i] = p - adam_params.lr_t * (m / (r_new + adam_params.epsilon));
}
