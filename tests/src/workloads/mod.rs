//! Bench workloads: each kernel the NeRF uses, on representative inputs of
//! a given size, as `yamata bench` and the criterion benches time it, and
//! checked against the f64 oracle **on the same inputs** with the bounds of
//! the conformance cases (the same compare functions: a bound is derived
//! once, in [`crate::tolerance`], and used by both).
//!
//! A [`Workload`] is a value (family, variant, how to prepare it); its
//! [`Instance`] owns the device buffers, so timing is `run` in a loop and
//! accuracy is `check`, which restores any state `run` mutates (Adam's
//! moments, accumulated gradients) before its own run.

mod adam;
mod hash_grid;
mod loss;
mod march;
mod mlp;
mod occupancy;
mod reduce;
mod scan;
mod spherical_harmonics;
mod volume_render;

use yamata::{Device, Recording, SubmitOptions};

use crate::compare::Comparison;

/// Which size a workload is prepared at: `Quick` for CI (`yamata bench
/// --quick`, seconds on a CPU driver), `Full` for measurements.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    Quick,
    Full,
}

impl Size {
    pub fn pick<T>(self, quick: T, full: T) -> T {
        match self {
            Size::Quick => quick,
            Size::Full => full,
        }
    }
}

/// The machine limit that bounds a kernel: arithmetic (sgemm GFLOP/s) or
/// memory traffic (copy GB/s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Limit {
    Compute,
    Memory,
}

/// What one `run` does, for throughput and the fraction of the limit.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Work {
    /// Items processed per run (points, rows, rays, samples, floats).
    pub items: u64,
    pub unit: &'static str,
    /// Floating-point operations per run (multiply-add = 2), where the
    /// kernel's cost is arithmetic.
    pub flops: Option<f64>,
    /// Bytes per run that must cross memory at least once (inputs read and
    /// outputs written once each): the kernel's memory traffic lower bound.
    pub bytes: f64,
    /// The limit that binds it on a CPU device.
    pub limit: Limit,
}

/// A workload prepared on one device.
pub trait Instance {
    fn work(&self) -> Work;
    /// One timed execution: record, submit, wait.
    fn run(&mut self, device: &dyn Device) -> yamata::Result<()>;
    /// Restore the inputs `run` changes, run once, and compare every output
    /// with the oracle on these inputs under the conformance bounds.
    fn check(&mut self, device: &dyn Device) -> yamata::Result<Comparison>;
}

/// One kernel (or kernel variant) to bench.
pub struct Workload {
    /// The kernel family (`kernels/FAMILY.wgsl`): the report's table.
    pub family: &'static str,
    /// The variant: the report's row label within the family.
    pub variant: &'static str,
    pub prepare: fn(&dyn Device, Size) -> yamata::Result<Box<dyn Instance>>,
}

impl Workload {
    /// `family variant`, the workload's id in the report and in criterion.
    pub fn id(&self) -> String {
        format!("{} {}", self.family, self.variant)
    }
}

/// Every workload at `size`, in report order (the quick size leaves out
/// the MLP's widths 32 and 128: each is four more kernel builds).
pub fn all(size: Size) -> Vec<Workload> {
    let mut w = Vec::new();
    w.extend(hash_grid::workloads());
    w.extend(spherical_harmonics::workloads());
    w.extend(mlp::workloads().into_iter().filter(|m| size == Size::Full || m.variant.contains("w64 ")));
    w.extend(volume_render::workloads());
    w.extend(march::workloads());
    w.extend(occupancy::workloads());
    w.extend(loss::workloads());
    w.extend(adam::workloads());
    w.extend(scan::workloads());
    w.extend(reduce::workloads());
    w
}

/// Submit `rec` and wait (the shape of every `run`).
fn submit(device: &dyn Device, rec: &Recording) -> yamata::Result<()> {
    rec.submit(device, SubmitOptions::default()).map(|_| ())
}

/// Deterministic inputs for workload `name` (the conformance suite's seeding).
fn rng(name: &str) -> rand_pcg::Pcg64 {
    crate::inputs::rng(&format!("bench.{name}"))
}
