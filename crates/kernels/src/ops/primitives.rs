//! `kernels/primitives.wgsl`: fill, axpy, and the packing into binary16 pairs.

use yamata_compute::{Device, Recording, Result, Specialization};

use crate::array::ArrayOf;
use crate::entry::{EntryPoint, TypedKernel};
pub use crate::primitives::{AxpyParams, FillParams, PackHalfParams};
use crate::primitives::{Axpy, Fill, PackHalf};

/// The element-wise kernels, built once per device.
pub struct Primitives {
    fill: TypedKernel<Fill<'static>>,
    axpy: TypedKernel<Axpy<'static>>,
}

impl Primitives {
    pub fn new(device: &dyn Device) -> Result<Self> {
        let spec = Specialization::new();
        Ok(Self { fill: Fill::kernel(device, &spec)?, axpy: Axpy::kernel(device, &spec)? })
    }

    /// `out[i] = value` for i < n.
    pub fn fill<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, out: &'a dyn ArrayOf<f32>, n: u32, value: f32) {
        self.fill.dispatch_items(rec, device, &Fill { fill_out: out }, &FillParams { n, value }, u64::from(n));
    }

    /// `y[i] = a * x[i] + y[i]` for i < n.
    pub fn axpy<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        a: f32,
        x: &'a dyn ArrayOf<f32>,
        y: &'a dyn ArrayOf<f32>,
        n: u32,
    ) {
        self.axpy.dispatch_items(rec, device, &Axpy { axpy_x: x, axpy_y: y }, &AxpyParams { n, a }, u64::from(n));
    }
}

/// `kernels/primitives.wgsl`'s `pack_half`: an f32 array into the binary16
/// pairs the f16 storage's kernels read.
pub struct HalfPacker {
    kernel: TypedKernel<PackHalf<'static>>,
}

impl HalfPacker {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self { kernel: PackHalf::kernel(device, &Specialization::new())? })
    }

    /// `dst[i]` = the halves of `src[2i]` (low 16 bits) and `src[2i + 1]`
    /// (high), for the first `n` floats of `src` (`dst` holds `ceil(n / 2)`).
    pub fn record<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, src: &'a dyn ArrayOf<f32>, dst: &'a dyn ArrayOf<u32>, n: u32) {
        let pairs = u64::from(n).div_ceil(2);
        self.kernel.dispatch_items(rec, device, &PackHalf { pack_src: src, pack_dst: dst }, &PackHalfParams { n, pad: 0 }, pairs);
    }
}
