use crate::front::SourceLine;

/// Everything that can go wrong turning a kernel source into a backend's input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("no kernel family named `{0}` (known: {1})")]
    UnknownFamily(String, String),
    #[error("kernel family `{family}` has no entry point `{entry}`")]
    UnknownEntry { family: String, entry: String },
    /// A `// #import` line that names no module, or closes a cycle.
    #[error("{at}: {message}")]
    Import { at: SourceLine, message: String },
    #[error("{family}.wgsl does not parse:\n{message}")]
    Parse { family: String, message: String },
    #[error("{family}.wgsl does not validate:\n{message}")]
    Validate { family: String, message: String },
    #[error("{family}.wgsl: specialization failed: {message}")]
    Specialize { family: String, message: String },
    #[error("{family}.wgsl: entry `{entry}` breaks the binding convention: {message}")]
    Interface { family: String, entry: String, message: String },
    #[error("{family}.wgsl: SPIR-V generation failed: {message}")]
    Spirv { family: String, message: String },
    /// The float-atomic lowering ([`crate::float_atomics`]) met a use of an
    /// `atomic<f32>` it does not rewrite, or its output failed naga's checks.
    #[error("{at}: lowering float atomics to compare-exchange loops: {message}")]
    Lowering { family: String, at: SourceLine, message: String },
    /// The OpenCL C writer met IR it does not translate. It never guesses:
    /// the message names the construct and where it is in the source (the
    /// family's file, or the `common/` module the construct was imported from).
    #[error("{at}: OpenCL C writer: unsupported {construct} (in `{function}`)")]
    OpenClUnsupported { family: String, function: String, at: SourceLine, construct: String },
}

pub type Result<T> = std::result::Result<T, Error>;
