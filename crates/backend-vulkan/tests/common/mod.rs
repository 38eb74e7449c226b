//! Shared by the integration tests: one validated device per test binary,
//! and plain-Rust helpers.

#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use yamata_backend_vulkan::{devices_with, validation_error_count, InstanceOptions};
use yamata_compute::Device;

/// The first Vulkan device, created with the validation layer on. `None`
/// (after printing why) when Vulkan is missing; with `CI=true` a missing
/// driver fails the test instead.
pub fn device() -> Option<Arc<dyn Device>> {
    static DEVICE: OnceLock<Option<Arc<dyn Device>>> = OnceLock::new();
    DEVICE
        .get_or_init(|| {
            init_tracing();
            match devices_with(&validated()) {
                Ok(_) if yamata_compute::ci::is_ci() && !yamata_backend_vulkan::validation_layer_active() => {
                    // Zero validation errors mean nothing without the layer.
                    panic!("CI and the Khronos validation layer is not active (apt-get install vulkan-validationlayers)")
                }
                Ok(mut list) => Some(list.remove(0)),
                Err(e) => {
                    if yamata_compute::ci::is_ci() {
                        panic!("CI=true and Vulkan is unusable: {e}");
                    }
                    eprintln!("skipping: no Vulkan device: {e}");
                    None
                }
            }
        })
        .clone()
}

/// Options the tests create instances with: validation on.
pub fn validated() -> InstanceOptions {
    InstanceOptions {
        validation: true,
        library: None,
        ..InstanceOptions::default()
    }
}

/// Validation messages go through `tracing`; show warnings and errors.
pub fn init_tracing() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_test_writer()
        .try_init();
}

/// Every test ends here: the layer saw no misuse of the API.
pub fn assert_no_validation_errors() {
    assert_eq!(
        validation_error_count(),
        0,
        "the validation layer reported errors (see the log)"
    );
}

/// Deterministic pseudo-random numbers (xorshift64*), so failures reproduce.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
}

pub fn bytes<T: bytemuck::Pod>(v: &[T]) -> &[u8] {
    bytemuck::cast_slice(v)
}
