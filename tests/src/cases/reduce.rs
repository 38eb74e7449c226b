use yamata::ops::reduce::Sum;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference as reference;

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

const N: usize = 1_000_003;

fn device_sum(device: &dyn Device, sum: &Sum, values: &[f32]) -> Result<f64, yamata::Error> {
    let input = TypedBuffer::from_slice(device, values)?;
    let out = TypedBuffer::<f32>::new(device, 1)?;
    let mut rec = Recording::new();
    sum.record(&mut rec, &input, &out, values.len() as u32);
    rec.submit(device, SubmitOptions::default())?;
    Ok(f64::from(out.read(device)?[0]))
}

pub fn sum(device: &dyn Device) -> CaseResult {
    let sum = Sum::new(device)?;
    let mut rng = inputs::rng("reduce.sum");

    // Small integers: every partial sum stays below 2^24, so f32 addition is
    // exact in any order and the result must match bit for bit. This catches
    // a lost or doubled element, which a rounding bound could hide.
    let ints: Vec<f32> = inputs::uniform_u32(&mut rng, N, 8).into_iter().map(|v| v as f32).collect();
    let got = device_sum(device, &sum, &ints)?;
    let exact = Comparison::uniform(&[got], &[reference::reduce::sum(&ints)], tolerance::EXACT);

    // Uniform +-1: the summation-depth bound.
    let floats = inputs::uniform_f32(&mut rng, N, -1.0, 1.0);
    let got = device_sum(device, &sum, &floats)?;
    let sum_abs: f64 = floats.iter().map(|v| f64::from(v.abs())).sum();
    let bound = tolerance::sum(N as u64, sum.groups(N as u32), sum.workgroup_size(), sum_abs);
    let rounded = Comparison::uniform(&[got], &[reference::reduce::sum(&floats)], bound);

    Ok(vec![
        Outcome::new("reduce.sum (integers, exact)", exact).with_note(format!("n={N}")),
        Outcome::new("reduce.sum (uniform +-1)", rounded).with_note(format!("n={N}")),
    ])
}
