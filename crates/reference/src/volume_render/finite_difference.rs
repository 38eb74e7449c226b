//! Central finite differences of the volume-rendering loss, in f64: the
//! independent check of the analytic backward ([`super::backward`]).
//!
//! The scalar loss is the one the backward's inputs define,
//!
//! ```text
//! L = dL/dC . C + dL/dopacity * opacity
//! ```
//!
//! and each input `v` (every `sigma_i`, every color channel `c_i`, the
//! background) gets `dL/dv ~ (L(v + h) - L(v - h)) / (2h)`.
//!
//! **Early termination is frozen.** The forward's `samples_used` is a
//! step function of the densities: perturbing `sigma_i` can move the
//! crossing of `min_transmittance` and change which samples count, where `L`
//! jumps. The analytic gradient differentiates the smooth branch the forward
//! took — the composite over exactly the samples it used — so the finite
//! differences evaluate `L` over those same samples with termination
//! disabled. Samples past `samples_used` then do not enter `L` at all and
//! their differences are exactly 0, as the backward says.
//!
//! **Step sizes.** The central difference errs by a truncation term
//! `h^2 |L'''| / 6` plus a rounding term `~ eps |L| / h`; with derivatives of
//! order `L/s^k` on the variable's natural scale `s`, the sum is smallest at
//! `h = s * cbrt(eps)` (about `6e-6 s` in f64), where both terms are about
//! `eps^(2/3) ~ 4e-11` relative. The natural scales:
//! - colors and background: `L` is linear in them (truncation is zero), so
//!   `s = max(1, |v|)` only keeps the perturbation well above the value's own
//!   rounding;
//! - densities: `L` depends on `sigma_i` only through the optical depth
//!   `x_i = sigma_i delta_i`, varying on a scale of 1 in `x` (`exp(-x)`), so
//!   the step is taken in `x`: `h_x = cbrt(eps) max(1, |x_i|)`, i.e.
//!   `h = h_x / delta_i`. A step of `6e-6` in sigma would move `x` by only
//!   `6e-14` when `delta = 1e-8`, drowning the difference in rounding. (With
//!   `delta_i = 0` the loss does not depend on `sigma_i`; the step is then
//!   `cbrt(eps) max(1, |sigma_i|)` and the difference is exactly 0.) The
//!   loss is smooth in `x` through 0, so a step that makes `sigma` negative
//!   is harmless.
//!
//! The difference quotient divides by the step actually taken,
//! `(v + h) - (v - h)`, not by `2h`, so the rounding of `v +- h` itself does
//! not bias it.

use super::{forward_f64, OutputGradient, RayBackward, SampleF64, SampleGradient};

/// `cbrt(f64::EPSILON)`: the optimal relative step of a central difference.
pub const RELATIVE_STEP: f64 = 6.055_454_452_393_343e-6;

/// The loss over the given samples with early termination disabled (the
/// frozen branch, see the module docs).
pub fn frozen_loss(samples: &[SampleF64], background: [f64; 3], grad: &OutputGradient) -> f64 {
    let f = forward_f64(samples, background, 0.0);
    (0..3).map(|k| grad.color[k] * f.color[k]).sum::<f64>() + grad.opacity * f.opacity
}

/// The step for a color or background value `v`.
pub fn linear_step(v: f64) -> f64 {
    RELATIVE_STEP * v.abs().max(1.0)
}

/// The step for the density of a sample (taken in optical depth, see the module docs).
pub fn sigma_step(sample: &SampleF64) -> f64 {
    let x = sample.sigma * sample.delta;
    if sample.delta == 0.0 {
        RELATIVE_STEP * sample.sigma.abs().max(1.0)
    } else {
        RELATIVE_STEP * x.abs().max(1.0) / sample.delta.abs()
    }
}

/// Central differences of [`frozen_loss`] w.r.t. every input of one ray:
/// `samples` are all the ray's samples, `samples_used` how many the forward
/// used (the frozen set). Same shape as the analytic [`super::backward`].
pub fn numeric_gradient(
    samples: &[SampleF64],
    samples_used: usize,
    background: [f64; 3],
    grad: &OutputGradient,
) -> RayBackward {
    let used = samples_used.min(samples.len());
    let mut work = samples[..used].to_vec();
    let central = |work: &mut Vec<SampleF64>, bg: &mut [f64; 3], at: Var, h: f64| -> f64 {
        let v = at.get(work, bg);
        let (up, down) = (v + h, v - h);
        at.set(work, bg, up);
        let l_up = frozen_loss(work, *bg, grad);
        at.set(work, bg, down);
        let l_down = frozen_loss(work, *bg, grad);
        at.set(work, bg, v);
        (l_up - l_down) / (up - down)
    };
    let mut bg = background;
    let mut out = vec![SampleGradient::default(); samples.len()];
    for i in 0..used {
        let h = sigma_step(&work[i]);
        out[i].sigma = central(&mut work, &mut bg, Var::Sigma(i), h);
        for ch in 0..3 {
            let h = linear_step(work[i].color[ch]);
            out[i].color[ch] = central(&mut work, &mut bg, Var::Color(i, ch), h);
        }
    }
    let mut d_background = [0.0; 3];
    for (ch, d) in d_background.iter_mut().enumerate() {
        let h = linear_step(bg[ch]);
        *d = central(&mut work, &mut bg, Var::Background(ch), h);
    }
    RayBackward {
        samples: out,
        background: d_background,
    }
}

/// One differentiable input of a ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Var {
    Sigma(usize),
    Color(usize, usize),
    Background(usize),
}

impl Var {
    fn get(self, samples: &[SampleF64], bg: &[f64; 3]) -> f64 {
        match self {
            Var::Sigma(i) => samples[i].sigma,
            Var::Color(i, ch) => samples[i].color[ch],
            Var::Background(ch) => bg[ch],
        }
    }
    fn set(self, samples: &mut [SampleF64], bg: &mut [f64; 3], v: f64) {
        match self {
            Var::Sigma(i) => samples[i].sigma = v,
            Var::Color(i, ch) => samples[i].color[ch] = v,
            Var::Background(ch) => bg[ch] = v,
        }
    }
}

/// The worst disagreement between two gradients of one ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradientDiscrepancy {
    /// `max |a - b| / scale` over all inputs, where `scale` is the larger of
    /// `|a|`, `|b|` and the input's natural gradient magnitude (see
    /// [`compare`]); 0 when they agree exactly.
    pub scaled_error: f64,
    /// The input where it occurs (`None` where everything agrees exactly).
    pub worst: Option<Var>,
    pub analytic: f64,
    pub numeric: f64,
}

/// Compare an analytic gradient with a numeric one for the ray `samples`
/// (all of them) and loss weights `grad`.
///
/// Relative error alone is meaningless where a gradient is (nearly) zero by
/// cancellation, so each input's error is scaled by at least its natural
/// gradient magnitude:
/// - `sigma_i`: `delta_i (2 |dL/dC|_1 m + |dL/dopacity|)` with `m` the
///   largest color or background magnitude: the size of
///   `delta_i ((T_{i+1} c_i - S_i) . dL/dC + T_final dL/dopacity)` when
///   transmittances are at most 1 (so `|S_i| <= m`);
/// - colors and background: `|dL/dC|_inf` (weights are at most 1).
pub fn compare(
    analytic: &RayBackward,
    numeric: &RayBackward,
    samples: &[SampleF64],
    background: [f64; 3],
    grad: &OutputGradient,
) -> GradientDiscrepancy {
    let g_color_1: f64 = grad.color.iter().map(|g| g.abs()).sum();
    let g_color_inf = grad.color.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    let max_color = samples
        .iter()
        .flat_map(|s| s.color)
        .chain(background)
        .fold(0.0f64, |m, c| m.max(c.abs()));
    let mut worst = GradientDiscrepancy {
        scaled_error: 0.0,
        worst: None,
        analytic: 0.0,
        numeric: 0.0,
    };
    let mut consider = |var: Var, a: f64, b: f64, natural: f64| {
        let scale = a.abs().max(b.abs()).max(natural);
        let err = if a == b {
            0.0
        } else if scale > 0.0 {
            (a - b).abs() / scale
        } else {
            f64::INFINITY
        };
        // NaN errors count as the worst (f64 comparisons would skip them).
        if err.is_nan() || err > worst.scaled_error {
            worst = GradientDiscrepancy {
                scaled_error: if err.is_nan() { f64::INFINITY } else { err },
                worst: Some(var),
                analytic: a,
                numeric: b,
            };
        }
    };
    for (i, ((a, b), s)) in analytic
        .samples
        .iter()
        .zip(&numeric.samples)
        .zip(samples)
        .enumerate()
    {
        let natural_sigma = s.delta.abs() * (g_color_1 * 2.0 * max_color + grad.opacity.abs());
        consider(Var::Sigma(i), a.sigma, b.sigma, natural_sigma);
        for ch in 0..3 {
            consider(Var::Color(i, ch), a.color[ch], b.color[ch], g_color_inf);
        }
    }
    for ch in 0..3 {
        consider(
            Var::Background(ch),
            analytic.background[ch],
            numeric.background[ch],
            g_color_inf,
        );
    }
    if analytic.samples.len() != numeric.samples.len() {
        worst.scaled_error = f64::INFINITY;
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::super::{backward_f64, forward, Sample};
    use super::*;
    use rand::{Rng, SeedableRng};

    /// FD check of one ray; returns the discrepancy.
    fn check(
        samples: &[Sample],
        background: [f32; 3],
        min_t: f32,
        grad: OutputGradient,
    ) -> GradientDiscrepancy {
        let f = forward(samples, background, min_t);
        let s64: Vec<SampleF64> = samples.iter().map(|&s| s.into()).collect();
        let analytic = backward_f64(&s64, &f.state(), &grad);
        let bg = background.map(f64::from);
        let numeric = numeric_gradient(&s64, f.samples_used, bg, &grad);
        compare(&analytic, &numeric, &s64, bg, &grad)
    }

    // The error model in the module docs predicts ~4e-11 (measured: at most
    // 8e-11 over these tests); 1e-8 leaves room for the exp/expm1 rounding
    // of long rays, and a wrong term is an O(1) scaled error.
    const TOLERANCE: f64 = 1e-8;

    fn random_grad(rng: &mut impl Rng) -> OutputGradient {
        OutputGradient {
            color: [
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            ],
            opacity: rng.random_range(-2.0..2.0),
        }
    }

    fn random_sample(rng: &mut impl Rng, sigma: f32, delta: f32) -> Sample {
        Sample {
            sigma,
            r: rng.random_range(0.0..1.0),
            g: rng.random_range(0.0..1.0),
            b: rng.random_range(0.0..1.0),
            delta,
            t: rng.random_range(0.0..10.0),
        }
    }

    #[test]
    fn random_rays_agree_with_finite_differences() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for case in 0..200 {
            let n = rng.random_range(1..12);
            let samples: Vec<Sample> = (0..n)
                .map(|_| {
                    let sigma = 10f32.powf(rng.random_range(-3.0..2.0));
                    let delta = 10f32.powf(rng.random_range(-3.0..0.0));
                    random_sample(&mut rng, sigma, delta)
                })
                .collect();
            let bg = [
                rng.random_range(0.0..1.0),
                rng.random_range(0.0..1.0),
                rng.random_range(0.0..1.0),
            ];
            let min_t = if case % 2 == 0 { 0.0 } else { 1e-2 };
            let d = check(&samples, bg, min_t, random_grad(&mut rng));
            assert!(
                d.scaled_error <= TOLERANCE,
                "case {case}: {d:?} for {samples:?}"
            );
        }
    }

    #[test]
    fn extreme_densities_and_segment_lengths() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let sigmas = [0.0f32, 1e-6, 1.0, 1e3];
        let deltas = [1e-8f32, 1e-4, 0.1, 1.0, 10.0];
        for &sigma in &sigmas {
            for &delta in &deltas {
                for &min_t in &[0.0f32, 1e-4] {
                    // A uniform ray and a ray mixing this sample with ordinary ones.
                    let uniform: Vec<Sample> = (0..4)
                        .map(|_| random_sample(&mut rng, sigma, delta))
                        .collect();
                    let mixed: Vec<Sample> = (0..5)
                        .map(|k| {
                            if k % 2 == 0 {
                                random_sample(&mut rng, sigma, delta)
                            } else {
                                random_sample(&mut rng, 0.5, 0.2)
                            }
                        })
                        .collect();
                    for samples in [uniform, mixed] {
                        let d = check(&samples, [0.3, 0.6, 0.9], min_t, random_grad(&mut rng));
                        assert!(
                            d.scaled_error <= TOLERANCE,
                            "sigma {sigma}, delta {delta}, min_t {min_t}: {d:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn terminated_rays_differentiate_the_frozen_branch() {
        // Dense samples: termination after the second; the FD over the frozen
        // set must agree, and every later sample's gradient is exactly 0 both ways.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let samples: Vec<Sample> = (0..6).map(|_| random_sample(&mut rng, 5.0, 1.0)).collect();
        let grad = random_grad(&mut rng);
        let f = forward(&samples, [0.5; 3], 1e-4);
        assert_eq!(f.samples_used, 2);
        let s64: Vec<SampleF64> = samples.iter().map(|&s| s.into()).collect();
        let numeric = numeric_gradient(&s64, f.samples_used, [0.5; 3], &grad);
        assert!(numeric.samples[2..]
            .iter()
            .all(|g| *g == SampleGradient::default()));
        assert!(check(&samples, [0.5; 3], 1e-4, grad).scaled_error <= TOLERANCE);
    }

    #[test]
    fn compare_catches_a_wrong_gradient() {
        // The check must be able to fail: drop the T_final dL/dopacity term.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let samples: Vec<Sample> = (0..4).map(|_| random_sample(&mut rng, 1.0, 0.5)).collect();
        let grad = OutputGradient {
            color: [0.0; 3],
            opacity: 1.0,
        };
        let f = forward(&samples, [0.0; 3], 0.0);
        let s64: Vec<SampleF64> = samples.iter().map(|&s| s.into()).collect();
        let mut wrong = backward_f64(&s64, &f.state(), &grad);
        for (g, s) in wrong.samples.iter_mut().zip(&s64) {
            g.sigma -= s.delta * f.transmittance * grad.opacity;
        }
        let numeric = numeric_gradient(&s64, f.samples_used, [0.0; 3], &grad);
        let d = compare(&wrong, &numeric, &s64, [0.0; 3], &grad);
        assert!(d.scaled_error > 0.1, "{d:?}");
        assert!(matches!(d.worst, Some(Var::Sigma(_))));
        // And a NaN is never "within tolerance".
        let mut nan = numeric.clone();
        nan.background[1] = f64::NAN;
        assert_eq!(
            compare(&numeric, &nan, &s64, [0.0; 3], &grad).scaled_error,
            f64::INFINITY
        );
    }

    #[test]
    fn steps_follow_the_optical_depth() {
        let s = SampleF64 {
            sigma: 2.0,
            color: [0.0; 3],
            delta: 1e-8,
            t: 0.0,
        };
        assert!((sigma_step(&s) - RELATIVE_STEP * 1e8).abs() < 1e-6);
        let zero_delta = SampleF64 { delta: 0.0, ..s };
        assert_eq!(sigma_step(&zero_delta), RELATIVE_STEP * 2.0);
        assert!((RELATIVE_STEP - f64::EPSILON.cbrt()).abs() < 1e-20);
        assert_eq!(linear_step(-3.0), 3.0 * RELATIVE_STEP);
    }
}
