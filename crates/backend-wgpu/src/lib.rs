//! The wgpu backend: WGSL straight from `kernels/`, on whatever wgpu runs on
//! (Vulkan here — lavapipe on CPUs — and Metal or DX12 elsewhere). A device
//! without SHADER_FLOAT32_ATOMIC (DX12, Metal), or one opened with
//! `FloatAtomicsPolicy::Emulated` (`YAMATA_FLOAT_ATOMICS=emulated`), gets
//! naga's WGSL of kernelgen's float-atomic lowering instead (compare-exchange
//! loops on the bits; `CompiledFamily::lower_float_atomics`).
//!
//! - [`adapter`]: find adapters, open one device each, report capabilities;
//! - [`device`]: the `hal::Device` implementation; users get it wrapped in a
//!   `CoreDevice`, which validates every call and caches kernels;
//! - [`buffer`]: storage buffers, uploads through the queue, downloads
//!   through mapped staging buffers;
//! - [`kernel`]: shader modules and compute pipelines with explicit layouts
//!   from kernelgen's reflected interface;
//! - [`submit`]: a command list as one submission, with timestamps;
//! - [`errors`]: wgpu's error scopes and device loss as `yamata_compute::Error`
//!   (wgpu would otherwise panic on errors nobody captures).
//!
//! Debugging: `WGPU_VALIDATION=1 WGPU_DEBUG=1 RUST_LOG=warn cargo test` runs
//! the tests under the Khronos validation layer, synchronization validation
//! included (Debian bookworm's layer then only complains "Invalid source
//! language operand: 10": it predates WGSL as a SPIR-V source language).
//! `WGPU_BACKEND=vulkan|metal|dx12` restricts the backends tried.

pub mod adapter;
pub mod buffer;
pub mod device;
mod errors;
pub mod kernel;
mod submit;

pub use adapter::{devices, devices_with, open_all, open_all_with};
pub use buffer::WgpuBuffer;
pub use device::{WgpuDevice, WgpuHal};
pub use kernel::WgpuKernel;
