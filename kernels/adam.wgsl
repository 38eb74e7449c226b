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
// Grid: one element per invocation (update_half: one pair), workgroups
// numbered x + y * groups.x (a 2-D grid past 65535 workgroups), invocation
// k of the grid on element first + k (update_half: pair first / 2 + k).
// No grid-stride loop: CPU drivers (PoCL) vectorise a workgroup across its
// invocations only when the body has no loop of unknown trip count, and
// with the loop PoCL ran this kernel scalar, 2-3x slower.
//
// Two shapes of the same step. `update` guards: spare invocations past n
// return and a skipped element is not written. `update_blocks` is
// straight-line: the host gives it only whole workgroups inside n (and the
// rest, fewer than a grid row, to `update` with `first` past them), so no
// invocation is spare, and a skipped element stores back the bits it read.
// On a CPU driver the guard is the cost: PoCL predicates the whole
// vectorised body on it, every load and store becomes a masked vmaskmovps
// (slow stores on AMD and Intel alike), and `update` ran at ~5 GB/s of the
// machine's ~40 (docs/design.md, "Adam in whole blocks").

override WORKGROUP_SIZE: u32 = 256u;

struct AdamParams {
    n: u32,            // elements in the group
    sparse: u32,       // 1: skip elements whose gradient is exactly 0
    lr_t: f32,         // bias-corrected learning rate (see above)
    beta1: f32,
    beta2: f32,
    epsilon: f32,
    weight_decay: f32, // L2 regularisation strength (0 for the hash table)
    first: u32,        // the dispatch's first element (update_half: even)
}

@group(0) @binding(0) var<storage, read_write> adam_param: array<f32>;
@group(0) @binding(1) var<storage, read_write> adam_grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> adam_m: array<f32>;
@group(0) @binding(3) var<storage, read_write> adam_r: array<f32>;
@group(0) @binding(4) var<uniform> adam_params: AdamParams;

// One element's step (the math above) from its gradient g0, parameter p
// and moments m, r, under the group's parameters c: (m', r', p').
struct Stepped {
    m: f32,
    r: f32,
    p: f32,
}

fn adam_element(c: AdamParams, g0: f32, p: f32, m_old: f32, r: f32) -> Stepped {
    var g = g0;
    if (c.weight_decay != 0.0) {
        g += c.weight_decay * p;
    }
    let m = c.beta1 * m_old + (1.0 - c.beta1) * g;
    let a = abs(g);
    let b = max(r, a);
    var r_new = 0.0;
    if (b > 0.0) {
        let q = min(r, a) / b;
        let q2 = q * q;
        var inner = c.beta2 + (1.0 - c.beta2) * q2;
        if (r < a) {
            inner = c.beta2 * q2 + (1.0 - c.beta2);
        }
        r_new = b * sqrt(inner);
    }
    // max()/min() may drop a NaN operand and comparisons with NaN differ
    // between APIs: `+ 0.0 * g` makes r' NaN for any non-finite g and
    // adds nothing (+-0) otherwise.
    r_new += 0.0 * g;
    return Stepped(m, r_new, p - c.lr_t * (m / (r_new + c.epsilon)));
}

// The invocation's element (update_half: pair) of a group of n, or n when
// the invocation is spare. Workgroups are numbered x + y * groups.x
// (a 2-D grid for more than 65535 workgroups); compared as offsets so that
// no index wraps for n near 2^32.
fn element_of(n: u32, lid: u32, wid: vec3<u32>, groups: vec3<u32>) -> u32 {
    let block = wid.x + wid.y * groups.x;
    if (n == 0u || block > (n - 1u) / WORKGROUP_SIZE || lid >= n - block * WORKGROUP_SIZE) {
        return n;
    }
    return block * WORKGROUP_SIZE + lid;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn update(@builtin(local_invocation_index) lid: u32,
        @builtin(workgroup_id) wid: vec3<u32>,
        @builtin(num_workgroups) groups: vec3<u32>) {
    // One element per invocation; spare invocations return.
    let count = adam_params.n - min(adam_params.first, adam_params.n);
    let k = element_of(count, lid, wid, groups);
    if (k == count) {
        return;
    }
    let i = adam_params.first + k;
    let g0 = adam_grad[i];
    if (g0 == 0.0) {
        if (adam_params.sparse != 0u) {
            return;
        }
    } else {
        adam_grad[i] = 0.0;
    }
    let s = adam_element(adam_params, g0, adam_param[i], adam_m[i], adam_r[i]);
    adam_m[i] = s.m;
    adam_r[i] = s.r;
    adam_param[i] = s.p;
}

// What the straight-line shapes store for one element, as
// (grad, param, m, r): the step, or for an element a sparse group skips
// (zero gradient) the bits it had; a +-0 gradient keeps its bits, any
// other is cleared. So the buffers end as `update` leaves them.
fn adam_stored(c: AdamParams, g0: f32, p: f32, m: f32, r: f32) -> vec4<f32> {
    let skip = g0 == 0.0 && c.sparse != 0u;
    let s = adam_element(c, g0, p, m, r);
    return vec4<f32>(select(0.0, g0, g0 == 0.0), select(s.p, p, skip), select(s.m, m, skip), select(s.r, r, skip));
}

// The straight-line shape: every invocation of the grid has its element
// first + (x + y * groups.x) * WORKGROUP_SIZE + lid below n (the host's
// promise), so nothing is guarded and all four values are stored.
@compute @workgroup_size(WORKGROUP_SIZE)
fn update_blocks(@builtin(local_invocation_index) lid: u32,
                 @builtin(workgroup_id) wid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let i = adam_params.first + (wid.x + wid.y * groups.x) * WORKGROUP_SIZE + lid;
    let e = adam_stored(adam_params, adam_grad[i], adam_param[i], adam_m[i], adam_r[i]);
    adam_grad[i] = e.x;
    adam_param[i] = e.y;
    adam_m[i] = e.z;
    adam_r[i] = e.w;
}

// The quads shape: an invocation per four consecutive elements 4k..4k+3
// (k counted from first / 4; the host passes a multiple of 4 and gives
// the n % 4 elements past the last whole quad to `update`), each buffer
// read and written as one vec4. For llvmpipe (Mesa 22.3), whose JIT
// turns every storage-buffer access whose address varies across
// invocations into a loop over the 8 lanes, one lane at a time, with a
// bounds check per lane: a vec4 access is one such loop for four floats,
// a scalar access one for each (docs/design.md, "What lavapipe's JIT
// does with a memory access"). A quad whose four gradients are all
// exactly 0 in a sparse group returns without a store, as `update` skips
// such elements (the JIT branches over a whole SIMD group whose lanes
// all return); in a stored quad a skipped element stores back its own
// bits (adam_stored), so the buffers end as `update` leaves them.
@group(0) @binding(0) var<storage, read_write> aq_param: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> aq_grad: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> aq_m: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> aq_r: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> aq_params: AdamParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn update_quads(@builtin(local_invocation_index) lid: u32,
                @builtin(workgroup_id) wid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let c = aq_params;
    let quads = (c.n - min(c.first, c.n)) / 4u;
    let k = element_of(quads, lid, wid, groups);
    if (k == quads) {
        return;
    }
    let q = c.first / 4u + k;
    let g = aq_grad[q];
    if (c.sparse != 0u && g.x == 0.0 && g.y == 0.0 && g.z == 0.0 && g.w == 0.0) {
        return;
    }
    let p = aq_param[q];
    let m = aq_m[q];
    let r = aq_r[q];
    let e0 = adam_stored(c, g.x, p.x, m.x, r.x);
    let e1 = adam_stored(c, g.y, p.y, m.y, r.y);
    let e2 = adam_stored(c, g.z, p.z, m.z, r.z);
    let e3 = adam_stored(c, g.w, p.w, m.w, r.w);
    aq_grad[q] = vec4<f32>(e0.x, e1.x, e2.x, e3.x);
    aq_param[q] = vec4<f32>(e0.y, e1.y, e2.y, e3.y);
    aq_m[q] = vec4<f32>(e0.z, e1.z, e2.z, e3.z);
    aq_r[q] = vec4<f32>(e0.w, e1.w, e2.w, e3.w);
}

// The same step keeping a binary16 copy of the parameters in step (the f16
// storage, common/half's layout): one invocation per pair of elements
// (2k, 2k + 1; the second absent past n), each stepped as `update` steps
// it, then word k of the copy rewritten from the updated pair when either
// element changed (an element a sparse group skips keeps its half, which
// the copy already holds). Straight-line: both elements are computed and
// a skipped one stores back what it read (the same bits), so PoCL can
// vectorise across invocations. Saves a separate pack_half pass over the
// whole table after every step.
// #import common/half

@group(0) @binding(0) var<storage, read_write> ah_param: array<f32>;
@group(0) @binding(1) var<storage, read_write> ah_grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> ah_m: array<f32>;
@group(0) @binding(3) var<storage, read_write> ah_r: array<f32>;
@group(0) @binding(4) var<storage, read_write> ah_half: array<u32>;
@group(0) @binding(5) var<uniform> ah_params: AdamParams;

// Element i stepped in place; returns (1 if changed else 0, its parameter).
fn step_half_element(i: u32) -> vec2<f32> {
    let g0 = ah_grad[i];
    let e = adam_stored(ah_params, g0, ah_param[i], ah_m[i], ah_r[i]);
    ah_grad[i] = e.x;
    ah_param[i] = e.y;
    ah_m[i] = e.z;
    ah_r[i] = e.w;
    let skip = g0 == 0.0 && ah_params.sparse != 0u;
    return vec2<f32>(select(1.0, 0.0, skip), e.y);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn update_half(@builtin(local_invocation_index) lid: u32,
               @builtin(workgroup_id) wid: vec3<u32>,
               @builtin(num_workgroups) groups: vec3<u32>) {
    let n = ah_params.n;
    let pairs = n / 2u + (n & 1u);
    let count = pairs - min(ah_params.first / 2u, pairs);
    let j = element_of(count, lid, wid, groups);
    if (j == count) {
        return;
    }
    let k = ah_params.first / 2u + j;
    let lo = step_half_element(2u * k);
    var hi = vec2<f32>(0.0, 0.0);
    if (2u * k + 1u < n) {
        hi = step_half_element(2u * k + 1u);
    }
    if (lo.x != 0.0 || hi.x != 0.0) {
        ah_half[k] = half_pair(lo.y, hi.y);
    }
}

// The straight-line shape of update_half (as update_blocks is of update):
// the host gives it whole workgroups of complete pairs only (2k + 1 < n for
// every invocation), so nothing is guarded; the word is stored back
// unchanged when the sparse group skipped both elements.
@compute @workgroup_size(WORKGROUP_SIZE)
fn update_half_blocks(@builtin(local_invocation_index) lid: u32,
                      @builtin(workgroup_id) wid: vec3<u32>,
                      @builtin(num_workgroups) groups: vec3<u32>) {
    let k = ah_params.first / 2u + (wid.x + wid.y * groups.x) * WORKGROUP_SIZE + lid;
    let lo = step_half_element(2u * k);
    let hi = step_half_element(2u * k + 1u);
    ah_half[k] = select(ah_half[k], half_pair(lo.y, hi.y), lo.x != 0.0 || hi.x != 0.0);
}
