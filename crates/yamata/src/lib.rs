//! `yamata`: the facade. The device API (`compute`) plus run-time backend
//! selection over the backends compiled in (cargo features `vulkan`, `wgpu`,
//! `opencl`; the CPU reference is always there).
//!
//! This and each backend's own crate are the only places that name a backend.

pub mod select;

pub use select::{probe, probe_all, select, BackendChoice, BackendStatus};
pub use yamata_compute::*;
