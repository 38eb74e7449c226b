//! The front end: a family's text -> validated naga IR.
//!
//! 1. [`import`] pastes the `kernels/common/` modules a family names;
//! 2. naga parses and validates the expanded text;
//! 3. every error naga reports is rendered against the files the text came
//!    from ([`source_map`]), so it names `common/random.wgsl:12` for a
//!    mistake in a helper and `ray_march.wgsl:40` for one in the family,
//!    never a line of the expanded text nobody wrote.

pub mod import;
pub mod source_map;

use std::error::Error as _;

use codespan_reporting::diagnostic::{Diagnostic, Label};
use codespan_reporting::files::SimpleFiles;
use codespan_reporting::term;
use naga::valid::{Capabilities, ModuleInfo, ValidationFlags, Validator};

pub use import::Expanded;
pub use source_map::{SourceFile, SourceLine, SourceMap};

use crate::{Error, Result};

/// Capabilities kernels may use. Float atomics are the only extension: the
/// backends check the device has them before building a kernel that uses them
/// (OpenCL emulates them, see [`crate::opencl`]). `pack2x16float` /
/// `unpack2x16float` (binary16 held in a u32, for the f16 storage) need no
/// extension on any API yamata targets: GLSL.std.450's PackHalf2x16 in
/// SPIR-V, core in Metal and DX12 (wgpu's `SHADER_F16_IN_F32` downlevel
/// flag, missing only on GLES 2 / WebGL, which wgpu is not built for here),
/// `vload_half` / `vstore_half` in OpenCL 1.2.
pub(crate) fn capabilities() -> Capabilities {
    Capabilities::SHADER_FLOAT32_ATOMIC | Capabilities::SHADER_FLOAT16_IN_FLOAT32
}

/// Parse and validate the expanded text of family `family`.
pub(crate) fn parse_and_validate(family: &str, source: &Expanded) -> Result<(naga::Module, ModuleInfo)> {
    let module = naga::front::wgsl::parse_str(&source.text).map_err(|e| Error::Parse {
        family: family.to_string(),
        message: render(
            &source.map,
            e.message(),
            e.labels().map(|(span, label)| (span, label.to_string())),
            e.notes().map(|n| format!("note: {n}")).collect(),
        ),
    })?;
    let info = Validator::new(ValidationFlags::all(), capabilities()).validate(&module).map_err(|e| {
        // naga's own rendering: the message, the labelled spans, then the
        // chain of causes as notes.
        let mut notes = Vec::new();
        let mut cause = e.as_inner().source();
        while let Some(c) = cause {
            notes.push(c.to_string());
            cause = c.source();
        }
        Error::Validate {
            family: family.to_string(),
            message: render(
                &source.map,
                &e.as_inner().to_string(),
                e.spans().map(|(span, label)| (*span, label.clone())),
                notes,
            ),
        }
    })?;
    Ok((module, info))
}

/// A naga diagnostic rendered as naga renders it (codespan's format), with
/// each label in the file and at the line its text was written.
fn render(
    map: &SourceMap,
    message: &str,
    labels: impl Iterator<Item = (naga::Span, String)>,
    notes: Vec<String>,
) -> String {
    let mut files = SimpleFiles::new();
    let ids: Vec<usize> = map.files().iter().map(|f| files.add(format!("kernels/{}", f.name), f.text)).collect();
    let labels = labels
        .filter_map(|(span, label)| {
            let (file, range) = map.locate_range(span.to_range()?)?;
            Some(Label::primary(ids[file], range).with_message(label))
        })
        .collect();
    let diagnostic = Diagnostic::error().with_message(message).with_labels(labels).with_notes(notes);
    term::emit_into_string(&term::Config::default(), &files, &diagnostic)
        .unwrap_or_else(|e| format!("error: {message}\n(the source excerpt failed to render: {e})"))
}
