//! `kernelgen`: one kernel source, three targets.
//!
//! Kernels are written once in WGSL (`kernels/*.wgsl`); helpers several
//! families share live in `kernels/common/` and are pasted in by a
//! `// #import common/NAME` line ([`front::import`]). Compile-time
//! parameters are WGSL `override` constants, given as a [`Specialization`].
//! This crate expands the imports, parses and validates with naga (errors
//! name the file and line they were written at, [`front`]), applies the
//! specialization, reflects each entry point's [`EntryInterface`], and emits:
//! - WGSL for wgpu (the expanded source, plus the override values);
//! - SPIR-V for Vulkan, through naga's spv-out with the options that were
//!   measured fast, and its disassembly for review (see [`spirv`]);
//! - OpenCL C 1.2, through this crate's own writer from naga's IR ([`opencl`]).
//!
//! For a device without float atomics, [`CompiledFamily::lower_float_atomics`]
//! rewrites the IR first ([`float_atomics`]: `atomic<f32>` adds become
//! compare-exchange loops on the bits) and the SPIR-V and WGSL come from that.
//!
//! Modules: [`families`] (the sources, compiled in), [`front`] (imports,
//! parsing, validation, source map), [`module`] (specialization and
//! reflection), [`float_atomics`] (the lowering pass), [`interface`] (what a host needs to launch an entry point),
//! [`spirv`], [`opencl`], [`error`].

pub mod error;
pub mod families;
pub mod float_atomics;
pub mod front;
pub mod interface;
pub mod module;
pub mod opencl;
pub mod spirv;

pub use error::{Error, Result};
pub use families::{CommonModule, KernelSource};
pub use front::SourceLine;
pub use interface::{Binding, BindingKind, EntryInterface, OpenClArg};
pub use module::{CompiledFamily, Specialization};
pub use opencl::{OpenClKernel, OpenClProgram};
pub use spirv::SpirvOptions;

/// Expand imports, parse, validate and specialize a kernel family.
pub fn compile(source: &KernelSource, spec: &Specialization) -> Result<CompiledFamily> {
    CompiledFamily::new(source, spec)
}
