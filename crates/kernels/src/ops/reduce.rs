//! `kernels/reduce.wgsl`: sum of an f32 array.

use yamata_kernelgen::families::REDUCE;

use yamata_compute::{Buffer, Device, Kernel, Recording, Result};

pub use crate::reduce::{SumParams};

/// Workgroups the sum uses at most: enough to fill any device, few enough
/// that the one-atomic-per-group tail stays negligible.
pub const MAX_SUM_GROUPS: u32 = 1024;

pub struct Sum {
    kernel: Kernel,
}

impl Sum {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self { kernel: super::kernel(device, &REDUCE, "sum")? })
    }

    /// Record `out[0] = sum(input[..n])` (zeroes `out` first).
    pub fn record<'a>(&'a self, rec: &mut Recording<'a>, input: &'a Buffer, out: &'a Buffer, n: u32) {
        let wg = self.kernel.workgroup_size()[0];
        let groups = yamata_compute::groups_for(u64::from(n), wg, MAX_SUM_GROUPS);
        rec.fill(out, 0);
        rec.dispatch(&self.kernel, &[input, out], &SumParams { n }, [groups, 1, 1]);
    }

    /// Number of workgroups (and so of float atomics) a sum of `n` uses:
    /// the tolerance model needs it.
    pub fn groups(&self, n: u32) -> u32 {
        yamata_compute::groups_for(u64::from(n), self.kernel.workgroup_size()[0], MAX_SUM_GROUPS)
    }

    pub fn workgroup_size(&self) -> u32 {
        self.kernel.workgroup_size()[0]
    }
}
