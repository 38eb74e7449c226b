//! The error model behind every bound in the suite. Bounds are derived from
//! the operations a kernel performs in f32, never tuned until green.
//!
//! Notation: u = 2^-24, the unit roundoff of f32 (half an ulp at 1.0).
//! Standard first-order results (Higham, *Accuracy and Stability of
//! Numerical Algorithms*, ch. 3-4):
//! - one rounded operation: |fl(a op b) - a op b| <= u |a op b|;
//! - a sum evaluated as a tree of depth k: |error| <= k u sum|x_i|;
//! - a product of k rounded factors: relative error <= k u.
//!
//! Transcendentals: OpenCL C guarantees exp to 3 ulp; Vulkan's SPIR-V
//! precision table allows 3 + 2|x| ulp. We use the Vulkan bound everywhere,
//! i.e. 2 (3 + 2|x|) u, and cap |x| at 20 in it: beyond that exp(-x) < 3e-9,
//! whose absolute contribution is below every bound here.

/// f32 unit roundoff.
pub const U: f64 = 1.0 / 16_777_216.0;

/// Integer arithmetic and plain copies are exact.
pub const EXACT: f64 = 0.0;

/// `y = a x + y`, fused or not: two roundings at most.
pub fn axpy(ax: f64, result: f64) -> f64 {
    U * (ax.abs() + result.abs())
}

/// A sum of `n` values reduced by `groups` workgroups of `workgroup`
/// invocations: each invocation adds ceil(n / (groups * workgroup)) values in
/// sequence, the workgroup tree adds log2(workgroup) levels, and the float
/// atomics add the `groups` partial sums in some order, so the depth is
/// k = ceil(n / (G W)) + log2 W + G and |error| <= k u sum|x|.
pub fn sum(n: u64, groups: u32, workgroup: u32, sum_abs: f64) -> f64 {
    let per_thread = n.div_ceil(u64::from(groups) * u64::from(workgroup)) as f64;
    let tree = f64::from(workgroup.max(1)).log2().ceil();
    let k = per_thread + tree + f64::from(groups);
    k * U * sum_abs
}

/// Results below f32's smallest normal number may be flushed to zero
/// (GPUs commonly flush denormals): every bound on a quantity of natural size
/// `scale` includes `UNDERFLOW * scale`. It is 1.2e-38, so it never hides a
/// real error.
pub const UNDERFLOW: f64 = f32::MIN_POSITIVE as f64;

/// Optical depth as the model sees it: capped at 20 (see the module docs);
/// a non-finite one (NaN input) counts as the cap.
fn capped(x: f64) -> f64 {
    if x.is_finite() { x.clamp(0.0, 20.0) } else { 20.0 }
}

/// Relative error of the transmittance after samples with optical depths
/// `x_j = sigma_j delta_j`: per sample, x is rounded (perturbing exp(-x) by
/// x u), exp adds 2(3 + 2x) u and the product one more u:
/// (7 + 5 min(x, 20)) u per sample.
pub fn transmittance_rel(xs: impl IntoIterator<Item = f64>) -> f64 {
    xs.into_iter().map(|x| (7.0 + 5.0 * capped(x)) * U).sum()
}

/// Relative error of alpha = 1 - exp(-x) as the kernel computes it: the
/// Taylor branch (x < 0.5) is a 10-term Horner evaluation, about 2 u per
/// term; above it exp's error is amplified by exp(-x) / (1 - exp(-x)) <= 1.55.
pub fn alpha_rel(x: f64) -> f64 {
    if x < 0.5 {
        20.0 * U
    } else {
        (1.55 * 2.0 * (3.0 + 2.0 * capped(x)) + 2.0) * U
    }
}

/// The largest alpha error over samples.
pub fn max_alpha_rel(xs: impl IntoIterator<Item = f64>) -> f64 {
    xs.into_iter().map(alpha_rel).fold(0.0, f64::max)
}

/// Absolute error of a composited quantity (a color channel or depth)
/// `sum_i w_i v_i + T_final bg` over `n` samples with |v| <= `scale`
/// (and |bg| <= `scale`): each weight w_i = T_i alpha_i carries the
/// transmittance's and alpha's relative errors and one rounding, and the
/// running sum adds n more roundings; the sum of weights is at most 1.
pub fn composite(n: usize, t_rel: f64, alpha_rel: f64, scale: f64) -> f64 {
    (t_rel + alpha_rel + (n as f64 + 2.0) * U + UNDERFLOW) * scale + UNDERFLOW
}

/// dL/dc_i = w_i g: the weight's error plus one rounding.
pub fn grad_color(weight: f64, t_rel: f64, alpha_rel: f64, g: f64) -> f64 {
    (t_rel + alpha_rel + 2.0 * U) * (weight * g).abs() + UNDERFLOW * g.abs()
}

/// dL/dsigma_i = delta_i ((T_{i+1} c_i - S_i) . g + T_final g_o), with the
/// suffix S_i = C - accumulated_i: both C and the running sum carry the
/// composite error `composite_err`, the product T_{i+1} c_i the
/// transmittance error (|c| <= `scale`); three more roundings for the dot
/// product and delta.
#[allow(clippy::too_many_arguments)]
pub fn grad_sigma(
    delta: f64,
    composite_err: f64,
    t_rel: f64,
    scale: f64,
    g_abs_sum: f64,
    t_final: f64,
    g_o: f64,
) -> f64 {
    let natural = delta.abs() * (2.0 * scale * g_abs_sum + g_o.abs());
    delta.abs() * ((2.0 * composite_err + (t_rel + 4.0 * U) * scale) * g_abs_sum + (t_rel + 2.0 * U) * (t_final * g_o).abs())
        + UNDERFLOW * natural
}

/// Central differences in f64 with step h: truncation h^2/6 |f'''| and
/// rounding ~ eps64 |L| / h. With h = 1e-6 max(1, |v|) both are below 1e-9
/// for the smooth, O(1) losses used here; we allow 1e-7 absolute plus 1e-6
/// relative, which still catches any wrong term (those are O(1) relative).
pub fn finite_difference(analytic: f64) -> f64 {
    1e-7 + 1e-6 * analytic.abs()
}

// ---------------------------------------------------------------------------
// MLP (kernels/mlp.wgsl): bounds for the fully fused and the naive kernels.
//
// Everything the MLP computes is a chain of dot products. A dot product of
// length k evaluated in f32 in any order, with or without fused
// multiply-adds, has |error| <= gamma_k sum_i |w_i x_i|, where
// gamma_k = k u / (1 - k u) (Higham eq. 3.5; an fma rounds once where a
// multiply and an add round twice, so the bound holds for both). Products
// that fall below f32's normal range may be flushed to zero: k UNDERFLOW
// more. An error e_a already in the input propagates through |W|, and
// |a_hat| <= |a| + e_a bounds the computed input, so per output j
//   e_z[j] <= sum_k |w_jk| ((1 + gamma_k) e_a[k] + gamma_k |a_k|) + k UNDERFLOW.
// ReLU is 1-Lipschitz (|relu(p) - relu(q)| <= |p - q|), so a hidden layer's
// activation error is its pre-activation error. The input and the weights
// are exact (f32 given to both sides). The output activation adds its own
// evaluation error (exp: 3 + 2|x| ulp, module docs) and transmits e_z by its
// largest slope over [z - e_z, z + e_z].
//
// With the f16 weights (weight_precision: f16) the kernels multiply by
// w~ = w + d, |d| <= e_w = HALF_ULP |w| + HALF_SUB (the storage's rounding,
// either direction; |w| < 65504), against the oracle's exact w:
//   |fl(sum w~ a^) - sum w a| <= gamma_k sum |w~| |a^| + sum |w~ a^ - w a|
//   <= sum (|w| + e_w) ((1 + gamma_k) e_a + gamma_k |a|) + sum e_w |a|,
// the f32 bound on |w| + e_w plus the storage's own term (the same for
// W^T d in the backward).
//
// The backward is compared with the oracle evaluated on the device's own
// training record (so both use the same ReLU masks and the same z): its
// error is that of the backward's own f32 operations. The output gradient
// d = dL/dy act'(z) carries act's evaluation error; each layer back is a
// dot product of length out_l over W^T, masked exactly by [a > 0]; a weight
// gradient is a sum over the batch of rounded products d_s[j] a_s[k] whose
// summation depth is mlp_weight_grad_depth.

/// gamma_k = k u / (1 - k u).
pub fn gamma(k: usize) -> f64 {
    let ku = k as f64 * U;
    ku / (1.0 - ku)
}

/// Relative error of f32 exp(x): 3 + 2|x| ulp (Vulkan's table; OpenCL's is
/// tighter), an ulp being 2u.
pub fn exp_rel(x: f64) -> f64 {
    2.0 * (3.0 + 2.0 * x.abs()) * U
}

/// The error of a weight as the kernels read it: none from the f32
/// storage, the rounding of the f16 one (`half`; see the section's docs).
pub fn mlp_weight_storage(abs_w: f64, half: bool) -> f64 {
    if half {
        HALF_ULP * abs_w + HALF_SUB
    } else {
        0.0
    }
}

/// One term of a layer's dot product: weight |w| (stored as `half` says)
/// times an input |a| with error bound e, in a product of length k (gamma g).
fn mlp_term(w: f64, half: bool, g: f64, a: f64, e: f64) -> f64 {
    let e_w = mlp_weight_storage(w, half);
    (w + e_w) * ((1.0 + g) * e + g * a) + e_w * a
}

/// One forward layer `z = W a` (`W` row-major `n_out x n_in`, as |W|, read
/// from the f16 storage when `half`): the error bound of each z_j, from |a|
/// and the input's error bound `e_a`.
pub fn mlp_layer(abs_w: &[f64], half: bool, n_out: usize, n_in: usize, abs_a: &[f64], e_a: &[f64]) -> Vec<f64> {
    let g = gamma(n_in);
    (0..n_out)
        .map(|j| {
            let row = &abs_w[j * n_in..(j + 1) * n_in];
            let s: f64 = row.iter().zip(abs_a.iter().zip(e_a)).map(|(&w, (&a, &e))| mlp_term(w, half, g, a, e)).sum();
            s + n_in as f64 * UNDERFLOW
        })
        .collect()
}

/// One backward layer `p = W^T d` (before the exact ReLU mask): the error
/// bound of each p_k from |d| and d's error bound `e_d` (dot products of
/// length n_out).
pub fn mlp_layer_transposed(abs_w: &[f64], half: bool, n_out: usize, n_in: usize, abs_d: &[f64], e_d: &[f64]) -> Vec<f64> {
    let g = gamma(n_out);
    (0..n_in)
        .map(|k| {
            let s: f64 = (0..n_out).map(|j| mlp_term(abs_w[j * n_in + k], half, g, abs_d[j], e_d[j])).sum();
            s + n_out as f64 * UNDERFLOW
        })
        .collect()
}

/// Output activation id (0 none, 1 sigmoid, 2 exp) forward: the error bound
/// of y = act(z) given z's bound e_z.
/// - sigmoid 1 / (1 + t), t = exp(-z): t's relative error moves y by at most
///   y (1 - y) exp_rel, the add and the divide by 2u y; e_z is transmitted by
///   the largest slope sigma'(max(|z| - e_z, 0)) <= 1/4;
/// - exp: exp(z) (exp(e_z) - 1) for e_z, exp(z + e_z) exp_rel(|z| + e_z) for
///   the evaluation.
pub fn mlp_output(activation: u32, z: f64, e_z: f64) -> f64 {
    match activation {
        1 => {
            let s = 1.0 / (1.0 + (-z).exp());
            let zm = (z.abs() - e_z).max(0.0);
            let slope = 1.0 / (1.0 + (-zm).exp()) / (1.0 + zm.exp());
            slope * e_z + s * (1.0 - s) * exp_rel(z.abs() + e_z) + 2.0 * U * s + UNDERFLOW
        }
        2 => z.exp() * e_z.exp_m1() + (z + e_z).exp() * exp_rel(z.abs() + e_z) + UNDERFLOW,
        _ => e_z,
    }
}

/// The output gradient d = dL/dy act'(z) (z as stored, exact input): its
/// error bound. none: a multiply by 1, exact. sigmoid: sigmoid(z)
/// sigmoid(-z), each factor within exp_rel + 2u relative, their product and
/// the multiply by dL/dy one u each. exp: exp(clamp(z, +-15)) within exp_rel
/// of the clamped z, one u for the multiply. Underflow to zero of act'
/// (< UNDERFLOW) costs UNDERFLOW |dL/dy|, of the product UNDERFLOW.
pub fn mlp_output_gradient(activation: u32, z: f64, d: f64, dy: f64) -> f64 {
    let rel = match activation {
        1 => 2.0 * (exp_rel(z) + 2.0 * U) + 2.0 * U,
        2 => exp_rel(z.clamp(-15.0, 15.0)) + U,
        _ => return 0.0,
    };
    rel * d.abs() + UNDERFLOW * (dy.abs() + 1.0)
}

/// Summation depth of a weight gradient over `n_rows` samples: the tiled
/// backward sums each tile's `tile_rows` rows in registers, the tiles of a
/// slice arrive one atomic add at a time (at most n_rows of them: the naive
/// kernel adds each sample), and the second pass adds `n_slices` slices to
/// the (zeroed) gradient: depth <= n_rows + tile_rows + n_slices + 1.
pub fn mlp_weight_grad_depth(n_rows: usize, tile_rows: usize, n_slices: usize) -> usize {
    n_rows + tile_rows + n_slices + 1
}

/// A weight gradient sum_s d_s a_s from (|d_s|, e_d_s, |a_s|) per sample,
/// with the products' rounding and the summation of `depth`:
/// sum_s |a_s| ((1 + gamma) e_d_s + gamma |d_s|) + depth UNDERFLOW, gamma = gamma_{depth + 1}.
pub fn mlp_weight_grad(terms: impl IntoIterator<Item = (f64, f64, f64)>, depth: usize) -> f64 {
    let g = gamma(depth + 1);
    terms.into_iter().map(|(d, e, a)| a * ((1.0 + g) * e + g * d)).sum::<f64>() + depth as f64 * UNDERFLOW
}

// ---------------------------------------------------------------------------
// Hash grid (kernels/hash_grid.wgsl): the multiresolution hash encoding.
//
// Per point, level and axis the kernel computes p = clamp(x) scale + 0.5 in
// f32 (a product and a sum, fused or not), floor(p) and frac = p - floor(p).
// Given the f32 p, floor, frac and 1 - frac are exact (p >= 0.5; frac is a
// multiple of ulp(p) and 1 - frac of ulp(1/2)). So the only position error
// is p's own: |p_f32 - p| <= u |clamp(x) scale| + u |p| <= u (2 scale + 1)
// =: slack. A point within slack of a cell boundary may be placed in the
// neighbouring cell; both are correct to O(slack), because every vertex's
// trilinear weight prod_d max(0, 1 - |p_d - v_d|) is continuous and
// 1-Lipschitz per axis (each factor <= 1):
// - forward: sum over the (at most 8) vertices of a cell of |d w_v / d p_d|
//   is 2 per axis, so the encoding moves by <= 3 axes x 2 x slack x vmax
//   (vmax = the largest |table value| of the level);
// - backward: each vertex's weight moves by <= 3 slack; the oracle lists
//   every vertex of every cell within slack of the point
//   (`reference::hash_grid::scatter_magnitude`), so a contribution the
//   device makes from the neighbouring cell is accounted for.
// Rounding, given the cell: a weight w = (wx wy) wz is 2 roundings from
// exact factors, w g or w t one more; the forward sums 8 products (7 more
// roundings); the backward's gradient float is a sum of K contributions in
// whatever order the atomics (and the workgroup merge, which only adds
// partial sums of the same terms) take: depth <= K - 1. Both errors are
// |error| <= gamma_k sum |terms| with k = 10 (forward), K + 2 (backward),
// where the sum of |terms| includes what the position slack can add.
// Products below the normal range may flush to zero: UNDERFLOW per
// operation.

/// How far the kernel's f32 `p = clamp(x) scale + 0.5` can be from the exact one.
pub fn hash_position_slack(scale: f32) -> f64 {
    U * (2.0 * f64::from(scale).abs() + 1.0)
}

/// One encoding float: `magnitude` = `sum_v w_v |t_v|` (the oracle's), the
/// level's `slack` and largest |table value| `vmax`.
pub fn hash_encode(magnitude: f64, slack: f64, vmax: f64) -> f64 {
    let position = 6.0 * slack * vmax;
    gamma(10) * (magnitude + position) + position + 16.0 * UNDERFLOW
}

/// One gradient float: `terms` possible contributions, `abs_sum` = `sum |w g|`
/// over the oracle's, `position` = `sum 3 slack |g|` over the possible ones.
/// A float no contribution can reach must stay exactly as it was.
pub fn hash_scatter(terms: u32, abs_sum: f64, position: f64) -> f64 {
    if terms == 0 {
        return EXACT;
    }
    let k = terms as usize;
    gamma(k + 2) * (abs_sum + position) + position + 2.0 * k as f64 * UNDERFLOW
}

// f16 storage (kernels/primitives.wgsl `pack_half`, kernels/hash_grid.wgsl
// `forward_half`). A stored half h(t) is within one f16 ulp of t, whichever
// neighbour the device rounds to: |h - t| <= H |t| with H = 2^-10, or
// <= 2^-24 (HALF_SUB) below the normal range 2^-14
// (`yamata_reference::primitives::half_storage_bound`). The encoding from
// such a table is sum_v w'_v h_v with the device's weights w'; against the
// exact sum_v w_v t_v its error is
//   sum_v (w'_v - w_v) h_v + sum_v w_v (h_v - t_v) + (rounding),
// the first and last forward's model on values |h| <= (1 + H) |t|, the
// middle term the storage's, <= H (magnitude + 6 slack vmax) + HALF_SUB
// (the weights sum to 1; the device's cell may be the neighbour one, whose
// weights differ from the oracle's by at most 6 slack in all).

/// f16's relative rounding bound (one ulp: 2^-10) and subnormal spacing
/// (the absolute bound below 2^-14), the reference's.
pub use yamata_reference::primitives::{HALF_SUBNORMAL_SPACING as HALF_SUB, HALF_ULP};

/// A stored half against the f32 value it stores.
pub fn half_storage(v: f32) -> f64 {
    yamata_reference::primitives::half_storage_bound(v)
}

/// One encoding float read from an f16 table (arguments as [`hash_encode`]'s,
/// from the f32 table).
pub fn hash_encode_half(magnitude: f64, slack: f64, vmax: f64) -> f64 {
    let grown = 1.0 + HALF_ULP;
    hash_encode(magnitude * grown, slack, vmax * grown) + HALF_ULP * (magnitude + 6.0 * slack * vmax) + HALF_SUB
}

// ---------------------------------------------------------------------------
// Spherical harmonics, losses and Adam (kernels/spherical_harmonics.wgsl,
// kernels/loss.wgsl, kernels/adam.wgsl).
//
// Division and square root are not correctly rounded on every API: Vulkan's
// SPIR-V precision table gives x / y 2.5 ulp and sqrt "inherited from
// 1 / inversesqrt" (2 ulp, then a 2.5 ulp division: 4.5 ulp); OpenCL C
// gives 2.5 and 3 ulp. With an ulp being 2u: DIV = 5u, SQRT = 9u.

/// Relative error of an f32 division (2.5 ulp).
pub const DIV: f64 = 5.0 * U;
/// Relative error of an f32 square root (4.5 ulp).
pub const SQRT: f64 = 9.0 * U;

/// One SH value: the kernel evaluates a fixed polynomial expression of
/// exact f32 inputs with f32-rounded constants. For an expression tree of
/// +, -, * in which every term of the expanded polynomial carries at most k
/// factors (1 + delta) (a product's terms carry both operands' factors plus
/// its own, a sum's the larger operand's plus its own; constants one), the
/// computed value is the exact tree with every term so perturbed, so
/// |error| <= gamma_k * (the tree on |leaves|, subtractions as additions)
/// (Higham, ch. 3); an fma rounds once where a multiply and an add round
/// twice, so it stays inside. Subnormal results or inputs flushed to zero
/// add UNDERFLOW each, amplified by what multiplies them downstream
/// (`flush_sensitivity`). The oracle tracks all three for the kernel's own
/// expression structure.
pub fn sh_value(t: &yamata_reference::spherical_harmonics::Tracked) -> f64 {
    gamma(t.roundings as usize) * t.magnitude + t.flush_sensitivity * UNDERFLOW
}

/// What a loss element's bounds need (from the oracle's `loss::Element`).
#[derive(Clone, Copy, Debug)]
pub struct LossElement {
    pub residual: f64,
    pub loss: f64,
    pub slope: f64,
    pub weight: f64,
}

/// `None` for L2, `Some(delta)` for Huber.
pub type HuberDelta = Option<f64>;

/// |slope(d_hat) - slope(d)| for the rounded residual d_hat = fl(p - t)
/// (|d_hat - d| <= u |d|) and the slope's own evaluation:
/// - L2: 2 d_hat is exact, so 2 u |d|;
/// - Huber: slope = clamp(d / delta, -1, 1) is 1/delta-Lipschitz and
///   constant beyond the kink, so the rounding moves it by at most
///   u min(|d| / delta, 1 + 2u) (this covers a branch decided the other way
///   within u of |d| = delta, the slope being continuous there); the
///   quadratic branch's division adds DIV |slope|, the linear one is exact.
fn loss_slope_err(delta: HuberDelta, e: &LossElement) -> f64 {
    match delta {
        None => 2.0 * U * e.residual.abs(),
        Some(delta) => U * (e.residual.abs() / delta).min(1.0 + 2.0 * U) + DIV * e.slope.abs().max(1.0),
    }
}

/// dL/dpred = fl(fl(w norm) slope_hat): norm = fl(1 / fl(N C)) (f32(N C)
/// exact below 2^24: one division, DIV), two more roundings, the slope's
/// error; the product may be flushed (UNDERFLOW), as may a subnormal
/// residual (UNDERFLOW times the slope's Lipschitz constant).
pub fn loss_grad(delta: HuberDelta, norm: f64, e: &LossElement) -> f64 {
    let scale = e.weight.abs() * norm;
    let lipschitz = delta.map_or(2.0, |d| 1.0 / d);
    scale * (e.slope.abs() * (DIV + 2.0 * U) + loss_slope_err(delta, e)) + UNDERFLOW * (1.0 + lipschitz * scale)
}

/// The error of one summed term fl(w l_hat(d_hat)): the residual's rounding
/// moves l by |slope| u |d| (first order; l is C1 with slope `slope`), the
/// evaluation of l adds E u l (L2: d d, E = 1; Huber: the quadratic
/// (0.5 / delta) d d is a division and two products, E = 7, the linear
/// |d| - 0.5 delta one rounding; 7 for either, a branch may flip), the
/// weight product one more u |w l|; a flushed subnormal UNDERFLOW.
fn loss_term_err(delta: HuberDelta, e: &LossElement) -> f64 {
    let eval = if delta.is_some() { 7.0 } else { 1.0 };
    e.weight.abs() * (e.slope.abs() * U * e.residual.abs() + eval * U * e.loss.abs()) + U * (e.weight * e.loss).abs() + UNDERFLOW
}

/// The reduced loss L = norm sum_e w l: every term's error (above); the sum
/// as in [`sum`] (per-invocation chains, the workgroup tree, one float atomic
/// per group: depth k = ceil(n / (G W)) + log2 W + G); each group's partial
/// is multiplied by norm (DIV + u) before its atomic add.
pub fn loss_value(delta: HuberDelta, norm: f64, elements: &[LossElement], groups: u32, workgroup: u32) -> f64 {
    let terms_abs: f64 = elements.iter().map(|e| (e.weight * e.loss).abs()).sum();
    let terms_err: f64 = elements.iter().map(|e| loss_term_err(delta, e)).sum();
    norm * (terms_err + (DIV + U) * terms_abs) + sum(elements.len() as u64, groups, workgroup, norm * terms_abs) + UNDERFLOW
}

/// The oracle's central difference of the f64 loss against the exact
/// derivative, for one element with step h: the loss is piecewise
/// quadratic, so the quotient has no truncation error unless [d - h, d + h]
/// straddles |d| = delta, where the slope's 1/delta-Lipschitz continuity
/// bounds it by h / delta (times w norm); f64 rounding of the two loss
/// evaluations (compensated sum: 2 eps |L|, each term ~4 eps) divided by
/// 2h; and the rounding of p +- h, which perturbs the step by eps |p|
/// (relative eps |p| / h of the slope).
pub fn loss_finite_difference(delta: HuberDelta, h: f64, pred: f64, e: &LossElement, norm: f64, loss: f64, terms_abs_norm: f64) -> f64 {
    let eps = f64::EPSILON;
    let kink = match delta {
        Some(delta) if (e.residual.abs() - delta).abs() <= h => h / delta * e.weight.abs() * norm,
        _ => 0.0,
    };
    let exact = (e.weight * norm * e.slope).abs();
    (2.0 * eps * loss.abs() + 4.0 * eps * terms_abs_norm) / h + 2.0 * eps * pred.abs() / h * exact + kink
}

/// Bounds on one Adam step computed in f32 from the same f32 state as the
/// oracle (first order, u = 2^-24), in the kernel's order of operations:
/// - g = grad + wd p: u |wd p| + u |g| (only with weight decay);
/// - m' = beta1 m + (1 - beta1) g: e_g scaled by 1 - beta1, two products and
///   a sum; 1 - beta1 is exact for beta1 in [1/2, 1] (Sterbenz) and one more
///   u otherwise, so 3u on each term plus u |m'|;
/// - r' = b sqrt(X q^2 + Y), q = min / max in [0, 1]: q carries DIV, q^2
///   2 DIV + u, the product X q^2 u (2u if X = 1 - beta2 is inexact) and the
///   sum of two positive terms u, so the inner sum 2 DIV + 4u; the root
///   halves that and adds SQRT, the final product u: DIV + 3u + SQRT = 17u;
///   g's error moves r' by at most sqrt(1 - beta2) e_g (|dr'/dg| =
///   (1 - beta2) |g| / r'); a flushed subnormal q or q^2 moves the inner sum
///   by UNDERFLOW, so r' by b UNDERFLOW / (2 sqrt(min inner)), min inner >=
///   min(beta2, 1 - beta2);
/// - D = r' + eps: e_r + u D; R = m' / D: e_m / D + |R| e_D / D + DIV |R|;
/// - p' = p - lr_t R: lr_t e_R + u |lr_t R| + u |p'|.
///
/// Returns (param, m, r) bounds.
pub fn adam_step(u: &yamata_reference::adam::Update, beta1: f64, beta2: f64) -> (f64, f64, f64) {
    if u.skipped {
        return (EXACT, EXACT, EXACT);
    }
    let e_g = if u.decay != 0.0 { U * u.decay + U * u.g.abs() } else { 0.0 };
    let e_m = (1.0 - beta1) * e_g + 3.0 * U * (u.m_terms[0] + u.m_terms[1]) + U * u.m.abs() + UNDERFLOW;
    let big = u.g.abs().max(u.r.abs());
    let min_inner = beta2.min(1.0 - beta2).max(U);
    // inner: q^2 (2 DIV + u), the product (u; one more if 1 - beta2 is
    // inexact), the sum (u); the root halves it and adds SQRT; times b: u.
    let inner_rel = 2.0 * DIV + 4.0 * U;
    let rel_r = inner_rel / 2.0 + SQRT + U;
    let e_r = rel_r * u.r.abs() + (1.0 - beta2).sqrt() * e_g + big * UNDERFLOW / (2.0 * min_inner.sqrt()) + UNDERFLOW;
    let e_d = e_r + U * u.denominator.abs();
    let d = u.denominator.abs();
    let e_ratio = e_m / d + u.ratio.abs() * e_d / d + DIV * u.ratio.abs();
    let e_p = u.lr_t.abs() * e_ratio + U * (u.lr_t * u.ratio).abs() + U * u.param.abs() + UNDERFLOW;
    (e_p, e_m, e_r)
}

// ---------------------------------------------------------------------------
// Rays, marching and the occupancy grid (kernels/ray_march.wgsl,
// kernels/occupancy.wgsl).
//
// Ray generation is a fixed expression (pixel -> normalised coordinates ->
// 10 undistortion iterations -> rotation -> normalize -> optional NDC map)
// with cancellations (px - cx, d - t(u), the NDC differences), so a bound
// made of "k ulps of the result" would be wrong near them. Instead the case
// evaluates the kernel's own expression in f64 with a running first-order
// error bound ([`Running`], Higham 2002 section 3.3): every value carries
// |fl(v) - v| <= e, inputs exactly (e = 0), and each operation adds the
// propagated errors of its operands (first-order Taylor terms) plus its own
// rounding: u |result| for + - * (correctly rounded everywhere), DIV for
// /, SQRT for sqrt. An fma rounds once where a product and a sum round
// twice, so a fused evaluation stays inside. The undistortion's 10
// iterations need no separate contraction argument: the running bound
// propagates each iterate's error through the next iteration's operations,
// which is exactly e_{k+1} <= |dg/du| e_k + (rounding of g).

/// A value of an f32 expression evaluated exactly (f64, whose own rounding
/// is 2^-29 of f32's and ignored), and a bound on the f32 evaluation's
/// error: |f32 result - value| <= err.
#[derive(Clone, Copy, Debug)]
pub struct Running {
    pub value: f64,
    pub err: f64,
}

impl Running {
    /// An exact f32 input.
    pub fn exact(v: f32) -> Self {
        Self { value: f64::from(v), err: 0.0 }
    }
    /// An input already carrying an error bound.
    pub fn with_err(value: f64, err: f64) -> Self {
        Self { value, err }
    }
    pub fn add(self, o: Self) -> Self {
        let v = self.value + o.value;
        Self { value: v, err: self.err + o.err + U * v.abs() + UNDERFLOW }
    }
    pub fn sub(self, o: Self) -> Self {
        self.add(o.neg())
    }
    /// Negation is exact.
    pub fn neg(self) -> Self {
        Self { value: -self.value, err: self.err }
    }
    pub fn mul(self, o: Self) -> Self {
        let v = self.value * o.value;
        // (a + ea)(b + eb) - ab = a eb + b ea + ea eb.
        let e = self.value.abs() * o.err + o.value.abs() * self.err + self.err * o.err;
        Self { value: v, err: e + U * v.abs() + UNDERFLOW }
    }
    /// a / b, |b| > err_b: the first-order quotient error plus DIV.
    pub fn div(self, o: Self) -> Self {
        let v = self.value / o.value;
        let b = o.value.abs() - o.err; // the smallest |b| the f32 side can hold
        let e = (self.err + v.abs() * o.err) / b.max(f64::MIN_POSITIVE);
        Self { value: v, err: e + DIV * v.abs() + UNDERFLOW }
    }
    /// sqrt(a), a > err_a: |d sqrt| = e / (2 sqrt(a - e)), plus SQRT.
    pub fn sqrt(self) -> Self {
        let v = self.value.sqrt();
        let lo = (self.value - self.err).max(0.0).sqrt();
        Self { value: v, err: self.err / (v + lo).max(f64::MIN_POSITIVE) + SQRT * v + UNDERFLOW }
    }
}

/// `normalize(v)` as v / sqrt(dot(v, v)) (or v * inverseSqrt(dot(v, v)):
/// inverseSqrt's 2 ulp plus a product is inside SQRT + DIV).
pub fn normalize(v: [Running; 3]) -> [Running; 3] {
    let len = v[0].mul(v[0]).add(v[1].mul(v[1])).add(v[2].mul(v[2])).sqrt();
    v.map(|c| c.div(len))
}

/// The marcher's t after `steps` loop iterations, relative to t:
/// - t0 = max(slab, near), slab = (b - o) (1 / d): DIV + 2u (max exact);
/// - the jittered start t0 + j dt(t0), dt(t0) = clamp(t0 c): 3u more;
/// - each iteration t + dt or t + max(dt, ceil(exit / dt) dt): with the
///   integer ceil decided the same way (a flipped ceil is a flipped decision,
///   counted with the flipped rays), dt carries t's relative error plus u
///   (dt = t c; the clamped dt is an exact constant), N dt one more u and
///   the sum one more: e' <= (t'/t) e + 3u t' since N dt = t' - t and
///   t' >= t, i.e. the relative error grows by at most 3u per iteration.
pub fn march_t_rel(steps: usize) -> f64 {
    DIV + 5.0 * U + 3.0 * U * steps as f64
}

/// Loop iterations of one ray bounded by what it emitted and what it
/// skipped: every iteration either emits a sample or leaves a cell, and a
/// straight line crosses at most 3 res + 3 cells of a res^3 grid.
pub fn march_steps(samples: usize, grid_res: u32) -> usize {
    samples + 3 * grid_res as usize + 3
}
