//! `reduce.sum` over uniform +-1 floats: one read of the input, memory-bound.

use yamata::ops::reduce::Sum;
use yamata::{Device, Recording, TypedBuffer};
use yamata_reference as reference;

use super::{Instance, Limit, Size, Work, Workload};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

pub fn workloads() -> Vec<Workload> {
    vec![Workload { family: "reduce", variant: "sum", prepare }]
}

struct SumRun {
    sum: Sum,
    values: Vec<f32>,
    input: TypedBuffer<f32>,
    out: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size) -> yamata::Result<Box<dyn Instance>> {
    let n = size.pick(1 << 20, 1 << 24);
    let values = inputs::uniform_f32(&mut super::rng("reduce.sum"), n, -1.0, 1.0);
    Ok(Box::new(SumRun {
        sum: Sum::new(device)?,
        input: TypedBuffer::from_slice(device, &values)?,
        out: TypedBuffer::new(device, 1)?,
        values,
    }))
}

impl Instance for SumRun {
    fn work(&self) -> Work {
        let n = self.values.len() as u64;
        Work { items: n, unit: "floats", flops: Some(n as f64), bytes: 4.0 * n as f64, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let mut rec = Recording::new();
        self.sum.record(&mut rec, &self.input, &self.out, self.values.len() as u32);
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        self.run(device)?;
        let got = f64::from(self.out.read(device)?[0]);
        let n = self.values.len();
        let sum_abs: f64 = self.values.iter().map(|v| f64::from(v.abs())).sum();
        let bound = tolerance::sum(n as u64, self.sum.groups(n as u32), self.sum.workgroup_size(), sum_abs);
        Ok(Comparison::uniform(&[got], &[reference::reduce::sum(&self.values)], bound))
    }
}
