//! OpenCL C 1.2 from naga's IR: the project's own back end.
//!
//! See [`writer`] for the translation rules.

mod writer;

use crate::interface::OpenClArg;
use crate::{CompiledFamily, Result};

/// One generated OpenCL program: every entry point of a family.
#[derive(Clone, Debug)]
pub struct OpenClProgram {
    /// OpenCL C 1.2 source.
    pub source: String,
    /// The `__kernel`s, with their argument order.
    pub kernels: Vec<OpenClKernel>,
}

/// One `__kernel` of an [`OpenClProgram`].
#[derive(Clone, Debug)]
pub struct OpenClKernel {
    /// Entry point name (what [`OpenClProgram::kernel`] looks up).
    pub entry: String,
    /// The `__kernel` function's name in the source, for `clCreateKernel`:
    /// the entry point's name unless that is reserved in OpenCL C (a C
    /// keyword or a built-in such as `step` or `main`), which the writer's
    /// namer changes (`step_`).
    pub function: String,
    /// Arguments in order (see [`OpenClArg`]).
    pub args: Vec<OpenClArg>,
}

impl OpenClProgram {
    pub fn kernel(&self, entry: &str) -> Option<&OpenClKernel> {
        self.kernels.iter().find(|k| k.entry == entry)
    }
}

impl CompiledFamily {
    /// OpenCL C 1.2 for the whole family.
    pub fn opencl(&self) -> Result<OpenClProgram> {
        writer::write(self)
    }
}
