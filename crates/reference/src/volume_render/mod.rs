//! Oracle for `kernels/volume_render.wgsl`: compositing samples along a ray
//! (NeRF eq. 3) and its analytic gradient, in f64.
//!
//! Per ray with samples `i = 1..N` (density `sigma_i`, color `c_i`, segment
//! length `delta_i`, distance `t_i`), optical depth `x_i = sigma_i delta_i`:
//!
//! ```text
//! alpha_i = 1 - exp(-x_i)                 (computed as -expm1(-x_i): no cancellation)
//! T_1 = 1,   T_{i+1} = T_i exp(-x_i)
//! w_i = T_i alpha_i
//! C = sum_i w_i c_i + T_final background
//! opacity = 1 - T_final,   depth = sum_i w_i t_i
//! ```
//!
//! Early termination: the march stops *after* the first sample `k` with
//! `T_{k+1} < min_transmittance` (0 disables it); `samples_used = k` and
//! `T_final = T_{k+1}` — the transmittance after the last sample used.
//!
//! Backward, over exactly the `samples_used` samples the forward used, for a
//! loss with `dL/dC` and `dL/dopacity` given:
//!
//! ```text
//! S_i = C - sum_{j<=i} w_j c_j            (everything after sample i, background included)
//! dL/dc_i     = w_i dL/dC
//! dL/dsigma_i = delta_i ((T_{i+1} c_i - S_i) . dL/dC + T_final dL/dopacity)
//! dL/dbackground = T_final dL/dC
//! ```
//!
//! and zero for samples past `samples_used`. (`dC/dsigma_i`: `w_i` grows by
//! `delta_i T_{i+1}` and every later term, background included, shrinks by the
//! factor `exp(-x_i)`, i.e. by `delta_i S_i`; `dT_final/dsigma_i = -delta_i T_final`.)
//!
//! Non-finite input propagates as in the kernel (the control flow is the
//! kernel's: a NaN transmittance never compares below the threshold).
//!
//! [`finite_difference`] checks the backward against central differences of
//! this forward.

pub mod finite_difference;
mod layout;

use std::fmt;

pub use layout::{RayRange, RayResult, RenderParams, ResultGrad, Sample, SampleGrad};

/// A [`Sample`] in f64, the form the oracle computes on (and the finite
/// differences perturb).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleF64 {
    pub sigma: f64,
    pub color: [f64; 3],
    pub delta: f64,
    pub t: f64,
}

impl From<Sample> for SampleF64 {
    fn from(s: Sample) -> Self {
        Self {
            sigma: f64::from(s.sigma),
            color: [f64::from(s.r), f64::from(s.g), f64::from(s.b)],
            delta: f64::from(s.delta),
            t: f64::from(s.t),
        }
    }
}

/// One ray's forward result in f64, with what a tolerance model needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayForward {
    pub color: [f64; 3],
    pub opacity: f64,
    pub depth: f64,
    /// `T_final`.
    pub transmittance: f64,
    pub samples_used: usize,
    /// `sum_{i <= samples_used} x_i`: the f32 transmittance is a product of
    /// `samples_used` rounded exponentials of these, so its relative error
    /// grows with both.
    pub optical_depth: f64,
    /// `min_k |T_{k+1} - m| / m` over the transmittances the march compared
    /// with the threshold `m = min_transmittance` (one per used sample):
    /// how close the early-termination decision came to going the other
    /// way. A backend computing T in f32 can only be expected to stop at the
    /// same sample when this is well above its relative error of T.
    /// `+inf` when early termination is disabled or the ray has no samples.
    pub termination_margin: f64,
}

impl RayForward {
    /// Rounded to the kernel's output layout.
    pub fn to_result(&self) -> RayResult {
        RayResult {
            r: self.color[0] as f32,
            g: self.color[1] as f32,
            b: self.color[2] as f32,
            opacity: self.opacity as f32,
            depth: self.depth as f32,
            transmittance: self.transmittance as f32,
            samples_used: u32::try_from(self.samples_used).unwrap_or(u32::MAX),
            pad: 0,
        }
    }

    /// What the backward needs of this forward.
    pub fn state(&self) -> ForwardState {
        ForwardState {
            color: self.color,
            transmittance: self.transmittance,
            samples_used: self.samples_used,
        }
    }
}

/// What the backward reads of the forward: `C`, `T_final` and `samples_used`
/// (the kernel reads them from the forward's [`RayResult`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForwardState {
    pub color: [f64; 3],
    pub transmittance: f64,
    pub samples_used: usize,
}

impl From<RayResult> for ForwardState {
    fn from(r: RayResult) -> Self {
        Self {
            color: [f64::from(r.r), f64::from(r.g), f64::from(r.b)],
            transmittance: f64::from(r.transmittance),
            samples_used: r.samples_used as usize,
        }
    }
}

/// The loss gradient w.r.t. one ray's outputs, `dL/dC` and `dL/dopacity`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OutputGradient {
    pub color: [f64; 3],
    pub opacity: f64,
}

impl From<ResultGrad> for OutputGradient {
    fn from(g: ResultGrad) -> Self {
        Self {
            color: [f64::from(g.r), f64::from(g.g), f64::from(g.b)],
            opacity: f64::from(g.opacity),
        }
    }
}

/// The loss gradient w.r.t. one sample, `dL/dsigma` and `dL/dc`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleGradient {
    pub sigma: f64,
    pub color: [f64; 3],
}

impl SampleGradient {
    /// Rounded to the kernel's output layout.
    pub fn to_grad(&self) -> SampleGrad {
        SampleGrad {
            sigma: self.sigma as f32,
            r: self.color[0] as f32,
            g: self.color[1] as f32,
            b: self.color[2] as f32,
        }
    }
}

/// One ray's backward result.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RayBackward {
    /// One per sample of the ray (all of them: zero past `samples_used`).
    pub samples: Vec<SampleGradient>,
    /// `dL/dbackground`.
    pub background: [f64; 3],
}

/// Forward of one ray: `samples` are the ray's samples, in order.
pub fn forward(samples: &[Sample], background: [f32; 3], min_transmittance: f32) -> RayForward {
    let samples: Vec<SampleF64> = samples.iter().map(|&s| s.into()).collect();
    forward_f64(
        &samples,
        background.map(f64::from),
        f64::from(min_transmittance),
    )
}

/// [`forward`] on f64 inputs.
pub fn forward_f64(
    samples: &[SampleF64],
    background: [f64; 3],
    min_transmittance: f64,
) -> RayForward {
    let mut transmittance = 1.0f64;
    let mut color = [0.0f64; 3];
    let mut depth = 0.0f64;
    let mut samples_used = 0;
    let mut optical_depth = 0.0f64;
    let mut termination_margin = f64::INFINITY;
    for (k, s) in samples.iter().enumerate() {
        let x = s.sigma * s.delta;
        let weight = transmittance * alpha_of(x);
        for (acc, c) in color.iter_mut().zip(s.color) {
            *acc += weight * c;
        }
        depth += weight * s.t;
        transmittance *= (-x).exp();
        optical_depth += x;
        samples_used = k + 1;
        if min_transmittance > 0.0 {
            // f64::min ignores a NaN distance (a NaN ray is NaN anyway).
            termination_margin = termination_margin
                .min(((transmittance - min_transmittance) / min_transmittance).abs());
        }
        if transmittance < min_transmittance {
            break;
        }
    }
    for (acc, bg) in color.iter_mut().zip(background) {
        *acc += transmittance * bg;
    }
    RayForward {
        color,
        opacity: 1.0 - transmittance,
        depth,
        transmittance,
        samples_used,
        optical_depth,
        termination_margin,
    }
}

/// `alpha = 1 - exp(-x)` without cancellation for small `x`.
fn alpha_of(x: f64) -> f64 {
    -(-x).exp_m1()
}

/// Backward of one ray: `samples` are all the ray's samples, `state` what the
/// forward produced (only the first `min(state.samples_used, samples.len())`
/// samples are differentiated, as in the kernel).
pub fn backward(samples: &[Sample], state: &ForwardState, grad: &OutputGradient) -> RayBackward {
    let samples: Vec<SampleF64> = samples.iter().map(|&s| s.into()).collect();
    backward_f64(&samples, state, grad)
}

/// [`backward`] on f64 inputs.
pub fn backward_f64(
    samples: &[SampleF64],
    state: &ForwardState,
    grad: &OutputGradient,
) -> RayBackward {
    let used = state.samples_used.min(samples.len());
    let mut out = Vec::with_capacity(samples.len());
    let mut transmittance = 1.0f64;
    let mut accumulated = [0.0f64; 3];
    for s in &samples[..used] {
        let x = s.sigma * s.delta;
        let weight = transmittance * alpha_of(x);
        let t_next = transmittance * (-x).exp();
        let mut d_sigma_color = 0.0;
        for (ch, acc) in accumulated.iter_mut().enumerate() {
            *acc += weight * s.color[ch];
            let suffix = state.color[ch] - *acc;
            d_sigma_color += (t_next * s.color[ch] - suffix) * grad.color[ch];
        }
        out.push(SampleGradient {
            sigma: s.delta * (d_sigma_color + state.transmittance * grad.opacity),
            color: grad.color.map(|g| weight * g),
        });
        transmittance = t_next;
    }
    // Samples past early termination did not contribute.
    out.resize(samples.len(), SampleGradient::default());
    RayBackward {
        samples: out,
        background: grad.color.map(|g| state.transmittance * g),
    }
}

/// A ray whose samples or per-ray data are not in the buffers given.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayoutError(pub String);

impl fmt::Display for LayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LayoutError {}

/// The samples of ray number `index`, or why they are not in `samples`.
pub fn ray_samples<'s>(
    samples: &'s [Sample],
    rays: &[RayRange],
    index: usize,
) -> Result<&'s [Sample], LayoutError> {
    let ray = rays.get(index).ok_or_else(|| {
        LayoutError(format!(
            "ray {index} is not in the {} rays given",
            rays.len()
        ))
    })?;
    let first = ray.first as usize;
    let end = first
        .checked_add(ray.count as usize)
        .filter(|&e| e <= samples.len());
    end.map(|end| &samples[first..end]).ok_or_else(|| {
        LayoutError(format!(
            "ray {index} has samples {first}..{first}+{}, beyond the {} samples given",
            ray.count,
            samples.len()
        ))
    })
}

/// The background of ray number `index` (rgb, three floats per ray).
pub fn ray_background(background: &[f32], index: usize) -> Result<[f32; 3], LayoutError> {
    match background.get(3 * index..3 * index + 3) {
        Some(&[r, g, b]) => Ok([r, g, b]),
        _ => Err(LayoutError(format!(
            "ray {index} has no background: {} floats given, 3 per ray",
            background.len()
        ))),
    }
}

/// [`forward`] for every ray of a batch laid out as the kernel reads it.
pub fn forward_rays(
    samples: &[Sample],
    rays: &[RayRange],
    background: &[f32],
    min_transmittance: f32,
) -> Result<Vec<RayForward>, LayoutError> {
    (0..rays.len())
        .map(|i| {
            Ok(forward(
                ray_samples(samples, rays, i)?,
                ray_background(background, i)?,
                min_transmittance,
            ))
        })
        .collect()
}

/// [`backward`] for every ray of a batch: `states[i]` and `grads[i]` belong
/// to ray `i`.
pub fn backward_rays(
    samples: &[Sample],
    rays: &[RayRange],
    states: &[ForwardState],
    grads: &[OutputGradient],
) -> Result<Vec<RayBackward>, LayoutError> {
    if states.len() < rays.len() || grads.len() < rays.len() {
        return Err(LayoutError(format!(
            "{} rays, but {} forward states and {} output gradients",
            rays.len(),
            states.len(),
            grads.len()
        )));
    }
    (0..rays.len())
        .map(|i| {
            Ok(backward(
                ray_samples(samples, rays, i)?,
                &states[i],
                &grads[i],
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(sigma: f32, rgb: [f32; 3], delta: f32, t: f32) -> Sample {
        Sample {
            sigma,
            r: rgb[0],
            g: rgb[1],
            b: rgb[2],
            delta,
            t,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    #[test]
    fn empty_ray_shows_the_background() {
        let f = forward(&[], [0.25, 0.5, 0.75], 1e-4);
        assert_eq!(f.color, [0.25, 0.5, 0.75]);
        assert_eq!(
            (f.opacity, f.depth, f.transmittance, f.samples_used),
            (0.0, 0.0, 1.0, 0)
        );
        assert_eq!(f.termination_margin, f64::INFINITY);
    }

    #[test]
    fn homogeneous_medium_matches_the_closed_form() {
        // N equal samples: T_final = exp(-N x), C = (1 - T_final) c + T_final bg,
        // depth = sum_i exp(-(i-1) x) (1 - exp(-x)) t_i.
        let (sigma, delta, n) = (0.7f32, 0.3f32, 10);
        let samples: Vec<Sample> = (0..n)
            .map(|i| sample(sigma, [1.0, 0.5, 0.0], delta, i as f32))
            .collect();
        let f = forward(&samples, [0.0, 0.0, 1.0], 0.0);
        let x = f64::from(sigma) * f64::from(delta);
        let t_final = (-(n as f64) * x).exp();
        assert!(close(f.transmittance, t_final, 1e-14));
        assert!(close(f.opacity, 1.0 - t_final, 1e-14));
        assert!(close(f.color[0], 1.0 - t_final, 1e-14));
        assert!(close(f.color[1], 0.5 * (1.0 - t_final), 1e-14));
        assert!(close(f.color[2], t_final, 1e-14));
        let depth: f64 = (0..n)
            .map(|i| (-(i as f64) * x).exp() * (1.0 - (-x).exp()) * i as f64)
            .sum();
        assert!(close(f.depth, depth, 1e-14));
        assert!(close(f.optical_depth, n as f64 * x, 1e-14));
        assert_eq!(f.samples_used, n);
    }

    #[test]
    fn tiny_optical_depth_keeps_its_alpha() {
        // 1 - exp(-1e-12) cancels to garbage naively; -expm1 keeps it.
        let f = forward(&[sample(1e-6, [1.0, 1.0, 1.0], 1e-6, 0.0)], [0.0; 3], 0.0);
        let x = f64::from(1e-6f32) * f64::from(1e-6f32);
        assert!(close(f.color[0], x - x * x / 2.0, 1e-15));
    }

    #[test]
    fn early_termination_stops_after_the_crossing_sample() {
        // Each sample multiplies T by exp(-1): T = e^-1, e^-2, ...; with
        // threshold 0.1 the third sample (T = e^-3 ~ 0.0498) is the first below.
        let samples: Vec<Sample> = (0..6)
            .map(|i| sample(1.0, [1.0, 0.0, 0.0], 1.0, i as f32))
            .collect();
        let f = forward(&samples, [0.0; 3], 0.1);
        assert_eq!(f.samples_used, 3);
        assert!(close(f.transmittance, (-3.0f64).exp(), 1e-15));
        assert!(close(f.optical_depth, 3.0, 1e-15));
        // Closest decision: |e^-2 - 0.1| / 0.1 = 0.353..., vs |e^-3 - 0.1| / 0.1 = 0.502...
        let m = f64::from(0.1f32);
        assert!(close(
            f.termination_margin,
            ((-2.0f64).exp() - m).abs() / m,
            1e-14
        ));
        // Disabled: all samples.
        assert_eq!(forward(&samples, [0.0; 3], 0.0).samples_used, 6);
    }

    #[test]
    fn non_finite_samples() {
        // sigma = inf with delta > 0 is fully opaque: finite output.
        let opaque = forward(
            &[sample(f32::INFINITY, [0.2, 0.4, 0.6], 0.5, 2.0)],
            [1.0; 3],
            1e-4,
        );
        assert_eq!(opaque.color, [0.2, 0.4, 0.6].map(|v: f32| f64::from(v)));
        assert_eq!(
            (opaque.transmittance, opaque.opacity, opaque.samples_used),
            (0.0, 1.0, 1)
        );
        // A NaN makes the ray NaN and never terminates it.
        let s = [
            sample(f32::NAN, [1.0; 3], 1.0, 0.0),
            sample(1.0, [1.0; 3], 1.0, 1.0),
        ];
        let nan = forward(&s, [0.0; 3], 1e-4);
        assert!(nan.color.iter().all(|c| c.is_nan()) && nan.transmittance.is_nan());
        assert_eq!(nan.samples_used, 2);
        // inf * 0 is NaN, as in the kernel.
        assert!(
            forward(&[sample(f32::INFINITY, [1.0; 3], 0.0, 0.0)], [0.0; 3], 0.0)
                .opacity
                .is_nan()
        );
    }

    #[test]
    fn backward_zeroes_unused_samples() {
        let samples: Vec<Sample> = (0..5)
            .map(|i| sample(3.0, [0.5, 0.5, 0.5], 1.0, i as f32))
            .collect();
        let f = forward(&samples, [0.1, 0.2, 0.3], 0.01);
        assert_eq!(f.samples_used, 2);
        let g = OutputGradient {
            color: [1.0, -1.0, 0.5],
            opacity: 2.0,
        };
        let b = backward(&samples, &f.state(), &g);
        assert_eq!(b.samples.len(), 5);
        assert!(b.samples[..2].iter().all(|s| s.sigma != 0.0));
        assert!(b.samples[2..]
            .iter()
            .all(|s| *s == SampleGradient::default()));
        assert_eq!(b.background, [1.0, -1.0, 0.5].map(|v| v * f.transmittance));
        // Reading samples_used past the ray's count is clamped to the count.
        let mut state = f.state();
        state.samples_used = 99;
        assert_eq!(backward(&samples[..1], &state, &g).samples.len(), 1);
    }

    #[test]
    fn single_sample_gradient_by_hand() {
        // N = 1: C = (1 - e^-x) c + e^-x bg,  dC/dsigma = delta e^-x (c - bg),
        // d opacity/dsigma = delta e^-x.
        let s = sample(0.5, [0.8, 0.2, 0.4], 2.0, 1.0);
        let bg = [0.1f32, 0.9, 0.3];
        let f = forward(&[s], bg, 0.0);
        let g = OutputGradient {
            color: [1.0, 2.0, 3.0],
            opacity: -1.0,
        };
        let b = backward(&[s], &f.state(), &g);
        let e = (-1.0f64).exp();
        let c = [s.r, s.g, s.b].map(f64::from);
        let bg = bg.map(f64::from);
        let want: f64 =
            2.0 * e * ((0..3).map(|k| (c[k] - bg[k]) * g.color[k]).sum::<f64>() + g.opacity);
        assert!(
            close(b.samples[0].sigma, want, 1e-14),
            "{} vs {want}",
            b.samples[0].sigma
        );
        assert!(close(b.samples[0].color[1], (1.0 - e) * 2.0, 1e-14));
    }

    #[test]
    fn batch_layout_errors_are_reported() {
        let samples = [Sample::default(); 4];
        let rays = [
            RayRange { first: 1, count: 3 },
            RayRange { first: 3, count: 2 },
        ];
        let err = forward_rays(&samples, &rays, &[0.0; 6], 0.0).unwrap_err();
        assert!(err.0.contains("ray 1"), "{err}");
        let err = forward_rays(&samples, &rays[..1], &[0.0; 2], 0.0).unwrap_err();
        assert!(err.0.contains("background"), "{err}");
        let overflow = [RayRange {
            first: u32::MAX,
            count: u32::MAX,
        }];
        assert!(forward_rays(&samples, &overflow, &[0.0; 3], 0.0).is_err());
        let ok = forward_rays(&samples, &rays[..1], &[0.0; 3], 0.0).unwrap();
        assert_eq!(ok[0].samples_used, 3);
        assert!(backward_rays(&samples, &rays[..1], &[], &[]).is_err());
    }
}
