//! Oracle for `kernels/loss.wgsl`: L2 and Huber losses over N rows x C
//! channels with optional per-row weights, their gradient w.r.t. the
//! prediction, and central finite differences of the loss, in f64.
//!
//! ```text
//! d_rc = pred_rc - target_rc
//! L    = 1/(N C) sum_r w_r sum_c l(d_rc),     dL/dpred_rc = w_r/(N C) l'(d_rc)
//! L2:    l(d) = d^2,                           l'(d) = 2 d
//! Huber: l(d) = 0.5 d^2 / delta (|d| <= delta), l'(d) = d / delta
//!        l(d) = |d| - 0.5 delta  (otherwise),   l'(d) = sign(d)
//! ```
//!
//! (instant-ngp's `l2_loss` and `huber_loss`; mean over all N*C elements;
//! see the kernel's header for what instant-ngp scales differently.)
//! A non-finite residual gives a non-finite loss; its Huber slope is NaN
//! (the kernel's `sign(d) + 0 d`), its L2 slope `2 d`.


/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::loss::{LossParams};

/// `LossParams::kind` of the L2 loss.
pub const KIND_L2: u32 = 0;
/// `LossParams::kind` of the Huber loss.
pub const KIND_HUBER: u32 = 1;

/// Which loss, with its parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    L2,
    Huber { delta: f64 },
}

impl Kind {
    /// From the parameter block; `None` for an unknown kind.
    pub fn from_params(p: &LossParams) -> Option<Self> {
        match p.kind {
            KIND_L2 => Some(Kind::L2),
            KIND_HUBER => Some(Kind::Huber { delta: f64::from(p.delta) }),
            _ => None,
        }
    }
}

/// `(l(d), l'(d))`, with the kernel's branch rule (quadratic for |d| <= delta).
pub fn residual(kind: Kind, d: f64) -> (f64, f64) {
    match kind {
        Kind::L2 => (d * d, 2.0 * d),
        Kind::Huber { delta } => {
            let a = d.abs();
            if a <= delta {
                (0.5 / delta * d * d, d / delta)
            } else {
                let sign = if d > 0.0 { 1.0 } else { -1.0 };
                (a - 0.5 * delta, sign + 0.0 * d)
            }
        }
    }
}

/// One element's evaluation, with what its error bound needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Element {
    /// `pred - target` (the f32 operands' exact difference, to f64 rounding).
    pub residual: f64,
    /// `l(d)`.
    pub loss: f64,
    /// `l'(d)`.
    pub slope: f64,
    /// `w_r` (1 without weights).
    pub weight: f64,
    /// Whether the quadratic Huber branch was taken (always false for L2).
    pub quadratic: bool,
}

/// The loss of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// `L`.
    pub loss: f64,
    /// `dL/dpred`, packed: element `r * C + c`.
    pub grad: Vec<f64>,
    /// Per element, packed like `grad`.
    pub elements: Vec<Element>,
    /// `1/(N C)`.
    pub norm: f64,
}

/// Where the kernel reads and writes a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    pub n_rows: usize,
    pub channels: usize,
    pub pred_stride: usize,
}

/// Evaluate the loss and its gradient. `pred[r * pred_stride + c]`,
/// `target[r * C + c]`, `weight[r]` (`None`: all 1). Slices must hold the
/// elements the shape reaches (the cpu device checks before calling).
pub fn evaluate(kind: Kind, shape: Shape, pred: &[f32], target: &[f32], weight: Option<&[f32]>) -> Evaluation {
    let pred: Vec<f64> = pred.iter().map(|&v| f64::from(v)).collect();
    evaluate_f64(kind, shape, &pred, target, weight)
}

/// [`evaluate`] with the prediction in f64 (the finite differences perturb it).
pub fn evaluate_f64(kind: Kind, shape: Shape, pred: &[f64], target: &[f32], weight: Option<&[f32]>) -> Evaluation {
    let Shape { n_rows, channels, pred_stride } = shape;
    let total = n_rows * channels;
    let norm = 1.0 / total.max(1) as f64;
    let mut elements = Vec::with_capacity(total);
    for r in 0..n_rows {
        let w = weight.map_or(1.0, |w| f64::from(w[r]));
        for c in 0..channels {
            let d = pred[r * pred_stride + c] - f64::from(target[r * channels + c]);
            let (loss, slope) = residual(kind, d);
            let quadratic = matches!(kind, Kind::Huber { delta } if d.abs() <= delta);
            elements.push(Element { residual: d, loss, slope, weight: w, quadratic });
        }
    }
    let loss = compensated_sum(elements.iter().map(|e| e.weight * e.loss)) * norm;
    let grad = elements.iter().map(|e| e.weight * norm * e.slope).collect();
    Evaluation { loss, grad, elements, norm }
}

/// `sum x_i` by Neumaier's compensated summation (as [`crate::reduce::sum`],
/// on f64 terms): a few f64 ulp of the result, whatever the cancellation.
fn compensated_sum(values: impl Iterator<Item = f64>) -> f64 {
    let (mut total, mut compensation) = (0.0f64, 0.0f64);
    for v in values {
        let t = total + v;
        compensation += if total.abs() >= v.abs() { (total - t) + v } else { (v - t) + total };
        total = t;
    }
    if total.is_finite() {
        total + compensation
    } else {
        total
    }
}

/// Central differences of `L` w.r.t. each used prediction element (packed
/// like [`Evaluation::grad`]): `(L(p + h e) - L(p - h e)) / (2 h)` with
/// `h = rel_step * max(|d|, scale)` per element, `scale` the loss's natural
/// residual scale (delta for Huber, 1 for L2). Returns the quotients and the
/// steps used.
pub fn numeric_gradient(
    kind: Kind,
    shape: Shape,
    pred: &[f32],
    target: &[f32],
    weight: Option<&[f32]>,
    rel_step: f64,
) -> (Vec<f64>, Vec<f64>) {
    let base: Vec<f64> = pred.iter().map(|&v| f64::from(v)).collect();
    let scale = match kind {
        Kind::L2 => 1.0,
        Kind::Huber { delta } => delta,
    };
    let mut quotients = Vec::new();
    let mut steps = Vec::new();
    for r in 0..shape.n_rows {
        for c in 0..shape.channels {
            let at = r * shape.pred_stride + c;
            let d = base[at] - f64::from(target[r * shape.channels + c]);
            let h = rel_step * d.abs().max(scale);
            let mut p = base.clone();
            p[at] = base[at] + h;
            let up = evaluate_f64(kind, shape, &p, target, weight).loss;
            p[at] = base[at] - h;
            let down = evaluate_f64(kind, shape, &p, target, weight).loss;
            quotients.push((up - down) / (2.0 * h));
            steps.push(h);
        }
    }
    (quotients, steps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn batch(rng: &mut impl Rng, n: usize, c: usize, stride: usize, spread: f32) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let pred = (0..n * stride).map(|_| rng.random_range(-spread..spread)).collect();
        let target = (0..n * c).map(|_| rng.random_range(-spread..spread)).collect();
        let weight = (0..n).map(|_| rng.random_range(0.0..2.0)).collect();
        (pred, target, weight)
    }

    #[test]
    fn gradient_matches_central_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        for kind in [Kind::L2, Kind::Huber { delta: 0.1 }, Kind::Huber { delta: 2.0 }] {
            for weighted in [false, true] {
                let shape = Shape { n_rows: 13, channels: 3, pred_stride: 5 };
                let (pred, target, weight) = batch(&mut rng, 13, 3, 5, 0.4);
                let w = weighted.then_some(&weight[..]);
                let eval = evaluate(kind, shape, &pred, &target, w);
                let (numeric, steps) = numeric_gradient(kind, shape, &pred, &target, w, 1e-6);
                for (k, (&a, &n)) in eval.grad.iter().zip(&numeric).enumerate() {
                    let e = eval.elements[k];
                    // Quadratic and linear pieces are differenced exactly up to
                    // rounding; a step across |d| = delta errs by at most h/delta
                    // in the slope (it is 1/delta-Lipschitz).
                    let kink = match kind {
                        Kind::Huber { delta } if (e.residual.abs() - delta).abs() <= steps[k] => {
                            steps[k] / delta * e.weight * eval.norm
                        }
                        _ => 0.0,
                    };
                    // f64 rounding: L is accurate to ~2 eps |L| (compensated
                    // sum), so the quotient to ~2 eps |L| / h; the perturbed
                    // operand p +- h is rounded too (relative eps |p| / h).
                    let sum_abs: f64 = eval.elements.iter().map(|e| (e.weight * e.loss).abs()).sum::<f64>() * eval.norm;
                    let rounding = 8.0 * f64::EPSILON * (eval.loss.abs() + sum_abs) / steps[k] + 1e-8 * a.abs();
                    assert!((a - n).abs() <= rounding + kink, "{kind:?} weighted={weighted} element {k}: {a} vs {n}");
                }
            }
        }
    }

    #[test]
    fn huber_is_continuous_with_continuous_slope_at_delta() {
        let delta = 0.1;
        let k = Kind::Huber { delta };
        let (l_at, s_at) = residual(k, delta);
        assert_eq!((l_at, s_at), (0.5 * delta, 1.0), "|d| = delta is the quadratic branch");
        let above = residual(k, delta * (1.0 + 1e-12));
        assert!((above.0 - l_at).abs() < 1e-12 && above.1 == 1.0);
        let (l_neg, s_neg) = residual(k, -delta);
        assert_eq!((l_neg, s_neg), (0.5 * delta, -1.0));
        assert_eq!(residual(k, -0.5), (0.5 - 0.05, -1.0));
        assert_eq!(residual(k, 0.0), (0.0, 0.0));
    }

    #[test]
    fn definition_is_the_mean_over_rows_and_channels() {
        // Two rows, two channels, L2, weights 1 and 3.
        let shape = Shape { n_rows: 2, channels: 2, pred_stride: 2 };
        let pred = [1.0, 2.0, 0.0, -1.0];
        let target = [0.0, 0.0, 0.0, 1.0];
        let e = evaluate(Kind::L2, shape, &pred, &target, Some(&[1.0, 3.0]));
        assert_eq!(e.loss, (1.0 + 4.0 + 3.0 * (0.0 + 4.0)) / 4.0);
        assert_eq!(e.grad, vec![2.0 / 4.0, 4.0 / 4.0, 0.0, 3.0 * -4.0 / 4.0]);
        let e = evaluate(Kind::L2, shape, &pred, &target, None);
        assert_eq!(e.loss, (1.0 + 4.0 + 0.0 + 4.0) / 4.0);
    }

    #[test]
    fn non_finite_residuals_are_not_hidden() {
        let h = Kind::Huber { delta: 0.1 };
        assert!(residual(h, f64::NAN).0.is_nan() && residual(h, f64::NAN).1.is_nan());
        assert_eq!(residual(h, f64::INFINITY).0, f64::INFINITY);
        assert!(residual(h, f64::INFINITY).1.is_nan());
        assert_eq!(residual(Kind::L2, f64::NEG_INFINITY), (f64::INFINITY, f64::NEG_INFINITY));
    }

    #[test]
    fn parameter_block_is_32_bytes() {
        assert_eq!(std::mem::size_of::<LossParams>(), 32);
    }
}
