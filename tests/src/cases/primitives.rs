use rand::Rng;
use yamata::ops::primitives::{HalfPacker, Primitives};
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference as reference;

use super::{CaseResult, Outcome};
use crate::compare::{to_f64, Comparison};
use crate::{inputs, tolerance};

/// Not a multiple of any workgroup size, so the tail is exercised.
const N: usize = 100_003;

pub fn fill(device: &dyn Device) -> CaseResult {
    let ops = Primitives::new(device)?;
    let out = TypedBuffer::<f32>::from_slice(device, &vec![-1.0; N + 5])?;
    let mut rec = Recording::new();
    ops.fill(&mut rec, device, &out, N as u32, 3.25);
    rec.submit(device, SubmitOptions::default())?;
    let got = out.read(device)?;
    // The fill writes exactly n elements: the 5 past the end keep -1.
    let mut want = vec![-1.0f32; N + 5];
    reference::primitives::fill(&mut want[..N], 3.25);
    Ok(vec![Outcome::new("primitives.fill", Comparison::uniform(&to_f64(&got), &to_f64(&want), tolerance::EXACT))
        .with_note("exact; elements past n untouched")])
}

pub fn axpy(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("primitives.axpy");
    let x = inputs::uniform_f32(&mut rng, N, -1.0, 1.0);
    let y = inputs::uniform_f32(&mut rng, N, -1.0, 1.0);
    let a = 1.7f32;
    let ops = Primitives::new(device)?;
    let xb = TypedBuffer::from_slice(device, &x)?;
    let yb = TypedBuffer::from_slice(device, &y)?;
    let mut rec = Recording::new();
    ops.axpy(&mut rec, device, a, &xb, &yb, N as u32);
    rec.submit(device, SubmitOptions::default())?;
    let got = to_f64(&yb.read(device)?);
    let want = reference::primitives::axpy(a, &x, &y);
    let bound: Vec<f64> =
        (0..N).map(|i| tolerance::axpy(f64::from(a) * f64::from(x[i]), want[i])).collect();
    Ok(vec![Outcome::new("primitives.axpy", Comparison::new(&got, &want, &bound))])
}

/// The f16 storage's packing (`pack_half`): every value against the half
/// it became, within one f16 ulp (`tolerance::half_storage`), over
/// magnitudes from f16's subnormals to its largest value and both signs;
/// the specials exactly as IEEE converts them (NaN stays NaN, +-0 keep
/// their sign, a magnitude >= 65520 becomes infinity); `n` odd, so the
/// last word's high half is 0, and the word past the end is untouched.
pub fn pack_half(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("primitives.pack_half");
    let mut v: Vec<f32> = (0..N)
        .map(|_| {
            let sign = if rng.random::<bool>() { -1.0 } else { 1.0 };
            sign * 2f32.powf(rng.random_range(-30.0..15.99))
        })
        .collect();
    let specials = [
        0.0,
        -0.0,
        65504.0,
        -65519.0,
        65520.0,
        -65520.0,
        1e9,
        f32::MAX,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        2f32.powi(-14),
        2f32.powi(-24),
        2f32.powi(-25),
        3.0 * 2f32.powi(-26),
        f32::MIN_POSITIVE,
        1e-40,
    ];
    v.extend(specials);
    if v.len() % 2 == 0 {
        v.push(0.75);
    }
    let n = v.len();
    let words = n.div_ceil(2);
    const POISON: u32 = 0xdead_beef;
    let packer = HalfPacker::new(device)?;
    let src = TypedBuffer::from_slice(device, &v)?;
    let dst = TypedBuffer::from_slice(device, &vec![POISON; words + 1])?;
    let mut rec = Recording::new();
    packer.record(&mut rec, device, &src, &dst, n as u32);
    rec.submit(device, SubmitOptions::default())?;
    let packed = dst.read(device)?;
    let halves = reference::primitives::unpack_half(&packed[..words], n);
    let (mut got, mut want, mut bound) = (Vec::new(), Vec::new(), Vec::new());
    for (&h, &x) in halves.iter().zip(&v) {
        // Past f16's range the stored value is an infinity of x's sign.
        let overflows = !x.is_nan() && x.abs() >= 65520.0;
        got.push(f64::from(h));
        want.push(if overflows { f64::from(x.signum()) * f64::INFINITY } else { f64::from(x) });
        bound.push(if overflows || !x.is_finite() { tolerance::EXACT } else { tolerance::half_storage(x) });
    }
    // Signs of zero, the last high half, the word past the end: exactly.
    let zero_signs = halves.iter().zip(&v).filter(|(_, x)| **x == 0.0).map(|(h, x)| f64::from(u8::from(h.is_sign_negative() == x.is_sign_negative())));
    let tail = [f64::from(packed[words - 1] >> 16), f64::from(packed[words])];
    let mut exact_got: Vec<f64> = zero_signs.collect();
    let mut exact_want = vec![1.0; exact_got.len()];
    exact_got.extend(tail);
    exact_want.extend([0.0, f64::from(POISON)]);
    Ok(vec![
        Outcome::new("primitives.pack_half", Comparison::new(&got, &want, &bound))
            .with_note(format!("{n} values, 2^-30..2^16 and {} specials; within one f16 ulp", specials.len())),
        Outcome::new("primitives.pack_half layout", Comparison::uniform(&exact_got, &exact_want, tolerance::EXACT))
            .with_note("signed zeros, the odd tail's high half 0, nothing past the end"),
    ])
}
