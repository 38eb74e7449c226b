//! Helpers shared by the cpu device tests.
#![allow(dead_code)]

use yamata_compute::{
    Buffer, Command, Device, Kernel, KernelSource, Specialization, SubmitOptions, TypedBuffer,
};
use yamata_backend_cpu::CpuDevice;

pub fn device() -> CpuDevice {
    yamata_backend_cpu::device()
}

pub fn kernel(device: &CpuDevice, source: KernelSource, entry: &str) -> Kernel {
    device
        .kernel(&source, entry, &Specialization::new())
        .unwrap()
}

pub fn kernel_with(
    device: &CpuDevice,
    source: KernelSource,
    entry: &str,
    workgroup_size: u32,
) -> Kernel {
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), f64::from(workgroup_size))].into();
    device.kernel(&source, entry, &spec).unwrap()
}

pub fn upload<T: bytemuck::Pod>(device: &CpuDevice, data: &[T]) -> TypedBuffer<T> {
    TypedBuffer::from_slice(device, data).unwrap()
}

/// One dispatch in its own submission.
pub fn dispatch(
    device: &CpuDevice,
    kernel: &Kernel,
    buffers: &[&Buffer],
    params: &[u8],
    groups: [u32; 3],
) -> yamata_compute::Result<()> {
    device
        .submit(
            &[Command::Dispatch {
                kernel,
                buffers,
                params,
                groups,
            }],
            SubmitOptions::default(),
        )
        .map(|_| ())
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
