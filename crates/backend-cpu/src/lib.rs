//! `backend-cpu`: the `cpu` backend. One device, [`CpuDevice`], that runs
//! every entry point of `kernels/*.wgsl` through the
//! [`yamata_compute::Device`] API as plain Rust: each implementation decodes
//! the launch, calls the f64 oracle of `yamata-reference` and stores its
//! results in the kernel's f32/u32 layouts. It needs no driver, so it is
//! always built and always there; it is what a machine without GPU drivers
//! trains on.
//!
//! Modules:
//! - [`device`]: [`CpuHal`] (`impl hal::Device`: host buffers, which Rust
//!   implementation a kernel runs, planning every command of a submission
//!   before any runs, the submit loop) and [`CpuDevice`], the core's
//!   `CoreDevice` over it (validation, ownership, the kernel cache and
//!   timestamp reports are the core's);
//! - `memory`: host-memory buffers and the per-dispatch typed views of them;
//! - `entries`: the table of implementations, each registered against the
//!   typed declaration (`yamata_kernels`'s `EntryDecl`) it was written for,
//!   and the planning/running of the small
//!   families (primitives, reduce, scan, volume_render); one module per
//!   larger family: `mlp_entries`, `hash_grid_entries`, `network_entries`,
//!   `sh_loss_adam_entries`, `march_entries` (ray_march and occupancy);
//! - `parallel`: how one dispatch's items are spread over the cores, with
//!   results that do not depend on the number of threads.

pub mod device;
mod entries;
mod hash_grid_entries;
mod march_entries;
mod memory;
mod mlp_entries;
mod network_entries;
mod parallel;
mod sh_loss_adam_entries;

use std::sync::Arc;

pub use device::{device, CpuDevice, CpuHal, DEVICE_NAME};
pub use entries::CpuKernel;
pub use memory::HostBuffer;

/// The cpu backend's devices: always exactly one [`CpuDevice`] (host memory
/// needs no driver, so this never fails; the `Result` matches the other
/// backends' `devices()`).
pub fn devices() -> yamata_compute::Result<Vec<Arc<dyn yamata_compute::Device>>> {
    Ok(vec![Arc::new(device())])
}
