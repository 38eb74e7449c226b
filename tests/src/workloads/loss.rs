//! `loss.loss` (Huber, delta 0.1) over N rays x 3 channels in the renderer's
//! strided layout (prediction rows of 8 floats, gradient rows of 4): the
//! gradient and the loss reduced on the device.

use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::model::loss::{Loss, LossBatch, LossConfig};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::loss::{compare, Batch, DeviceRun};
use crate::compare::Comparison;

const CONFIG: LossConfig = LossConfig::Huber { delta: 0.1 };

pub fn workloads() -> Vec<Workload> {
    vec![Workload { family: "loss", variant: "huber", prepare }]
}

struct LossRun {
    loss: Loss,
    batch: Batch,
    pred: TypedBuffer<f32>,
    target: TypedBuffer<f32>,
    grad: TypedBuffer<f32>,
    out: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size) -> yamata::Result<Box<dyn Instance>> {
    let rays = size.pick(1 << 14, 1 << 18);
    let batch = Batch::random(&mut super::rng("loss.huber"), rays, 3, 0.4);
    Ok(Box::new(LossRun {
        loss: Loss::new(device, CONFIG)?,
        pred: TypedBuffer::from_slice(device, &batch.pred)?,
        target: TypedBuffer::from_slice(device, &batch.target)?,
        grad: TypedBuffer::from_slice(device, &vec![f32::NAN; batch.n_rows * batch.grad_stride])?,
        out: TypedBuffer::new(device, 1)?,
        batch,
    }))
}

impl Instance for LossRun {
    fn work(&self) -> Work {
        let (n, c) = (self.batch.n_rows as f64, self.batch.channels as f64);
        // Read prediction and target, write the gradient, per element.
        Work { items: self.batch.n_rows as u64, unit: "rays", flops: Some(6.0 * n * c), bytes: 12.0 * n * c, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let b = &self.batch;
        let batch = LossBatch {
            pred: self.pred.buffer(),
            pred_stride: b.pred_stride as u32,
            target: self.target.buffer(),
            weight: None,
            grad: self.grad.buffer(),
            grad_stride: b.grad_stride as u32,
            n_rows: b.n_rows as u32,
            channels: b.channels as u32,
        };
        let mut rec = Recording::new();
        self.loss.record(&mut rec, &batch, self.out.buffer())?;
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        // Poison the gradient again: `compare` checks the floats outside
        // the channels stay untouched.
        self.grad.write(device, &vec![f32::NAN; self.batch.n_rows * self.batch.grad_stride])?;
        self.run(device)?;
        let elements = (self.batch.n_rows * self.batch.channels) as u32;
        let run = DeviceRun {
            grad: self.grad.read(device)?,
            loss: self.out.read(device)?[0],
            groups: self.loss.groups(elements),
            workgroup: self.loss.workgroup_size(),
        };
        let (grad, value, untouched) = compare(CONFIG, &self.batch, &run);
        Ok(grad.merge(value).merge(untouched))
    }
}
