//! `kernelgen`: one kernel source, three targets.
//!
//! Kernels are written once in WGSL (`kernels/*.wgsl`). Compile-time
//! parameters are WGSL `override` constants, given as a [`Specialization`].
//! This crate parses and validates them with naga, applies the
//! specialization, reflects each entry point's [`EntryInterface`], and emits:
//! - WGSL for wgpu (the source itself, plus the override values);
//! - SPIR-V for Vulkan, through naga's spv-out with the options that were
//!   measured fast (see [`spirv`]);
//! - OpenCL C 1.2, through this crate's own writer from naga's IR ([`opencl`]).

pub mod error;
pub mod families;
pub mod interface;
pub mod module;
pub mod opencl;
pub mod spirv;

pub use error::{Error, Result};
pub use families::KernelSource;
pub use interface::{Binding, BindingKind, EntryInterface, OpenClArg};
pub use module::{CompiledFamily, Specialization};
pub use opencl::{OpenClKernel, OpenClProgram};
pub use spirv::SpirvOptions;

/// Parse, validate and specialize a kernel family.
pub fn compile(source: &KernelSource, spec: &Specialization) -> Result<CompiledFamily> {
    CompiledFamily::new(source, spec)
}
