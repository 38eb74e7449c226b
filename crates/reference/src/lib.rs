//! `reference`: every kernel of `kernels/*.wgsl` in plain Rust, straight from
//! the math — the oracle the conformance suite checks every backend against —
//! and the `cpu` device, which runs the same kernels through the
//! [`yamata_compute::Device`] API by calling that oracle.
//!
//! Two layers, kept apart on purpose:
//! - the **oracle** modules ([`primitives`], [`reduce`], [`scan`],
//!   [`volume_render`]), one per kernel family: functions on slices that
//!   compute in f64 where accuracy matters and return f64 results together with
//!   what a tolerance model needs (lengths, magnitudes, optical depths,
//!   distances to decision thresholds). They know nothing of devices.
//! - the **cpu device** ([`cpu`]): host memory buffers and one Rust function
//!   per entry point, each implementing exactly that entry point's contract
//!   (inputs, outputs, parameter block, grid semantics where observable) by
//!   calling the oracle and storing its results in the kernel's f32/u32
//!   layouts. Kernels still go through `kernelgen`, so a launch is validated
//!   exactly as on a GPU.
//!
//! The oracle is not a fast path: it is written to be obviously right.

pub mod adam;
pub mod cpu;
pub mod hash_grid;
pub mod mlp;
pub mod network;
pub mod loss;
pub mod occupancy;
pub mod primitives;
pub mod ray_march;
pub mod reduce;
pub mod scan;
pub mod spherical_harmonics;
pub mod volume_render;

use std::sync::Arc;

pub use cpu::CpuDevice;

/// The reference devices: always exactly one [`CpuDevice`] (host memory
/// needs no driver, so this never fails; the `Result` matches the other
/// backends' `devices()`).
pub fn devices() -> yamata_compute::Result<Vec<Arc<dyn yamata_compute::Device>>> {
    Ok(vec![Arc::new(CpuDevice::new())])
}
