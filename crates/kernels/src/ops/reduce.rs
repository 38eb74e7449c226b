//! `kernels/reduce.wgsl`: sum of an f32 array.

use yamata_compute::{Device, Recording, Result, Specialization};

use crate::array::ArrayOf;
use crate::entry::{EntryPoint, TypedKernel};
pub use crate::reduce::SumParams;
use crate::reduce::Sum as SumEntry;

/// Workgroups the sum uses at most: enough to fill any device, few enough
/// that the one-atomic-per-group tail stays negligible.
pub const MAX_SUM_GROUPS: u32 = 1024;

pub struct Sum {
    kernel: TypedKernel<SumEntry<'static>>,
}

impl Sum {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self { kernel: SumEntry::kernel(device, &Specialization::new())? })
    }

    /// Record `out[0] = sum(input[..n])` (zeroes `out` first).
    pub fn record<'a>(&'a self, rec: &mut Recording<'a>, input: &'a dyn ArrayOf<f32>, out: &'a dyn ArrayOf<f32>, n: u32) {
        rec.fill(out.buffer(), 0);
        self.kernel.dispatch(rec, &SumEntry { sum_in: input, sum_out: out }, &SumParams { n }, [self.groups(n), 1, 1]);
    }

    /// [`Self::record`] in one workgroup, so with one float atomic: the
    /// same bits on every run. With several groups the order of their
    /// atomics follows their timing, and so do the sum's last bits; a sum
    /// whose last bit decides something (the occupancy grid's threshold,
    /// a mean a cell's density is compared with) takes this one. One
    /// group walks all `n` (the kernel's grid-stride loop): for sums of
    /// grid size, run now and then.
    pub fn record_in_order<'a>(&'a self, rec: &mut Recording<'a>, input: &'a dyn ArrayOf<f32>, out: &'a dyn ArrayOf<f32>, n: u32) {
        rec.fill(out.buffer(), 0);
        self.kernel.dispatch(rec, &SumEntry { sum_in: input, sum_out: out }, &SumParams { n }, [1, 1, 1]);
    }

    /// Number of workgroups (and so of float atomics) a sum of `n` uses:
    /// the tolerance model needs it.
    pub fn groups(&self, n: u32) -> u32 {
        yamata_compute::groups_for(u64::from(n), self.workgroup_size(), MAX_SUM_GROUPS)
    }

    pub fn workgroup_size(&self) -> u32 {
        self.kernel.workgroup_size()[0]
    }
}
