//! `kernels/primitives.wgsl`: fill and axpy.

use yamata_kernelgen::families::PRIMITIVES;

use yamata_compute::{Buffer, Device, Kernel, Recording, Result};

pub use crate::primitives::{FillParams, AxpyParams};

/// The element-wise kernels, built once per device.
pub struct Primitives {
    fill: Kernel,
    axpy: Kernel,
}

impl Primitives {
    pub fn new(device: &dyn Device) -> Result<Self> {
        Ok(Self {
            fill: super::kernel(device, &PRIMITIVES, "fill")?,
            axpy: super::kernel(device, &PRIMITIVES, "axpy")?,
        })
    }

    /// `out[i] = value` for i < n (f32 elements).
    pub fn fill<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, out: &'a Buffer, n: u32, value: f32) {
        rec.dispatch_items(device, &self.fill, &[out], &FillParams { n, value }, u64::from(n));
    }

    /// `y[i] = a * x[i] + y[i]` for i < n.
    pub fn axpy<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        a: f32,
        x: &'a Buffer,
        y: &'a Buffer,
        n: u32,
    ) {
        rec.dispatch_items(device, &self.axpy, &[x, y], &AxpyParams { n, a }, u64::from(n));
    }
}
