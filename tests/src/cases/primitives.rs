use yamata::ops::primitives::Primitives;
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
