//! `adam.update`: one step of the two groups a NeRF trains, the MLP weights
//! (dense, weight decay) and the hash table (sparse: a third of the
//! gradients zero, those entries skipped), from random state; and the same
//! with the hash table's binary16 copy kept (`update_half`, the f16
//! storage). Each in the device's shape ([`UpdateShape::for_device`]:
//! whole blocks on PoCL, quads on llvmpipe), the first also guarded and in
//! quads, to compare.

use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::model::adam::{Adam, UpdateShape};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::adam::{compare_step, params_at, random_state, read_state, set_moments, two_groups_with, Buffers, State};
use crate::compare::Comparison;

pub fn workloads() -> Vec<Workload> {
    vec![
        Workload { family: "adam", variant: "step dense+sparse", prepare: |d, s| prepare(d, s, false, None) },
        Workload {
            family: "adam",
            variant: "step dense+sparse, guarded",
            prepare: |d, s| prepare(d, s, false, Some(UpdateShape::Guarded)),
        },
        Workload {
            family: "adam",
            variant: "step dense+sparse, quads",
            prepare: |d, s| prepare(d, s, false, Some(UpdateShape::Quads)),
        },
        Workload { family: "adam", variant: "step dense+sparse, f16 table copy", prepare: |d, s| prepare(d, s, true, None) },
    ]
}

/// The step count `check` compares at (any t > 1 exercises the bias correction).
const CHECK_STEP: u64 = 2;

struct StepRun {
    adam: Adam,
    states: [State; 2],
    buffers: [Buffers; 2],
    /// Each group's gradient as drawn: a step clears the gradients it
    /// used, so every timed step first copies these back on the device
    /// (otherwise every step after the first would skip the whole sparse
    /// group and measure only its reads of zeros).
    pristine: [TypedBuffer<f32>; 2],
    /// The sparse group's binary16 copy, when kept.
    copy: Option<TypedBuffer<u32>>,
}

fn prepare(device: &dyn Device, size: Size, half: bool, shape: Option<UpdateShape>) -> yamata::Result<Box<dyn Instance>> {
    let mut rng = super::rng("adam.step");
    let states = [random_state(&mut rng, size.pick(1 << 12, 1 << 14)), random_state(&mut rng, size.pick(1 << 16, 1 << 22))];
    let copy = if half { Some(TypedBuffer::from_slice(device, &yamata_reference::primitives::pack_half(&states[1].param))?) } else { None };
    let (adam, buffers) = two_groups_with(device, &states, [None, copy.as_ref()], shape.unwrap_or(UpdateShape::for_device(device.info())))?;
    let pristine = [TypedBuffer::from_slice(device, &states[0].grad)?, TypedBuffer::from_slice(device, &states[1].grad)?];
    Ok(Box::new(StepRun { adam, states, buffers, pristine, copy }))
}

impl Instance for StepRun {
    fn work(&self) -> Work {
        let n: usize = self.states.iter().map(|s| s.param.len()).sum();
        // The gradient copy-back reads and writes 4 bytes a parameter. The
        // step then reads grad, param, m, v and writes param, m, v and the
        // cleared grad (32 bytes) for every updated parameter; the sparse
        // group skips an element whose gradient is 0 after reading it.
        let skipped = self.states[1].grad.iter().filter(|g| **g == 0.0).count();
        let updated = n - skipped;
        // With the copy: 4 bytes written per pair with a changed element
        // (about every pair at a third zeros: counted for every pair).
        let copy = self.copy.as_ref().map_or(0.0, |c| 4.0 * c.len() as f64);
        let bytes = 8.0 * n as f64 + 32.0 * updated as f64 + 4.0 * skipped as f64 + copy;
        Work { items: n as u64, unit: "params", flops: Some(12.0 * updated as f64), bytes, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let mut rec = Recording::new();
        for (buffers, pristine) in self.buffers.iter().zip(&self.pristine) {
            rec.copy(pristine.buffer(), buffers.grad.buffer(), pristine.buffer().size());
        }
        self.adam.record_step(&mut rec, device);
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        for (i, s) in self.states.iter().enumerate() {
            self.buffers[i].param.write(device, &s.param)?;
            self.buffers[i].grad.write(device, &s.grad)?;
            set_moments(device, &self.adam, i, s)?;
        }
        self.adam.set_step(CHECK_STEP);
        let mut rec = Recording::new();
        let t = self.adam.record_step(&mut rec, device);
        super::submit(device, &rec)?;
        let mut all = Comparison::default();
        for (i, before) in self.states.iter().enumerate() {
            let after = read_state(device, &self.adam, i, &self.buffers[i])?;
            let p = params_at(&self.adam, i, t, self.adam.learning_rate())?;
            let (values, cleared) = compare_step(&p, before, &after);
            all = all.merge(values).merge(cleared);
        }
        Ok(all)
    }
}
