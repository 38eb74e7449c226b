//! Shared by the integration tests: the device, or a reason to skip.
#![allow(dead_code)]

use std::sync::Arc;

use yamata_backend_opencl::OpenClDevice;
use yamata_compute::Device;

/// Whether a missing driver must fail the test (CI) rather than skip it.
pub fn required() -> bool {
    yamata_compute::ci::is_ci()
}

/// The first OpenCL device; `None` (with a printed reason) when there is
/// none and this is not CI. In CI a missing device fails the test.
pub fn device() -> Option<Arc<OpenClDevice>> {
    match yamata_backend_opencl::opencl_devices() {
        Ok(mut devices) => Some(devices.remove(0)),
        Err(e) if required() => panic!("CI=true and no OpenCL device: {e}"),
        Err(e) => {
            eprintln!("skipping: {e}");
            None
        }
    }
}

pub fn upload<T: bytemuck::Pod>(device: &dyn Device, data: &[T]) -> yamata_compute::Buffer {
    let b = device
        .alloc((std::mem::size_of_val(data) as u64).max(4))
        .expect("alloc");
    device
        .write(&b, 0, bytemuck::cast_slice(data))
        .expect("write");
    b
}

pub fn download<T: bytemuck::Pod>(device: &dyn Device, buffer: &yamata_compute::Buffer) -> Vec<T> {
    let mut out = vec![T::zeroed(); buffer.size() as usize / std::mem::size_of::<T>()];
    device
        .read(buffer, 0, bytemuck::cast_slice_mut(&mut out))
        .expect("read");
    out
}

/// Deterministic pseudo-random f32 in [-1, 1) (a small LCG; no extra crate).
pub fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 23) as f32 - 1.0
        })
        .collect()
}
