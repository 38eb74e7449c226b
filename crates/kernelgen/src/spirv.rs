//! SPIR-V for Vulkan through naga's spv-out.
//!
//! The defaults are slow (DESIGN.md section 2: zero-initialising workgroup
//! memory by polyfill made a kernel 4x slower), so: SPIR-V 1.3, no debug info,
//! and no workgroup zero-initialisation at all: every kernel in `kernels/`
//! writes workgroup memory before reading it (a rule of the house, the same on
//! OpenCL where `__local` memory is never initialised).

use naga::back::spv;

use crate::{CompiledFamily, Error, Result};

/// Knobs for SPIR-V output.
#[derive(Clone, Copy, Debug)]
pub struct SpirvOptions {
    /// (major, minor) SPIR-V version; 1.3 is what Vulkan 1.1 guarantees.
    pub version: (u8, u8),
    /// Emit OpLine/OpSource debug info (off for speed).
    pub debug: bool,
}

impl Default for SpirvOptions {
    fn default() -> Self {
        Self { version: (1, 3), debug: false }
    }
}

impl CompiledFamily {
    /// SPIR-V words for one entry point.
    pub fn spirv(&self, entry: &str, opts: SpirvOptions) -> Result<Vec<u32>> {
        self.entry_index(entry)?;
        let mut flags = spv::WriterFlags::empty();
        if opts.debug {
            flags |= spv::WriterFlags::DEBUG;
        }
        let options = spv::Options {
            lang_version: opts.version,
            flags,
            zero_initialize_workgroup_memory: spv::ZeroInitializeWorkgroupMemoryMode::None,
            ..spv::Options::default()
        };
        let pipeline = spv::PipelineOptions {
            shader_stage: naga::ShaderStage::Compute,
            entry_point: entry.to_string(),
        };
        spv::write_vec(self.module(), self.info(), &options, Some(&pipeline))
            .map_err(|e| Error::Spirv { family: self.family().into(), message: e.to_string() })
    }
}
