//! Compositing (`volume_render.forward` / `.backward`, eq. 1-3 of the
//! seed's volume-rendering slides and their analytic gradient) over packed
//! rays of random length: densities over six decades, a tenth empty
//! samples, early termination at T < 1e-4 as in training.

use yamata::kernels::volume_render::RayResult;
use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::render::{composite, composite_backward, CompositeGrads, Compositor, PackedRays};
use yamata_reference::volume_render::OutputGradient;

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::volume_render::{compare_backward, compare_forward, random_batch, DeviceRun, Rays};
use crate::compare::Comparison;

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload { family: "volume_render", variant: "forward", prepare: |d, s| prepare(d, s, false) },
        Workload { family: "volume_render", variant: "backward", prepare: |d, s| prepare(d, s, true) },
    ]
}

struct CompositeRun {
    compositor: Compositor,
    rays: Rays,
    grads: Vec<OutputGradient>,
    backward: bool,
    samples: TypedBuffer<yamata::kernels::volume_render::Sample>,
    ranges: TypedBuffer<[u32; 2]>,
    background: TypedBuffer<f32>,
    results: TypedBuffer<RayResult>,
    d_results: TypedBuffer<[f32; 4]>,
    d_samples: TypedBuffer<[f32; 4]>,
    d_background: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size, backward: bool) -> yamata::Result<Box<dyn Instance>> {
    let (rays, grads) = random_batch("bench.volume_render", size.pick(1 << 10, 1 << 14), size.pick(64, 160));
    let g: Vec<[f32; 4]> = grads.iter().map(|g| [g.color[0] as f32, g.color[1] as f32, g.color[2] as f32, g.opacity as f32]).collect();
    Ok(Box::new(CompositeRun {
        compositor: Compositor::new(device)?,
        samples: TypedBuffer::from_slice(device, &rays.samples)?,
        ranges: TypedBuffer::from_slice(device, &rays.ranges)?,
        background: TypedBuffer::from_slice(device, &rays.background)?,
        results: TypedBuffer::new(device, rays.len())?,
        d_results: TypedBuffer::from_slice(device, &g)?,
        d_samples: TypedBuffer::new(device, rays.samples.len().max(1))?,
        d_background: TypedBuffer::new(device, 3 * rays.len())?,
        rays,
        grads,
        backward,
    }))
}

impl Instance for CompositeRun {
    fn work(&self) -> Work {
        let (n_rays, n_samples) = (self.rays.len() as f64, self.rays.samples.len() as f64);
        // A sample is 6 floats in; a ray writes an 8-float result; the
        // backward reads both again and writes 4 floats per sample.
        let (bytes, flops) = if self.backward {
            (n_samples * (24.0 + 16.0) + n_rays * (32.0 + 16.0 + 12.0), n_samples * 40.0)
        } else {
            (n_samples * 24.0 + n_rays * 32.0, n_samples * 20.0)
        };
        Work { items: self.rays.samples.len() as u64, unit: "samples", flops: Some(flops), bytes, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let batch = PackedRays {
            samples: self.samples.buffer(),
            ranges: self.ranges.buffer(),
            background: self.background.buffer(),
            n_rays: self.rays.len() as u32,
            min_transmittance: self.rays.min_transmittance,
        };
        let mut rec = Recording::new();
        if self.backward {
            // The backward reads the forward's results; timed alone, as a
            // training step runs it after the loss.
            composite_backward(
                &mut rec,
                device,
                &self.compositor,
                &batch,
                self.results.buffer(),
                &CompositeGrads {
                    d_results: self.d_results.buffer(),
                    d_samples: self.d_samples.buffer(),
                    d_background: self.d_background.buffer(),
                },
            );
        } else {
            composite(&mut rec, device, &self.compositor, &batch, self.results.buffer());
        }
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        if self.backward {
            // The forward state the backward reads.
            self.backward = false;
            let forward = self.run(device);
            self.backward = true;
            forward?;
        }
        self.run(device)?;
        let run = DeviceRun {
            results: self.results.read(device)?,
            grad_samples: if self.backward { self.d_samples.read(device)? } else { Vec::new() },
            grad_background: if self.backward { self.d_background.read(device)? } else { Vec::new() },
        };
        if self.backward {
            let [sigma, color] = compare_backward(&self.rays, &self.grads, &run);
            Ok(sigma.merge(color))
        } else {
            let ([color, opacity, depth, used], _) = compare_forward(&self.rays, &run.results);
            Ok(color.merge(opacity).merge(depth).merge(used))
        }
    }
}
