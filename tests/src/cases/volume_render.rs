//! Volume rendering: forward and backward against the f64 oracle, the
//! device's gradient against central differences, the numerical stress grid
//! and non-finite input.

use rand::Rng;
use yamata::kernels::volume_render::{RayResult, Sample};
use yamata_nerf::render::{composite, composite_backward, CompositeGrads, Compositor, PackedRays, DEFAULT_MIN_TRANSMITTANCE};
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference::volume_render::{
    self as oracle, finite_difference, ForwardState, OutputGradient, RayForward, SampleF64,
};

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

/// A batch of rays as the kernels read it.
pub(crate) struct Rays {
    pub(crate) samples: Vec<Sample>,
    /// (first sample, count) per ray.
    pub(crate) ranges: Vec<[u32; 2]>,
    pub(crate) background: Vec<f32>,
    pub(crate) min_transmittance: f32,
}

impl Rays {
    fn new(min_transmittance: f32) -> Self {
        Self { samples: Vec::new(), ranges: Vec::new(), background: Vec::new(), min_transmittance }
    }
    fn push(&mut self, samples: &[Sample], background: [f32; 3]) {
        self.ranges.push([self.samples.len() as u32, samples.len() as u32]);
        self.samples.extend_from_slice(samples);
        self.background.extend_from_slice(&background);
    }
    pub(crate) fn len(&self) -> usize {
        self.ranges.len()
    }
    fn ray(&self, i: usize) -> &[Sample] {
        let [first, count] = self.ranges[i];
        &self.samples[first as usize..(first + count) as usize]
    }
    fn background(&self, i: usize) -> [f32; 3] {
        [self.background[3 * i], self.background[3 * i + 1], self.background[3 * i + 2]]
    }
}

/// Random samples along one ray: densities over six decades (a tenth
/// empty), segment lengths over two, colors in [0, 1], t increasing.
fn random_ray(rng: &mut impl Rng, count: usize) -> Vec<Sample> {
    let mut t = rng.random_range(0.5f32..2.0);
    (0..count)
        .map(|_| {
            let sigma = if rng.random_bool(0.1) { 0.0 } else { inputs::log_uniform(rng, 1e-3, 1e3) };
            let delta = inputs::log_uniform(rng, 1e-3, 1e-1);
            let s = Sample { sigma, r: rng.random(), g: rng.random(), b: rng.random(), delta, t: t + 0.5 * delta };
            t += delta;
            s
        })
        .collect()
}

pub(crate) fn random_batch(case: &str, n_rays: usize, max_count: usize) -> (Rays, Vec<OutputGradient>) {
    let mut rng = inputs::rng(case);
    let mut rays = Rays::new(DEFAULT_MIN_TRANSMITTANCE);
    for i in 0..n_rays {
        // The first rays are the edge cases: no sample, one, two.
        let count = if i < 3 { i } else { rng.random_range(0..=max_count) };
        let samples = random_ray(&mut rng, count);
        rays.push(&samples, [rng.random(), rng.random(), rng.random()]);
    }
    let grads = (0..n_rays)
        .map(|_| OutputGradient {
            color: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            opacity: rng.random_range(-1.0..1.0),
        })
        .collect();
    (rays, grads)
}

/// Everything the device produced for a batch.
pub(crate) struct DeviceRun {
    pub(crate) results: Vec<RayResult>,
    /// (dL/dsigma, dL/dr, dL/dg, dL/db) per sample; empty without a backward.
    pub(crate) grad_samples: Vec<[f32; 4]>,
    pub(crate) grad_background: Vec<f32>,
}

fn run_device(device: &dyn Device, rays: &Rays, grads: Option<&[OutputGradient]>) -> Result<DeviceRun, yamata::Error> {
    let vr = Compositor::new(device)?;
    let samples = TypedBuffer::from_slice(device, &rays.samples)?;
    let ranges = TypedBuffer::from_slice(device, &rays.ranges)?;
    let background = TypedBuffer::from_slice(device, &rays.background)?;
    let results = TypedBuffer::<RayResult>::new(device, rays.len())?;
    let batch = PackedRays {
        samples: samples.buffer(),
        ranges: ranges.buffer(),
        background: background.buffer(),
        n_rays: rays.len() as u32,
        min_transmittance: rays.min_transmittance,
    };
    let mut rec = Recording::new();
    composite(&mut rec, device, &vr, &batch, results.buffer());
    let Some(grads) = grads else {
        rec.submit(device, SubmitOptions::default())?;
        return Ok(DeviceRun { results: results.read(device)?, grad_samples: Vec::new(), grad_background: Vec::new() });
    };
    let g: Vec<[f32; 4]> = grads
        .iter()
        .map(|g| [g.color[0] as f32, g.color[1] as f32, g.color[2] as f32, g.opacity as f32])
        .collect();
    let grad_results = TypedBuffer::from_slice(device, &g)?;
    // Poisoned, so a sample the backward forgets to write shows up.
    let grad_samples = TypedBuffer::from_slice(device, &vec![[f32::NAN; 4]; rays.samples.len()])?;
    let grad_background = TypedBuffer::<f32>::new(device, 3 * rays.len())?;
    // One submission: the backward reads the forward's results on the device.
    composite_backward(
        &mut rec,
        device,
        &vr,
        &batch,
        results.buffer(),
        &CompositeGrads {
            d_results: grad_results.buffer(),
            d_samples: grad_samples.buffer(),
            d_background: grad_background.buffer(),
        },
    );
    rec.submit(device, SubmitOptions::default())?;
    Ok(DeviceRun {
        results: results.read(device)?,
        grad_samples: grad_samples.read(device)?,
        grad_background: grad_background.read(device)?,
    })
}

/// The oracle for one ray, following the device's early-termination
/// decision where the two may legitimately differ: when the reference's
/// transmittance passed the threshold closer than the f32 error of T
/// (`termination_margin`), stopping one sample earlier or later are both
/// correct, so the device's choice is evaluated exactly instead.
/// Returns the forward and whether the device's choice was adopted.
fn oracle_forward(rays: &Rays, i: usize, device_used: u32) -> (RayForward, bool) {
    let samples = rays.ray(i);
    let bg = rays.background(i);
    let f = oracle::forward(samples, bg, rays.min_transmittance);
    let used = device_used as usize;
    if used == f.samples_used || used > samples.len() {
        return (f, false);
    }
    let t_rel = tolerance::transmittance_rel(x_values(samples, used.max(f.samples_used)));
    if f.termination_margin > 4.0 * t_rel {
        return (f, false); // a clear decision: the device must agree
    }
    let frozen = oracle::forward(&samples[..used], bg, 0.0);
    (RayForward { termination_margin: f.termination_margin, ..frozen }, true)
}

/// Optical depths x = sigma delta of the first `n` samples (as f32 computes them).
fn x_values(samples: &[Sample], n: usize) -> impl Iterator<Item = f64> + '_ {
    samples.iter().take(n).map(|s| f64::from(s.sigma * s.delta))
}

/// Largest |value| among a ray's colors, background and (for depth) t.
fn color_scale(samples: &[Sample], bg: [f32; 3]) -> f64 {
    let c = samples.iter().map(|s| s.r.abs().max(s.g.abs()).max(s.b.abs())).fold(0.0f32, f32::max);
    f64::from(c.max(bg[0].abs()).max(bg[1].abs()).max(bg[2].abs()))
}

fn depth_scale(samples: &[Sample]) -> f64 {
    f64::from(samples.iter().map(|s| s.t.abs()).fold(0.0f32, f32::max))
}

/// Forward outputs vs the oracle: (color, opacity + transmittance, depth,
/// samples used), and how many rays followed the device's threshold decision.
pub(crate) fn compare_forward(rays: &Rays, results: &[RayResult]) -> ([Comparison; 4], usize) {
    let (mut got_c, mut want_c, mut bound_c) = (Vec::new(), Vec::new(), Vec::new());
    let (mut got_o, mut want_o, mut bound_o) = (Vec::new(), Vec::new(), Vec::new());
    let (mut got_d, mut want_d, mut bound_d) = (Vec::new(), Vec::new(), Vec::new());
    let (mut got_n, mut want_n) = (Vec::new(), Vec::new());
    let mut adopted = 0;
    for (i, r) in results.iter().enumerate() {
        let (f, followed) = oracle_forward(rays, i, r.samples_used);
        adopted += usize::from(followed);
        let samples = rays.ray(i);
        let n = f.samples_used;
        let t_rel = tolerance::transmittance_rel(x_values(samples, n));
        let a_rel = tolerance::max_alpha_rel(x_values(samples, n));
        let err_c = tolerance::composite(n, t_rel, a_rel, color_scale(samples, rays.background(i)));
        got_c.extend([r.r, r.g, r.b].map(f64::from));
        want_c.extend(f.color);
        bound_c.extend([err_c; 3]);
        let err_t = f.transmittance * t_rel + tolerance::U + tolerance::UNDERFLOW;
        got_o.extend([f64::from(r.opacity), f64::from(r.transmittance)]);
        want_o.extend([f.opacity, f.transmittance]);
        bound_o.extend([err_t + tolerance::U, err_t]);
        got_d.push(f64::from(r.depth));
        want_d.push(f.depth);
        bound_d.push(tolerance::composite(n, t_rel, a_rel, depth_scale(samples)));
        got_n.push(f64::from(r.samples_used));
        want_n.push(n as f64);
    }
    (
        [
            Comparison::new(&got_c, &want_c, &bound_c),
            Comparison::new(&got_o, &want_o, &bound_o),
            Comparison::new(&got_d, &want_d, &bound_d),
            Comparison::uniform(&got_n, &want_n, tolerance::EXACT),
        ],
        adopted,
    )
}

/// Backward outputs vs the oracle's analytic gradient (evaluated on the
/// device's forward state, as the kernel is): (dL/dsigma, dL/dc and
/// dL/dbackground).
pub(crate) fn compare_backward(rays: &Rays, grads: &[OutputGradient], run: &DeviceRun) -> [Comparison; 2] {
    let (mut got_s, mut want_s, mut bound_s) = (Vec::new(), Vec::new(), Vec::new());
    let (mut got_c, mut want_c, mut bound_c) = (Vec::new(), Vec::new(), Vec::new());
    for (i, r) in run.results.iter().enumerate() {
        let samples = rays.ray(i);
        let (f, _) = oracle_forward(rays, i, r.samples_used);
        let b = oracle::backward(samples, &f.state(), &grads[i]);
        let n = f.samples_used;
        let t_rel = tolerance::transmittance_rel(x_values(samples, n));
        let a_rel = tolerance::max_alpha_rel(x_values(samples, n));
        let scale = color_scale(samples, rays.background(i));
        let err_c = tolerance::composite(n, t_rel, a_rel, scale);
        let g = &grads[i];
        let g_abs: f64 = g.color.iter().map(|v| v.abs()).sum();
        let first = rays.ranges[i][0] as usize;
        for (k, s) in samples.iter().enumerate() {
            let d = run.grad_samples[first + k];
            let w = b.samples[k];
            got_s.push(f64::from(d[0]));
            want_s.push(w.sigma);
            bound_s.push(if k < n {
                tolerance::grad_sigma(f64::from(s.delta), err_c, t_rel, scale, g_abs, f.transmittance, g.opacity)
            } else {
                tolerance::EXACT
            });
            for ch in 0..3 {
                got_c.push(f64::from(d[ch + 1]));
                want_c.push(w.color[ch]);
                // w_i = dL/dc_i / g: recover the weight for its bound.
                let weight = if g.color[ch] != 0.0 { w.color[ch] / g.color[ch] } else { 1.0 };
                bound_c.push(if k < n {
                    tolerance::grad_color(weight, t_rel, tolerance::alpha_rel(f64::from(s.sigma * s.delta)), g.color[ch])
                } else {
                    tolerance::EXACT
                });
            }
        }
        for ch in 0..3 {
            got_c.push(f64::from(run.grad_background[3 * i + ch]));
            want_c.push(b.background[ch]);
            bound_c.push((f.transmittance * t_rel + tolerance::U + tolerance::UNDERFLOW) * g.color[ch].abs());
        }
    }
    [Comparison::new(&got_s, &want_s, &bound_s), Comparison::new(&got_c, &want_c, &bound_c)]
}

pub fn forward(device: &dyn Device) -> CaseResult {
    let (rays, _) = random_batch("volume_render.forward", 1024, 160);
    let run = run_device(device, &rays, None)?;
    let ([color, opacity, depth, used], adopted) = compare_forward(&rays, &run.results);
    let note = format!("{} rays, {} samples; {adopted} rays at the threshold", rays.len(), rays.samples.len());
    Ok(vec![
        Outcome::new("volume_render.forward color", color).with_note(note),
        Outcome::new("volume_render.forward opacity+T", opacity),
        Outcome::new("volume_render.forward depth", depth),
        Outcome::new("volume_render.forward samples used", used).with_note("exact"),
    ])
}

pub fn backward(device: &dyn Device) -> CaseResult {
    let (rays, grads) = random_batch("volume_render.backward", 512, 96);
    let run = run_device(device, &rays, Some(&grads))?;
    let [sigma, color] = compare_backward(&rays, &grads, &run);

    // The device's gradient against central differences of the f64 forward
    // (over the samples the device used), on the first rays: this checks the
    // analytic formula itself, not only its f32 evaluation.
    let (mut got, mut want, mut bound) = (Vec::new(), Vec::new(), Vec::new());
    #[allow(clippy::needless_range_loop)] // i indexes rays, results and grads
    for i in 0..64.min(rays.len()) {
        let samples: Vec<SampleF64> = rays.ray(i).iter().map(|&s| SampleF64::from(s)).collect();
        let bg = rays.background(i).map(f64::from);
        let used = run.results[i].samples_used as usize;
        let numeric = finite_difference::numeric_gradient(&samples, used, bg, &grads[i]);
        let state = ForwardState::from(run.results[i]);
        let analytic = oracle::backward(rays.ray(i), &state, &grads[i]);
        let first = rays.ranges[i][0] as usize;
        for k in 0..samples.len() {
            let d = run.grad_samples[first + k];
            for (j, (num, ana)) in [numeric.samples[k].sigma]
                .into_iter()
                .chain(numeric.samples[k].color)
                .zip([analytic.samples[k].sigma].into_iter().chain(analytic.samples[k].color))
                .enumerate()
            {
                got.push(f64::from(d[j]));
                want.push(num);
                // f32 error of the device (|device - analytic| is checked
                // above with the model) plus the difference quotient's error.
                let f32_err = (f64::from(d[j]) - ana).abs();
                bound.push(tolerance::finite_difference(ana) + 2.0 * f32_err.max(tolerance::U * ana.abs()));
            }
        }
    }
    let fd = Comparison::new(&got, &want, &bound);
    Ok(vec![
        Outcome::new("volume_render.backward dL/dsigma", sigma)
            .with_note(format!("{} rays, {} samples", rays.len(), rays.samples.len())),
        Outcome::new("volume_render.backward dL/dc, dL/dbg", color),
        Outcome::new("volume_render.backward vs central diff", fd).with_note("f64 central differences, 64 rays"),
    ])
}

/// Densities x step lengths x sample counts, the extremes included; with
/// and without early termination.
const SIGMAS: [f32; 5] = [0.0, 1e-6, 1.0, 1e3, 1e6];
const DELTAS: [f32; 5] = [1e-8, 1e-4, 1e-2, 1.0, 10.0];
const COUNTS: [usize; 5] = [0, 1, 2, 1024, 8192];

fn stress_batch(min_transmittance: f32) -> (Rays, Vec<OutputGradient>) {
    let mut rng = inputs::rng("volume_render.stress");
    let mut rays = Rays::new(min_transmittance);
    let mut grads = Vec::new();
    for &sigma in &SIGMAS {
        for &delta in &DELTAS {
            for &count in &COUNTS {
                let samples: Vec<Sample> = (0..count)
                    .map(|k| Sample {
                        sigma,
                        r: rng.random(),
                        g: rng.random(),
                        b: rng.random(),
                        delta,
                        t: (k as f32 + 0.5) * delta,
                    })
                    .collect();
                rays.push(&samples, [rng.random(), rng.random(), rng.random()]);
                grads.push(OutputGradient {
                    color: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
                    opacity: rng.random_range(-1.0..1.0),
                });
            }
        }
    }
    // All-empty and all-opaque rays of 8192 samples.
    for sigma in [0.0f32, 1e4] {
        let samples: Vec<Sample> =
            (0..8192).map(|k| Sample { sigma, r: 0.25, g: 0.5, b: 0.75, delta: 0.01, t: k as f32 * 0.01 }).collect();
        rays.push(&samples, [1.0, 1.0, 1.0]);
        grads.push(OutputGradient { color: [1.0, -1.0, 0.5], opacity: 0.25 });
    }
    (rays, grads)
}

/// Outputs must be finite, 0 <= T <= 1 and 0 <= opacity <= 1.
fn invariants(run: &DeviceRun) -> Comparison {
    let mut c = Comparison { elements: run.results.len(), ..Default::default() };
    let mut fail = |what: String| {
        c.failures += 1;
        if c.first_failure.is_none() {
            c.first_failure = Some(what);
        }
    };
    for (i, r) in run.results.iter().enumerate() {
        let vals = [r.r, r.g, r.b, r.opacity, r.depth, r.transmittance];
        if vals.iter().any(|v| !v.is_finite()) {
            fail(format!("ray {i}: non-finite output {vals:?}"));
        }
        if !(0.0..=1.0).contains(&r.transmittance) || !(0.0..=1.0).contains(&r.opacity) {
            fail(format!("ray {i}: transmittance {} opacity {}", r.transmittance, r.opacity));
        }
    }
    if let Some(g) = run.grad_samples.iter().flatten().chain(&run.grad_background).find(|v| !v.is_finite()) {
        fail(format!("non-finite gradient {g}"));
    }
    c
}

pub fn stress(device: &dyn Device) -> CaseResult {
    let mut out = Vec::new();
    for (label, min_t) in [("early stop", DEFAULT_MIN_TRANSMITTANCE), ("full march", 0.0)] {
        let (rays, grads) = stress_batch(min_t);
        let run = run_device(device, &rays, Some(&grads))?;
        let ([color, opacity, depth, used], adopted) = compare_forward(&rays, &run.results);
        let [sigma, dcolor] = compare_backward(&rays, &grads, &run);
        out.push(
            Outcome::new(format!("volume_render.stress forward ({label})"), color.merge(opacity).merge(depth).merge(used))
                .with_note(format!("sigma {SIGMAS:?} x delta {DELTAS:?} x n {COUNTS:?}; {adopted} rays at the threshold")),
        );
        out.push(Outcome::new(format!("volume_render.stress backward ({label})"), sigma.merge(dcolor)));
        out.push(
            Outcome::new(format!("volume_render.stress invariants ({label})"), invariants(&run))
                .with_note("finite out of finite in; 0 <= T, opacity <= 1"),
        );
    }
    Ok(out)
}

/// Non-finite input is propagated (decided in kernels/volume_render.wgsl):
/// a NaN makes its own ray NaN and leaves the others alone; +inf density with
/// delta > 0 is an opaque sample with finite output.
pub fn non_finite(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("volume_render.non_finite");
    let mut rays = Rays::new(DEFAULT_MIN_TRANSMITTANCE);
    let clean = random_ray(&mut rng, 32);
    let poisoned = |f: &dyn Fn(&mut Sample)| {
        let mut s = clean.clone();
        f(&mut s[3]);
        s
    };
    let cases: Vec<(&str, Vec<Sample>)> = vec![
        ("clean", clean.clone()),
        ("NaN sigma", poisoned(&|s| s.sigma = f32::NAN)),
        ("clean", clean.clone()),
        ("NaN color", poisoned(&|s| s.g = f32::NAN)),
        ("+inf sigma", poisoned(&|s| s.sigma = f32::INFINITY)),
        ("NaN delta", poisoned(&|s| s.delta = f32::NAN)),
        ("+inf sigma, delta 0", poisoned(&|s| {
            s.sigma = f32::INFINITY;
            s.delta = 0.0;
        })),
        ("clean", clean.clone()),
    ];
    for (_, s) in &cases {
        rays.push(s, [0.5, 0.5, 0.5]);
    }
    let grads = vec![OutputGradient { color: [1.0, 0.5, -0.5], opacity: 0.3 }; rays.len()];
    let run = run_device(device, &rays, Some(&grads))?;
    let ([color, opacity, depth, used], _) = compare_forward(&rays, &run.results);
    let [sigma, dcolor] = compare_backward(&rays, &grads, &run);
    // The contract, spelled out beyond "same as the oracle".
    let mut contract = Comparison { elements: cases.len(), ..Default::default() };
    for (i, (what, _)) in cases.iter().enumerate() {
        let r = run.results[i];
        let nan = r.r.is_nan() || r.g.is_nan() || r.b.is_nan();
        let expect_nan = what.starts_with("NaN") || what.contains("delta 0");
        if nan != expect_nan {
            contract.failures += 1;
            contract.first_failure.get_or_insert(format!("ray {i} ({what}): color {:?}", [r.r, r.g, r.b]));
        }
    }
    Ok(vec![
        Outcome::new("volume_render.non_finite propagation", contract)
            .with_note("NaN stays in its ray; +inf sigma is opaque"),
        Outcome::new("volume_render.non_finite vs oracle", color.merge(opacity).merge(depth).merge(used).merge(sigma).merge(dcolor)),
    ])
}
