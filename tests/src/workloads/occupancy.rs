//! The occupancy grid's update (`occupancy.splat_max` then `.decay`), as a
//! training step runs it every 16 steps: the densities of one sample per
//! cell of a 128^3 grid (64^3 quick) max-splatted into it, then the decay.

use yamata::kernels::occupancy::{Decay, SplatMax};
use yamata::kernels::{EntryPoint, TypedKernel};
use yamata::{Device, Recording, TypedBuffer};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::occupancy::{check_update, update_inputs, UpdateInputs};
use crate::compare::Comparison;

pub fn workloads() -> Vec<Workload> {
    vec![Workload { family: "occupancy", variant: "update (splat_max + decay)", prepare }]
}

struct UpdateRun {
    inputs: UpdateInputs,
    splat: TypedKernel<SplatMax<'static>>,
    decay: TypedKernel<Decay<'static>>,
    cells: TypedBuffer<u32>,
    sigma: TypedBuffer<f32>,
    tmp: TypedBuffer<u32>,
    grid: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size) -> yamata::Result<Box<dyn Instance>> {
    let cells = size.pick(64usize, 128).pow(3);
    let inputs = update_inputs(cells, cells, false);
    Ok(Box::new(UpdateRun {
        splat: SplatMax::kernel(device, &Default::default())?,
        decay: Decay::kernel(device, &Default::default())?,
        cells: TypedBuffer::from_slice(device, &inputs.sample_cells)?,
        sigma: TypedBuffer::from_slice(device, &inputs.sigma)?,
        tmp: TypedBuffer::from_slice(device, &inputs.tmp0)?,
        grid: TypedBuffer::from_slice(device, &inputs.grid0)?,
        inputs,
    }))
}

impl Instance for UpdateRun {
    fn work(&self) -> Work {
        let (n, cells) = (self.inputs.sigma.len() as f64, self.inputs.grid0.len() as f64);
        // Per sample a cell index and a density in, an atomic max on the
        // cell; per cell tmp and grid read, grid written, tmp cleared.
        Work { items: self.inputs.grid0.len() as u64, unit: "cells", flops: Some(n + 2.0 * cells), bytes: 12.0 * n + 16.0 * cells, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let (n, cells) = (self.inputs.sigma.len() as u64, self.inputs.grid0.len() as u64);
        let mut rec = Recording::new();
        let splat = SplatMax { sm_cells: &self.cells, sm_sigma: &self.sigma, sm_tmp: &self.tmp };
        self.splat.dispatch_items(&mut rec, device, &splat, &self.inputs.p, n);
        self.decay.dispatch_items(&mut rec, device, &Decay { dc_tmp: &self.tmp, dc_grid: &self.grid }, &self.inputs.pd, cells);
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        let [splat, decay] = check_update(device, &self.inputs)?;
        Ok(splat.merge(decay))
    }
}
