//! SPIR-V for Vulkan through naga's spv-out.
//!
//! The defaults are slow (measured on lavapipe: zero-initialising workgroup
//! memory by polyfill made a kernel 4x slower, 324 vs 82 ms), so: SPIR-V 1.3, no debug info,
//! and no workgroup zero-initialisation at all: every kernel in `kernels/`
//! writes workgroup memory before reading it (a rule of the house, the same on
//! OpenCL where `__local` memory is never initialised).
//!
//! [`disassemble`] turns the words into SPIR-V assembly text (rspirv's
//! disassembler), for `yamata kernels --emit spirv` and the snapshot tests.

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

    /// The SPIR-V of one entry point as assembly text (see [`disassemble`]).
    pub fn spirv_disassembly(&self, entry: &str, opts: SpirvOptions) -> Result<String> {
        let words = self.spirv(entry, opts)?;
        disassemble(&words).map_err(|message| Error::Spirv { family: self.family().into(), message })
    }
}

/// SPIR-V words as assembly text: a `; SPIR-V` header (version, generator
/// word, id bound), then one instruction a line, `%id = OpName operands`.
/// The ids are the binary's own (naga writes no `OpName`s without debug info).
pub fn disassemble(words: &[u32]) -> std::result::Result<String, String> {
    use rspirv::binary::Disassemble;
    let mut module = rspirv::dr::load_words(words).map_err(|e| format!("the SPIR-V does not load: {e}"))?;
    // The header from the words themselves: rspirv's loader keeps the
    // version and bound but names itself as the generator.
    let header = module.header.take().map(|h| {
        let (major, minor) = h.version();
        let generator = words.get(2).copied().unwrap_or_default();
        format!("; SPIR-V\n; Version: {major}.{minor}\n; Generator: {generator:#010x}\n; Bound: {}\n", h.bound)
    });
    Ok(header.unwrap_or_default() + &module.disassemble())
}
