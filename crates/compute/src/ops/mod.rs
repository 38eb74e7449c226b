//! Host-side wrappers of the kernels in `kernels/`: typed parameter blocks
//! (the `#[repr(C)]` twins of the WGSL structs) and functions that record the
//! dispatches a whole operation needs into a [`Recording`](crate::Recording).
//! They speak only the device API, so they run on every backend.

pub mod primitives;
pub mod reduce;
pub mod scan;
pub mod volume_render;

use crate::{Device, Kernel, Result, Specialization};
use yamata_kernelgen::KernelSource;

/// Build `entry` of `source` with default specialization.
pub(crate) fn kernel(device: &dyn Device, source: &KernelSource, entry: &str) -> Result<Kernel> {
    device.kernel(source, entry, &Specialization::new())
}
