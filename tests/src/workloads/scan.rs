//! `scan.exclusive` of small counts (the marcher's sample offsets): exact.

use yamata::ops::scan::ExclusiveScan;
use yamata::{Device, Recording, TypedBuffer};
use yamata_reference as reference;

use super::{Instance, Limit, Size, Work, Workload};
use crate::compare::{u32_to_f64, Comparison};
use crate::{inputs, tolerance};

pub fn workloads() -> Vec<Workload> {
    vec![Workload { family: "scan", variant: "exclusive", prepare }]
}

struct ScanRun {
    scan: ExclusiveScan,
    values: Vec<u32>,
    input: TypedBuffer<u32>,
    output: TypedBuffer<u32>,
}

fn prepare(device: &dyn Device, size: Size) -> yamata::Result<Box<dyn Instance>> {
    let n = size.pick(1 << 18, 1 << 22);
    // Samples per ray, as the marcher counts them.
    let values = inputs::uniform_u32(&mut super::rng("scan.exclusive"), n, 64);
    Ok(Box::new(ScanRun {
        scan: ExclusiveScan::new(device, n as u32)?,
        input: TypedBuffer::from_slice(device, &values)?,
        output: TypedBuffer::new(device, n)?,
        values,
    }))
}

impl Instance for ScanRun {
    fn work(&self) -> Work {
        let n = self.values.len() as u64;
        Work { items: n, unit: "values", flops: None, bytes: 8.0 * n as f64, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let mut rec = Recording::new();
        self.scan.record(&mut rec, &self.input, &self.output, self.values.len() as u32)?;
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        self.run(device)?;
        let got = self.output.read(device)?;
        let want = reference::scan::exclusive_scan(&self.values);
        Ok(Comparison::uniform(&u32_to_f64(&got), &u32_to_f64(&want), tolerance::EXACT))
    }
}
