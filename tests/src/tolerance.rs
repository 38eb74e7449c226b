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
