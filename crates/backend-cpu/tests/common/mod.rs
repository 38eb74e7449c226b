//! Helpers shared by the cpu device tests.
#![allow(dead_code)]

use yamata_compute::{Recording, Specialization, SubmitOptions, TypedBuffer};
use yamata_backend_cpu::CpuDevice;
use yamata_kernels::{Bindings, EntryPoint, TypedKernel};

pub fn device() -> CpuDevice {
    yamata_backend_cpu::device()
}

/// Entry point `E`, built with the source's override values.
pub fn kernel<E: EntryPoint>(device: &CpuDevice) -> TypedKernel<E> {
    E::kernel(device, &Specialization::new()).unwrap()
}

/// Entry point `E`, built with `WORKGROUP_SIZE = workgroup_size`.
pub fn kernel_with<E: EntryPoint>(device: &CpuDevice, workgroup_size: u32) -> TypedKernel<E> {
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), f64::from(workgroup_size))].into();
    E::kernel(device, &spec).unwrap()
}

pub fn upload<T: bytemuck::Pod>(device: &CpuDevice, data: &[T]) -> TypedBuffer<T> {
    TypedBuffer::from_slice(device, data).unwrap()
}

/// One dispatch in its own submission.
pub fn dispatch<'a, B: Bindings<'a>>(
    device: &CpuDevice,
    kernel: &'a TypedKernel<B::Entry>,
    bindings: &B,
    params: &<B::Entry as EntryPoint>::Params,
    groups: [u32; 3],
) -> yamata_compute::Result<()> {
    let mut rec = Recording::new();
    kernel.dispatch(&mut rec, bindings, params, groups);
    rec.submit(device, SubmitOptions::default()).map(|_| ())
}

/// A small deterministic generator (xorshift), so tests need no seeding ceremony.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u32(&mut self) -> u32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 16) as u32
    }
    /// Uniform in [lo, hi).
    pub fn f32(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * (self.next_u32() as f32 / 4_294_967_296.0)
    }
    pub fn below(&mut self, n: u32) -> u32 {
        self.next_u32() % n.max(1)
    }
}
