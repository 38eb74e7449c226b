//! The fully fused MLP (I=32, 2 hidden layers, O=16, ReLU) at widths 32, 64
//! and 128, tiled against the naive one-row-per-invocation kernel: inference
//! (`forward`) and a training pass (`train`: zero the weight gradients,
//! training forward, backward with dL/dx). Flops: 2 I O per layer per row
//! forward; the backward adds twice that (dL/dW and dL/dx), so a training
//! pass counts 3x.
//!
//! Accuracy: the timed launch's outputs, every row of the batch (a grid or
//! a driver's loop limit that leaves rows out shows there); and the first
//! [`CHECK_ROWS`] rows of the same batch through every pass (inference,
//! training forward and record, backward): the weight-gradient bounds cost
//! O(rows x weights) in f64, minutes at 2^16 rows and width 128.

use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::model::mlp::{Mlp, MlpConfig, MlpKind, StoragePrecision, TileShape};
use yamata_reference::mlp::{MlpShape, OutputActivation};

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::mlp::{compare_backward, compare_forward, config, device_error, Problem, Run};
use crate::compare::Comparison;

/// Rows of the batch the accuracy check covers.
pub const CHECK_ROWS: usize = 1024;

macro_rules! mlp_workloads {
    ($($variant:literal => $width:literal, $kind:ident, $train:literal, $weights:ident $(, $shape:ident)?;)*) => {
        vec![$(Workload {
            family: "mlp",
            variant: $variant,
            prepare: |d, s| {
                let shape: Option<TileShape> = None $(.or(Some(TileShape::$shape)))?;
                prepare(d, s, $width, MlpKind::$kind, $train, StoragePrecision::$weights, shape)
            },
        }),*]
    };
}

pub fn workloads() -> Vec<Workload> {
    mlp_workloads! {
        "forward w32 tiled" => 32, FullyFusedMLP, false, F32;
        "forward w32 naive" => 32, NaiveMLP, false, F32;
        "forward w64 tiled" => 64, FullyFusedMLP, false, F32;
        "forward w64 naive" => 64, NaiveMLP, false, F32;
        "forward w128 tiled" => 128, FullyFusedMLP, false, F32;
        "forward w128 naive" => 128, NaiveMLP, false, F32;
        "train w32 tiled" => 32, FullyFusedMLP, true, F32;
        "train w32 naive" => 32, NaiveMLP, true, F32;
        "train w64 tiled" => 64, FullyFusedMLP, true, F32;
        "train w64 naive" => 64, NaiveMLP, true, F32;
        "train w128 tiled" => 128, FullyFusedMLP, true, F32;
        "train w128 naive" => 128, NaiveMLP, true, F32;
        // The f16 weights (weight_precision: f16), the training shape.
        "forward w64 tiled f16" => 64, FullyFusedMLP, false, F16;
        "train w64 tiled f16" => 64, FullyFusedMLP, true, F16;
        // The wide shape (forward_wide, backward_wide), whatever the
        // device's choice (the reduction stays the device's).
        "forward w32 wide" => 32, FullyFusedMLP, false, F32, Wide;
        "forward w64 wide" => 64, FullyFusedMLP, false, F32, Wide;
        "forward w128 wide" => 128, FullyFusedMLP, false, F32, Wide;
        "train w32 wide" => 32, FullyFusedMLP, true, F32, Wide;
        "train w64 wide" => 64, FullyFusedMLP, true, F32, Wide;
        "train w128 wide" => 128, FullyFusedMLP, true, F32, Wide;
    }
}

struct MlpRun {
    mlp: Mlp,
    problem: Problem,
    train: bool,
    forward_flops_per_row: f64,
    x: TypedBuffer<f32>,
    dy: TypedBuffer<f32>,
    y: TypedBuffer<f32>,
    dx: TypedBuffer<f32>,
}

fn prepare(
    device: &dyn Device,
    size: Size,
    width: usize,
    kind: MlpKind,
    train: bool,
    weights: StoragePrecision,
    tile_shape: Option<TileShape>,
) -> yamata::Result<Box<dyn Instance>> {
    let shape = MlpShape { input: 32, width, hidden_layers: 2, output: 16, activation: OutputActivation::None };
    // 2^14 rows fill any CPU device's cores many times over (a training
    // pass at width 128 is ~30 s of lavapipe); the naive backward does one
    // float atomic per weight per row, so its training pass runs 2^12.
    let rows = match (size, kind, train) {
        (Size::Quick, ..) => 1 << 11,
        (Size::Full, MlpKind::NaiveMLP, true) => 1 << 12,
        (Size::Full, ..) => 1 << 14,
    };
    let problem = Problem::random("bench.mlp", shape, rows, 1.0);
    let cfg = MlpConfig { weight_precision: weights, ..config(&problem.shape, kind) };
    let mut mlp = Mlp::new(device, &cfg, rows as u32).map_err(device_error)?;
    if let Some(tile) = tile_shape {
        let backward = if train { tile } else { mlp.variant().backward };
        mlp.set_shapes(device, tile, backward).map_err(device_error)?;
    }
    mlp.set_params(device, &problem.weights).map_err(device_error)?;
    Ok(Box::new(MlpRun {
        forward_flops_per_row: cfg.forward_flops_per_row() as f64,
        x: TypedBuffer::from_slice(device, &problem.x)?,
        dy: TypedBuffer::from_slice(device, &problem.dy)?,
        y: TypedBuffer::new(device, rows * shape.output)?,
        dx: TypedBuffer::new(device, rows * shape.input)?,
        mlp,
        problem,
        train,
    }))
}

impl MlpRun {
    fn record<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, rows: u32) -> yamata::Result<()> {
        if self.train {
            self.mlp.record_zero_grads(rec);
            self.mlp.record_forward(rec, device, self.x.buffer(), rows, self.y.buffer()).map_err(device_error)?;
            self.mlp
                .record_backward(rec, device, self.x.buffer(), rows, self.dy.buffer(), Some(self.dx.buffer()))
                .map_err(device_error)
        } else {
            self.mlp.record_inference(rec, device, self.x.buffer(), rows, self.y.buffer()).map_err(device_error)
        }
    }
}

impl Instance for MlpRun {
    fn work(&self) -> Work {
        let rows = self.problem.n as f64;
        let flops = self.forward_flops_per_row * rows * if self.train { 3.0 } else { 1.0 };
        let s = &self.problem.shape;
        let bytes = 4.0 * rows * (s.input + s.output) as f64 * if self.train { 2.0 } else { 1.0 };
        Work { items: self.problem.n as u64, unit: "rows", flops: Some(flops), bytes, limit: Limit::Compute }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let mut rec = Recording::new();
        self.record(&mut rec, device, self.problem.n as u32)?;
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        // The last timed launch's outputs, every row (the training
        // forward's, or the inference's).
        let whole = Run {
            y_inference: self.y.read(device)?[..self.problem.n * self.problem.shape.output].to_vec(),
            y_train: Vec::new(),
            record: Vec::new(),
            grads: Vec::new(),
            d_input: Vec::new(),
            half_weights: !self.mlp.config().weight_precision.is_f32(),
        };
        let (whole_outputs, _, _) = compare_forward(&self.problem, &whole);
        // The first CHECK_ROWS rows of the same batch, through every pass
        // the comparisons read (inference, training forward and record,
        // backward).
        let n = self.problem.n.min(CHECK_ROWS);
        let s = self.problem.shape;
        let prefix = Problem {
            shape: s,
            weights: self.problem.weights.clone(),
            x: self.problem.x[..n * s.input].to_vec(),
            dy: self.problem.dy[..n * s.output].to_vec(),
            n,
        };
        let y_inference = TypedBuffer::<f32>::new(device, n * s.output)?;
        let mut rec = Recording::new();
        self.mlp.record_zero_grads(&mut rec);
        self.mlp.record_inference(&mut rec, device, self.x.buffer(), n as u32, y_inference.buffer()).map_err(device_error)?;
        self.mlp.record_forward(&mut rec, device, self.x.buffer(), n as u32, self.y.buffer()).map_err(device_error)?;
        self.mlp
            .record_backward(&mut rec, device, self.x.buffer(), n as u32, self.dy.buffer(), Some(self.dx.buffer()))
            .map_err(device_error)?;
        super::submit(device, &rec)?;
        let record = self.mlp.read_record(device, n).map_err(device_error)?;
        let run = Run {
            y_inference: y_inference.read(device)?,
            y_train: self.y.read(device)?[..n * s.output].to_vec(),
            record,
            grads: self.mlp.grads(device).map_err(device_error)?,
            d_input: self.dx.read(device)?[..n * s.input].to_vec(),
            half_weights: !self.mlp.config().weight_precision.is_f32(),
        };
        let (outputs, records, _) = compare_forward(&prefix, &run);
        let outputs = whole_outputs.merge(outputs);
        if !self.train {
            return Ok(outputs);
        }
        // One weight-gradient slice: the default (atomic) reduction.
        let b = compare_backward(&prefix, &run, 1);
        Ok(outputs.merge(records).merge(b.dw).merge(b.dx))
    }
}
