//! Shared test setup: one wgpu device for the whole test binary (tests run
//! on parallel threads, so this also exercises the device from several
//! threads at once).

#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use yamata_compute::{Buffer, Device, TypedBuffer};

/// The first wgpu device, or `None` (after saying why) when there is none.
/// Under `CI=true` a missing device fails the test instead: CI must run
/// every backend.
pub fn device() -> Option<Arc<dyn Device>> {
    static DEVICE: OnceLock<Result<Arc<dyn Device>, String>> = OnceLock::new();
    let found = DEVICE.get_or_init(|| {
        // wgpu logs through `log`; the subscriber picks that up too.
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
        match yamata_backend_wgpu::devices() {
            Ok(mut devices) => Ok(devices.remove(0)),
            Err(e) => Err(e.to_string()),
        }
    });
    match found {
        Ok(d) => Some(d.clone()),
        Err(e) if yamata_compute::ci::is_ci() => {
            panic!("CI=true and the wgpu backend has no device: {e}")
        }
        Err(e) => {
            eprintln!("skipping: no wgpu device ({e})");
            None
        }
    }
}

/// Parameter blocks are `#[repr(C)]` structs of 4-byte fields: build them
/// from u32 words.
pub fn words(w: &[u32]) -> Vec<u8> {
    bytemuck::cast_slice(w).to_vec()
}

pub fn upload<T: bytemuck::Pod>(device: &dyn Device, data: &[T]) -> TypedBuffer<T> {
    TypedBuffer::from_slice(device, data).expect("upload")
}

pub fn download<T: bytemuck::Pod>(device: &dyn Device, buffer: &TypedBuffer<T>) -> Vec<T> {
    buffer.read(device).expect("download")
}

pub fn raw(buffer: &TypedBuffer<impl bytemuck::Pod>) -> &Buffer {
    buffer.buffer()
}

/// A fixed pseudo-random sequence in [0, 1) (64-bit LCG, top 24 bits), so
/// failures reproduce.
pub fn uniform_f32(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}
