//! Oracle for `kernels/adam.wgsl`: one fused Adam step per element, in f64.
//!
//! ```text
//! g  = grad + wd p                 (only when wd != 0)
//! m' = beta1 m + (1 - beta1) g
//! r' = sqrt(beta2 r^2 + (1 - beta2) g^2)      (r = sqrt(v): the buffer holds the root)
//! p' = p - lr_t m' / (r' + eps),   lr_t = lr sqrt(1 - beta2^t) / (1 - beta1^t)
//! ```
//!
//! Sparse mode leaves an element whose gradient is exactly 0 untouched;
//! every non-zero gradient is cleared to 0. A non-finite `g` gives NaN for
//! `r'` and `p'` (the kernel's `+ 0 g`), and whatever IEEE gives for `m'`.
//!
//! f64 holds every intermediate of an f32 input without overflow
//! (`g^2 <= 1.2e77`), so this is the exact step up to f64 rounding.


/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::adam::{AdamParams};

/// `lr sqrt(1 - beta2^t) / (1 - beta1^t)`: Adam's bias correction folded
/// into the learning rate of step `t` (t >= 1), as tiny-cuda-nn computes it.
pub fn bias_corrected_lr(lr: f64, beta1: f64, beta2: f64, t: u64) -> f64 {
    let t = t as f64;
    lr * (1.0 - beta2.powf(t)).sqrt() / (1.0 - beta1.powf(t))
}

/// One element before the step (the f32 buffer contents).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Element {
    pub param: f32,
    pub grad: f32,
    pub m: f32,
    pub r: f32,
}

/// One element after the step, with the intermediates an error bound on an
/// f32 evaluation needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Update {
    /// Sparse mode and a zero gradient: nothing changes.
    pub skipped: bool,
    pub param: f64,
    pub m: f64,
    pub r: f64,
    /// The gradient buffer's value after the step (0 where it was non-zero).
    pub grad_after: f64,
    /// `g` after weight decay.
    pub g: f64,
    /// `|wd p|` (0 without weight decay).
    pub decay: f64,
    /// `beta1 |m|` and `(1 - beta1) |g|`: the two terms of `m'`.
    pub m_terms: [f64; 2],
    /// `r' + eps`.
    pub denominator: f64,
    /// `m' / (r' + eps)`.
    pub ratio: f64,
    /// `lr_t` as passed (f32).
    pub lr_t: f64,
}

/// The step of one element under `p`.
pub fn step(p: &AdamParams, e: Element) -> Update {
    let [param, grad, m, r] = [e.param, e.grad, e.m, e.r].map(f64::from);
    let lr_t = f64::from(p.lr_t);
    if e.grad == 0.0 && p.sparse != 0 {
        return Update {
            skipped: true,
            param,
            m,
            r,
            grad_after: grad,
            g: 0.0,
            decay: 0.0,
            m_terms: [0.0; 2],
            denominator: r + f64::from(p.epsilon),
            ratio: 0.0,
            lr_t,
        };
    }
    let (beta1, beta2, wd) = (f64::from(p.beta1), f64::from(p.beta2), f64::from(p.weight_decay));
    let decay = if p.weight_decay != 0.0 { wd * param } else { 0.0 };
    let g = grad + decay;
    let m_new = beta1 * m + (1.0 - beta1) * g;
    let r_new = if g.is_finite() { (beta2 * r * r + (1.0 - beta2) * g * g).sqrt() } else { f64::NAN };
    let denominator = r_new + f64::from(p.epsilon);
    let ratio = m_new / denominator;
    Update {
        skipped: false,
        param: param - lr_t * ratio,
        m: m_new,
        r: r_new,
        grad_after: if e.grad != 0.0 || e.grad.is_nan() { 0.0 } else { grad },
        g,
        decay: decay.abs(),
        m_terms: [beta1 * m.abs(), (1.0 - beta1) * g.abs()],
        denominator,
        ratio,
        lr_t,
    }
}

/// The step of every element `i < p.n` of the four buffers.
pub fn step_all(p: &AdamParams, param: &[f32], grad: &[f32], m: &[f32], r: &[f32]) -> Vec<Update> {
    (0..p.n as usize)
        .map(|i| step(p, Element { param: param[i], grad: grad[i], m: m[i], r: r[i] }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(sparse: bool, wd: f32) -> AdamParams {
        AdamParams {
            n: 1,
            sparse: u32::from(sparse),
            lr_t: bias_corrected_lr(1e-2, f64::from(0.9f32), f64::from(0.99f32), 1) as f32,
            beta1: 0.9,
            beta2: 0.99,
            epsilon: 1e-15,
            weight_decay: wd,
            first: 0,
        }
    }

    /// The textbook form (moment v, bias-corrected m_hat and v_hat, eps on
    /// sqrt(v) scaled back), for comparison with the folded one.
    fn textbook(p: f64, grads: &[f64], lr: f64, b1: f64, b2: f64, eps: f64, wd: f64) -> f64 {
        let (mut p, mut m, mut v) = (p, 0.0, 0.0);
        for (k, &g0) in grads.iter().enumerate() {
            let t = (k + 1) as i32;
            let g = g0 + wd * p;
            m = b1 * m + (1.0 - b1) * g;
            v = b2 * v + (1.0 - b2) * g * g;
            let m_hat = m / (1.0 - b1.powi(t));
            let v_hat = v / (1.0 - b2.powi(t));
            // tiny-cuda-nn adds eps to sqrt(v), i.e. eps / sqrt(1 - b2^t) to sqrt(v_hat).
            p -= lr * m_hat / (v_hat.sqrt() + eps / (1.0 - b2.powi(t)).sqrt());
        }
        p
    }

    #[test]
    fn folded_bias_correction_is_the_textbook_step() {
        let grads = [0.3, -0.1, 0.7, 0.0, 2.0, -5.0];
        let (b1, b2) = (f64::from(0.9f32), f64::from(0.99f32));
        let mut e = Element { param: 0.25, grad: 0.0, m: 0.0, r: 0.0 };
        let mut p = params(false, 1e-3);
        let mut param = f64::from(e.param);
        for (k, &g) in grads.iter().enumerate() {
            p.lr_t = bias_corrected_lr(1e-2, b1, b2, (k + 1) as u64) as f32;
            e.grad = g as f32;
            let u = step(&p, e);
            param = u.param;
            e = Element { param: u.param as f32, grad: 0.0, m: u.m as f32, r: u.r as f32 };
        }
        let want = textbook(0.25, &grads.map(|g| f64::from(g as f32)), 1e-2, b1, b2, f64::from(1e-15f32), f64::from(1e-3f32));
        // f32 state between steps: a few f32 ulp over six steps.
        assert!((param - want).abs() < 1e-6 * want.abs(), "{param} vs {want}");
    }

    #[test]
    fn first_step_moves_by_about_the_learning_rate_whatever_the_gradient_scale() {
        for g in [1e-30f32, 1e-3, 1.0, 1e30, -1e30, 3e38] {
            let u = step(&params(false, 0.0), Element { param: 1.0, grad: g, m: 0.0, r: 0.0 });
            let moved = 1.0 - u.param;
            assert!(u.param.is_finite() && u.m.is_finite() && u.r.is_finite(), "g = {g}");
            if g.abs() > 1e-10 {
                assert!((moved.abs() - 1e-2).abs() < 1e-6 && moved.signum() == f64::from(g).signum(), "g = {g}: moved {moved}");
            } else {
                // eps dominates sqrt(v): the step is lr |g| / eps-ish, tiny.
                assert!(moved.abs() < 1e-12, "g = {g}: moved {moved}");
            }
        }
    }

    #[test]
    fn sparse_mode_skips_exact_zeros_and_dense_mode_does_not() {
        let e = Element { param: 0.5, grad: 0.0, m: 0.25, r: 0.5 };
        let u = step(&params(true, 1e-6), e);
        assert!(u.skipped);
        assert_eq!((u.param, u.m, u.r, u.grad_after), (0.5, 0.25, 0.5, 0.0));
        let u = step(&params(false, 1e-6), e);
        assert!(!u.skipped && u.param != 0.5 && u.m != 0.25);
        // -0.0 is a zero gradient too.
        assert!(step(&params(true, 0.0), Element { grad: -0.0, ..e }).skipped);
    }

    #[test]
    fn zero_gradients_from_fresh_moments_leave_parameters_exactly() {
        let u = step(&params(false, 0.0), Element { param: -0.75, grad: 0.0, m: 0.0, r: 0.0 });
        assert_eq!((u.param, u.m, u.r), (-0.75, 0.0, 0.0));
    }

    #[test]
    fn gradients_are_cleared_and_non_finite_ones_propagate() {
        let u = step(&params(true, 0.0), Element { param: 1.0, grad: 3.0, m: 0.0, r: 0.0 });
        assert_eq!(u.grad_after, 0.0);
        for g in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let u = step(&params(false, 0.0), Element { param: 1.0, grad: g, m: 0.0, r: 0.0 });
            assert!(u.param.is_nan() && u.r.is_nan() && !u.m.is_finite(), "g = {g}");
            assert_eq!(u.grad_after, 0.0);
        }
    }

    #[test]
    fn bias_correction_tends_to_the_plain_rate() {
        let (b1, b2) = (0.9, 0.99);
        // Step 1: sqrt(1 - beta2) / (1 - beta1) = 0.1 / 0.1.
        assert!((bias_corrected_lr(1.0, b1, b2, 1) - 0.01f64.sqrt() / 0.1).abs() < 1e-12);
        assert_eq!(bias_corrected_lr(1.0, b1, b2, 100_000), 1.0);
    }

    #[test]
    fn parameter_block_is_32_bytes() {
        assert_eq!(std::mem::size_of::<AdamParams>(), 32);
    }
}
