//! The occupancy-grid march (`ray_march.march_count` / `.march_write`): rays
//! from all around a box through a 128^3 grid (a ball of occupied cells
//! plus 15% noise; "sparse": 0.1% noise, as a trained grid, cell by cell or
//! leaving empty blocks by the bitfield's mip levels), the count pass and
//! the write pass timed alone; checked
//! as the conformance case checks both passes (counts within one flipped
//! sample, ranges exact, samples within the march's rounding bound).

use yamata::kernels::ray_march::{MarchCount, MarchWrite, Ray};
use yamata::kernels::volume_render::{RayRange, Sample};
use yamata::kernels::{EntryPoint, TypedKernel};
use yamata::{Device, Recording, TypedBuffer};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::ray_march::{check_march, march_inputs_grid, MarchInputs, TestGrid};
use crate::compare::Comparison;

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload { family: "ray_march", variant: "march_count", prepare: |d, s| prepare(d, s, Grid::Dense, false) },
        Workload { family: "ray_march", variant: "march_write", prepare: |d, s| prepare(d, s, Grid::Dense, true) },
        Workload { family: "ray_march", variant: "march_count sparse", prepare: |d, s| prepare(d, s, Grid::Sparse, false) },
        Workload { family: "ray_march", variant: "march_write sparse", prepare: |d, s| prepare(d, s, Grid::Sparse, true) },
        Workload { family: "ray_march", variant: "march_count sparse mips", prepare: |d, s| prepare(d, s, Grid::SparseMips, false) },
        Workload { family: "ray_march", variant: "march_write sparse mips", prepare: |d, s| prepare(d, s, Grid::SparseMips, true) },
    ]
}

#[derive(Clone, Copy)]
enum Grid {
    Dense,
    Sparse,
    SparseMips,
}

impl Grid {
    fn test_grid(self) -> TestGrid {
        match self {
            Grid::Dense => TestGrid { res: 128, cascades: 1, mips: 0, noise: 0.15 },
            Grid::Sparse => TestGrid { mips: 0, ..TestGrid::sparse(128, 1) },
            Grid::SparseMips => TestGrid::sparse(128, 1),
        }
    }
}

struct MarchRun {
    inputs: MarchInputs,
    write: bool,
    count: TypedKernel<MarchCount<'static>>,
    writer: TypedKernel<MarchWrite<'static>>,
    rays: TypedBuffer<Ray>,
    bits: TypedBuffer<u32>,
    counts: TypedBuffer<u32>,
    offsets: TypedBuffer<u32>,
    ranges: TypedBuffer<RayRange>,
    positions: TypedBuffer<f32>,
    directions: TypedBuffer<f32>,
    samples: TypedBuffer<Sample>,
}

fn prepare(device: &dyn Device, size: Size, grid: Grid, write: bool) -> yamata::Result<Box<dyn Instance>> {
    // The sparse grids share their rays and cells: only the march differs.
    let label = if matches!(grid, Grid::Dense) { "bench" } else { "bench sparse" };
    let inputs = march_inputs_grid(label, grid.test_grid(), 0.0, size.pick(1 << 10, 1 << 14), false);
    // The write pass's offsets: the exclusive scan of the oracle's counts
    // (the device's may differ by a flipped sample; the capacity has room).
    let mut offsets = Vec::with_capacity(inputs.rays.len());
    let mut total = 0u32;
    for w in &inputs.want {
        offsets.push(total);
        total += w.len() as u32;
    }
    let cap = inputs.p.capacity as usize;
    let n = inputs.rays.len();
    Ok(Box::new(MarchRun {
        count: MarchCount::kernel(device, &Default::default())?,
        writer: MarchWrite::kernel(device, &Default::default())?,
        rays: TypedBuffer::from_slice(device, &inputs.rays)?,
        bits: TypedBuffer::from_slice(device, &inputs.bits)?,
        counts: TypedBuffer::new(device, n)?,
        offsets: TypedBuffer::from_slice(device, &offsets)?,
        ranges: TypedBuffer::new(device, n)?,
        positions: TypedBuffer::new(device, 3 * cap)?,
        directions: TypedBuffer::new(device, 3 * cap)?,
        samples: TypedBuffer::new(device, cap)?,
        inputs,
        write,
    }))
}

impl Instance for MarchRun {
    fn work(&self) -> Work {
        let (rays, samples) = (self.inputs.rays.len() as f64, self.inputs.total as f64);
        // A ray is 48 bytes in; the count writes 4, the write a range (8)
        // and per sample 6 + 3 + 3 floats.
        let bytes = if self.write { rays * (48.0 + 4.0 + 8.0) + samples * 48.0 } else { rays * 52.0 };
        Work { items: self.inputs.rays.len() as u64, unit: "rays", flops: None, bytes, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let n = self.inputs.rays.len() as u64;
        let mut rec = Recording::new();
        if self.write {
            let bindings = MarchWrite {
                march_rays: &self.rays,
                march_bits: &self.bits,
                mw_offsets: &self.offsets,
                mw_ranges: &self.ranges,
                mw_positions: &self.positions,
                mw_directions: &self.directions,
                mw_samples: &self.samples,
            };
            self.writer.dispatch_items(&mut rec, device, &bindings, &self.inputs.p, n);
        } else {
            let bindings = MarchCount { march_rays: &self.rays, march_bits: &self.bits, mc_counts: &self.counts };
            self.count.dispatch_items(&mut rec, device, &bindings, &self.inputs.p, n);
        }
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        // Both passes, as the case runs them (the write reads the count's
        // offsets), on these inputs.
        let c = check_march(device, &self.inputs)?;
        Ok(if self.write { c.ranges.merge(c.samples) } else { c.counts })
    }
}
