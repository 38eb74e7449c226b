//! `kernels/primitives.wgsl`: fill and axpy.

use yamata_compute::{Device, Recording, Result, Specialization};

use crate::array::ArrayOf;
use crate::entry::{EntryPoint, TypedKernel};
pub use crate::primitives::{AxpyParams, FillParams};
use crate::primitives::{Axpy, Fill};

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
