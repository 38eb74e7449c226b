//! Host-side wrappers of the generic kernels (fill, axpy, sum, exclusive
//! scan): functions that record the dispatches a whole operation needs into a [`Recording`](yamata_compute::Recording).
//! They speak only the device API, so they run on every backend.

pub mod primitives;
pub mod reduce;
pub mod scan;

use yamata_compute::{Device, Kernel, Result, Specialization};
use yamata_kernelgen::KernelSource;

/// Build `entry` of `source` with default specialization.
pub(crate) fn kernel(device: &dyn Device, source: &KernelSource, entry: &str) -> Result<Kernel> {
    device.kernel(source, entry, &Specialization::new())
}
