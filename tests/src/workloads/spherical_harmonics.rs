//! `spherical_harmonics.encode` at degree 4 (the color MLP's direction
//! encoding), packed layout, random unit directions.

use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::model::spherical_harmonics::{ShConfig, ShLayout, SphericalHarmonics};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::spherical_harmonics::{compare, random_dirs};
use crate::compare::Comparison;

const DEGREE: u32 = 4;

pub fn workloads() -> Vec<Workload> {
    vec![Workload { family: "spherical_harmonics", variant: "encode degree 4", prepare }]
}

struct EncodeRun {
    sh: SphericalHarmonics,
    dirs: Vec<[f32; 3]>,
    input: TypedBuffer<f32>,
    out: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size) -> yamata::Result<Box<dyn Instance>> {
    let n = size.pick(1 << 16, 1 << 20);
    let dirs = random_dirs(&mut super::rng("spherical_harmonics.encode"), n);
    let flat: Vec<f32> = dirs.iter().flatten().copied().collect();
    Ok(Box::new(EncodeRun {
        sh: SphericalHarmonics::new(device, ShConfig { degree: DEGREE })?,
        input: TypedBuffer::from_slice(device, &flat)?,
        out: TypedBuffer::new(device, n * (DEGREE * DEGREE) as usize)?,
        dirs,
    }))
}

impl EncodeRun {
    fn layout(&self) -> ShLayout {
        self.sh.packed()
    }
}

impl Instance for EncodeRun {
    fn work(&self) -> Work {
        let n = self.dirs.len() as u64;
        let width = f64::from(DEGREE * DEGREE);
        // ~2 flops per output value (a product and a sum of the polynomial).
        Work { items: n, unit: "directions", flops: Some(2.0 * width * n as f64), bytes: (12.0 + 4.0 * width) * n as f64, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let mut rec = Recording::new();
        self.sh.record(&mut rec, device, self.input.buffer(), self.out.buffer(), self.dirs.len() as u32)?;
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        self.run(device)?;
        let out = self.out.read(device)?;
        let (values, _) = compare(&self.dirs, DEGREE, self.layout(), &out);
        Ok(values)
    }
}
