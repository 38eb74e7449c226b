//! Spherical harmonics encoding against the f64 oracle: random unit
//! directions at every degree and layout, and the stress set (poles, axes,
//! near-axis and subnormal components, signed zeros, directions a few ulp
//! off unit length).

use rand::Rng;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::spherical_harmonics::{ShConfig, ShLayout, SphericalHarmonics};
use yamata_reference::spherical_harmonics as oracle;

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

/// Unit directions: uniform on the sphere (normalised in f64, rounded to f32).
pub(crate) fn random_dirs(rng: &mut impl Rng, n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| loop {
            let v: [f64; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if (0.05..=1.0).contains(&len) {
                break v.map(|c| (c / len) as f32);
            }
        })
        .collect()
}

/// Encode `dirs` on the device with `layout` (inputs padded with NaN where
/// the stride skips floats; outputs poisoned with NaN so unwritten floats
/// show). Returns the whole output buffer.
fn run_device(device: &dyn Device, dirs: &[[f32; 3]], degree: u32, layout: ShLayout) -> Result<Vec<f32>, yamata::Error> {
    let sh = SphericalHarmonics::new(device, ShConfig { degree })?;
    let stride = layout.in_stride as usize;
    let mut input = vec![f32::NAN; dirs.len() * stride];
    for (s, d) in dirs.iter().enumerate() {
        input[s * stride..s * stride + 3].copy_from_slice(d);
    }
    let out_len = dirs.len() * layout.out_stride as usize;
    let dirs_buf = TypedBuffer::from_slice(device, &input)?;
    let out = TypedBuffer::from_slice(device, &vec![f32::NAN; out_len])?;
    let mut rec = Recording::new();
    sh.record_with_layout(&mut rec, device, dirs_buf.buffer(), out.buffer(), dirs.len() as u32, layout)?;
    rec.submit(device, SubmitOptions::default())?;
    out.read(device)
}

/// (values vs oracle, untouched floats still NaN).
pub(crate) fn compare(dirs: &[[f32; 3]], degree: u32, layout: ShLayout, out: &[f32]) -> (Comparison, Comparison) {
    let width = oracle::width(degree);
    let (mut got, mut want, mut bound) = (Vec::new(), Vec::new(), Vec::new());
    let mut written = vec![false; out.len()];
    for (s, d) in dirs.iter().enumerate() {
        let values = oracle::encode_tracked(d.map(f64::from), degree);
        for (k, t) in values.iter().enumerate() {
            let at = s * layout.out_stride as usize + layout.out_offset as usize + k;
            written[at] = true;
            got.push(f64::from(out[at]));
            want.push(t.value);
            bound.push(tolerance::sh_value(t));
        }
        debug_assert_eq!(values.len(), width);
    }
    let mut untouched = Comparison { elements: out.len() - got.len(), ..Default::default() };
    if let Some(i) = (0..out.len()).find(|&i| !written[i] && !out[i].is_nan()) {
        untouched.failures = (0..out.len()).filter(|&i| !written[i] && !out[i].is_nan()).count();
        untouched.first_failure = Some(format!("float {i} outside the encoding was written: {}", out[i]));
    }
    (Comparison::new(&got, &want, &bound), untouched)
}

pub fn encode(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("spherical_harmonics.encode");
    let dirs = random_dirs(&mut rng, 4099);
    let packed = ShLayout { in_stride: 3, out_stride: 16, out_offset: 0 };
    let out = run_device(device, &dirs, 4, packed)?;
    let (values, _) = compare(&dirs, 4, packed, &out);
    let mut rows = vec![Outcome::new("spherical_harmonics.encode degree 4", values)
        .with_note(format!("{} unit directions, packed", dirs.len()))];
    // Lower degrees, strided input, the encoding inside a wider row (as the
    // color MLP's [SH | features] input).
    let few = &dirs[..517];
    let (mut all, mut untouched_all) = (Comparison::default(), Comparison::default());
    for degree in 1..=4 {
        let layout = ShLayout { in_stride: 5, out_stride: 32, out_offset: 7 };
        let out = run_device(device, few, degree, layout)?;
        let (values, untouched) = compare(few, degree, layout, &out);
        all = all.merge(values);
        untouched_all = untouched_all.merge(untouched);
    }
    rows.push(
        Outcome::new("spherical_harmonics.encode degrees 1-4 strided", all)
            .with_note("in_stride 5, out_stride 32, out_offset 7"),
    );
    rows.push(Outcome::new("spherical_harmonics.encode untouched floats", untouched_all).with_note("exact (NaN poison kept)"));
    Ok(rows)
}

pub fn stress(device: &dyn Device) -> CaseResult {
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / 3f32.sqrt();
    let mut dirs: Vec<[f32; 3]> = vec![
        // Poles and axes, both signs, with signed zeros.
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
        [-0.0, -0.0, 1.0],
        [-0.0, 0.0, -1.0],
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [-1.0, -0.0, -0.0],
        // Between axes and on the diagonals.
        [s, s, 0.0],
        [s, 0.0, -s],
        [0.0, -s, s],
        [t, t, t],
        [-t, t, -t],
        // Near the poles: components down to subnormals (devices may flush them).
        [1e-20, -1e-20, 1.0],
        [1e-38, 1e-38, -1.0],
        [1e-40, -1e-41, 1.0],
        [-1e-45, 1e-45, -1.0],
        [1.0, 1e-30, -1e-30],
        [3e-4, 1.0, -2e-4],
        // Cancellation points of the polynomials: 5 z^2 = 1, 5 z^2 = 3, 3 z^2 = 1, x^2 = y^2, x^2 = 3 y^2.
        [0.0, (0.8f32).sqrt(), (0.2f32).sqrt()],
        [(0.4f32).sqrt(), 0.0, (0.6f32).sqrt()],
        [(2.0f32 / 3.0).sqrt(), 0.0, -(1.0f32 / 3.0).sqrt()],
        [0.6, 0.6, (0.28f32).sqrt()],
        [0.75f32.sqrt() * 0.8, 0.5 * 0.8, 0.6],
    ];
    // Directions a few ulp off unit length (the kernel does not normalise:
    // the oracle evaluates the same polynomials at the same f32 input).
    let mut rng = inputs::rng("spherical_harmonics.stress");
    for d in random_dirs(&mut rng, 64) {
        let scale = 1.0 + f32::EPSILON * rng.random_range(-4.0..4.0f32).round();
        dirs.push(d.map(|c| c * scale));
    }
    let packed = ShLayout { in_stride: 3, out_stride: 16, out_offset: 0 };
    let out = run_device(device, &dirs, 4, packed)?;
    let (values, _) = compare(&dirs, 4, packed, &out);
    // Outputs must be finite for finite input.
    let mut finite = Comparison { elements: out.len(), ..Default::default() };
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        finite.failures = out.iter().filter(|v| !v.is_finite()).count();
        finite.first_failure = Some(format!("value {i} = {}", out[i]));
    }
    Ok(vec![
        Outcome::new("spherical_harmonics.stress poles, axes, subnormals", values)
            .with_note(format!("{} directions, degree 4", dirs.len())),
        Outcome::new("spherical_harmonics.stress finite", finite).with_note("finite out of finite in"),
    ])
}
