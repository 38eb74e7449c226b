//! The hash encoding with instant-ngp's grid (L=16, F=2, T=2^19, 16..2048;
//! T=2^15 at the quick size) on a NeRF batch's points: runs of 256 samples
//! 1/512 apart along random rays (at coarse levels a workgroup's tile
//! shares a few cells, which the merged backward sums in workgroup memory).
//! 2^17 points (2^14 quick). Forward (from the f32 table in both shapes,
//! and from its f16 copy), and the backward in each scatter mode (zeroing the gradient
//! table first, as a training step does).

use yamata::{Device, Recording, TypedBuffer};
use yamata_nerf::model::hash_grid::{BackwardMode, ForwardShape, HashGrid, HashGridConfig, TablePrecision};
use yamata_reference::hash_grid::LevelInfo;

use super::{Instance, Limit, Size, Work, Workload};
use crate::cases::hash_grid::{compare_forward_as, device_error, inputs_for, oracle_backward, oracle_levels, positions};
use crate::compare::Comparison;

pub fn workloads() -> Vec<Workload> {
    use ForwardShape::{Points, Quads};
    use TablePrecision::{F16, F32};
    vec![
        Workload { family: "hash_grid", variant: "forward", prepare: |d, s| prepare(d, s, Forward(Points, F32)) },
        Workload { family: "hash_grid", variant: "forward quads", prepare: |d, s| prepare(d, s, Forward(Quads, F32)) },
        Workload { family: "hash_grid", variant: "forward f16 table", prepare: |d, s| prepare(d, s, Forward(Points, F16)) },
        Workload { family: "hash_grid", variant: "backward merged", prepare: |d, s| prepare(d, s, Backward(BackwardMode::Merged)) },
        Workload { family: "hash_grid", variant: "backward atomic", prepare: |d, s| prepare(d, s, Backward(BackwardMode::Atomic)) },
        Workload { family: "hash_grid", variant: "backward per-level", prepare: |d, s| prepare(d, s, Backward(BackwardMode::PerLevel)) },
    ]
}

/// What a workload times: the forward in a shape from a table precision,
/// or the backward (f32 table) in a scatter mode.
#[derive(Clone, Copy)]
enum Pass {
    Forward(ForwardShape, TablePrecision),
    Backward(BackwardMode),
}
use Pass::{Backward, Forward};

const PER_RAY: usize = 256;

struct GridRun {
    grid: HashGrid,
    config: HashGridConfig,
    levels: Vec<LevelInfo>,
    /// `None`: forward only.
    backward: Option<BackwardMode>,
    table: Vec<f32>,
    positions: Vec<f32>,
    d_out: Vec<f32>,
    pos: TypedBuffer<f32>,
    out: TypedBuffer<f32>,
    d: TypedBuffer<f32>,
}

fn prepare(device: &dyn Device, size: Size, pass: Pass) -> yamata::Result<Box<dyn Instance>> {
    let (backward, table_precision) = match pass {
        Forward(_, precision) => (None, precision),
        Backward(mode) => (Some(mode), TablePrecision::F32),
    };
    let config = HashGridConfig { log2_hashmap_size: size.pick(15, 19), table_precision, ..HashGridConfig::default() };
    let mut rng = super::rng("hash_grid");
    let mut grid = HashGrid::new(device, config.clone()).map_err(device_error)?;
    let mut rays = size.pick(1 << 6, 1 << 9);
    // The per-level backward loops over the whole batch in each invocation:
    // where the driver caps loops (llvmpipe, 65535 iterations) the row
    // times the largest power-of-two batch that fits under the cap.
    if let (Backward(BackwardMode::PerLevel), Some(limit)) = (pass, device.info().max_loop_iterations()) {
        while rays > 1 && grid.per_level_loop_iterations(&device.info(), (rays * PER_RAY) as u32) > limit {
            rays /= 2;
        }
    }
    let positions = positions(&mut rng, 0, rays, PER_RAY, 1.0 / 512.0);
    let (table, d_out) = inputs_for(&mut rng, &config, &positions);
    match pass {
        Forward(shape, _) => grid.set_forward_shape(shape),
        Backward(mode) => grid.set_backward_mode(mode),
    }
    grid.write_params(device, &table).map_err(device_error)?;
    let n = positions.len() / 3;
    Ok(Box::new(GridRun {
        levels: oracle_levels(&config)?,
        pos: TypedBuffer::from_slice(device, &positions)?,
        out: TypedBuffer::new(device, n * grid.output_width() as usize)?,
        d: TypedBuffer::from_slice(device, &d_out)?,
        grid,
        config,
        backward,
        table,
        positions,
        d_out,
    }))
}

impl GridRun {
    fn points(&self) -> u32 {
        (self.positions.len() / 3) as u32
    }
}

impl Instance for GridRun {
    fn work(&self) -> Work {
        let n = f64::from(self.points());
        let (levels, features) = (f64::from(self.config.n_levels), f64::from(self.config.n_features_per_level));
        // Per point and level: 8 corners, each a trilinear weight (3
        // multiplies) and F multiply-adds; the corner reads are gathers
        // from a table far larger than any cache at T = 2^19, of 2 bytes
        // a value in f16.
        let flops = n * levels * 8.0 * (3.0 + 2.0 * features);
        let value = match self.config.table_precision {
            TablePrecision::F32 => 4.0,
            TablePrecision::F16 => 2.0,
        };
        let bytes = n * (12.0 + levels * 8.0 * features * value + levels * features * 4.0);
        Work { items: n as u64, unit: "points", flops: Some(flops), bytes, limit: Limit::Memory }
    }

    fn run(&mut self, device: &dyn Device) -> yamata::Result<()> {
        let n = self.points();
        let mut rec = Recording::new();
        match self.backward {
            None => self.grid.record_forward(&mut rec, device, self.pos.buffer(), n, self.out.buffer()).map_err(device_error)?,
            Some(_) => {
                self.grid.record_zero_grads(&mut rec);
                self.grid.record_backward(&mut rec, device, self.pos.buffer(), n, self.d.buffer()).map_err(device_error)?;
            }
        }
        super::submit(device, &rec)
    }

    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison> {
        self.run(device)?;
        let nf = self.config.n_features_per_level as usize;
        match self.backward {
            None => {
                let out = self.out.read(device)?;
                compare_forward_as(&self.levels, nf, &self.table, &self.positions, &out, self.config.table_precision)
            }
            Some(_) => {
                let grads = self.grid.read_grads(device).map_err(device_error)?;
                let (want, bound, _) = oracle_backward(&self.levels, nf, grads.len(), &self.positions, &self.d_out)?;
                let got: Vec<f64> = grads.iter().map(|&v| f64::from(v)).collect();
                Ok(Comparison::new(&got, &want, &bound))
            }
        }
    }
}
