//! `yamata`: the facade. The device API (`compute`) plus run-time backend
//! selection ([`select`]) over the backends compiled in: cargo features
//! `vulkan`, `wgpu`, `opencl` (all on by default), and the `cpu` backend
//! (`yamata-backend-cpu`), which needs no driver and is always built. A
//! backend left out of the build is listed with the feature that builds it.
//!
//! This and each backend's own crate are the only places that name a backend.

pub mod select;

pub use select::{
    advice, cargo_feature, compiled_in, not_built_in_reason, probe, probe_all, probe_with, select, BackendChoice,
    BackendStatus,
};
pub use yamata_compute::*;
/// The typed kernel modules, and the host wrappers of the generic kernels (`ops`).
pub use yamata_kernels as kernels;
pub use yamata_kernels::ops;
