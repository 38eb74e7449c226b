//! Parse + validate + specialize one kernel family, and reflect its entry points.

use std::collections::{BTreeMap, BTreeSet};

use naga::valid::ModuleInfo;
use naga::{AddressSpace, ShaderStage, StorageAccess, TypeInner};

use crate::families::{CommonModule, COMMON};
use crate::front::{self, Expanded, SourceLine};
use crate::interface::{Binding, BindingKind, EntryInterface};
use crate::{Error, KernelSource, Result};

/// Values for a family's WGSL `override` constants, by name. Overrides not
/// named keep the default written in the source.
pub type Specialization = BTreeMap<String, f64>;

/// A kernel family after import expansion, parsing, validation and
/// specialization: the input to every target writer.
#[derive(Debug, Clone)]
pub struct CompiledFamily {
    source: KernelSource,
    expanded: Expanded,
    spec: Specialization,
    module: naga::Module,
    info: ModuleInfo,
    /// Set when [`lower_float_atomics`](Self::lower_float_atomics) rewrote
    /// the module.
    lowered: Option<Lowered>,
}

/// What [`CompiledFamily::lower_float_atomics`] changed.
#[derive(Debug, Clone)]
struct Lowered {
    /// The `atomic<f32>` storage variables now holding `atomic<u32>`, by
    /// binding: they still count as float atomics in the reflected
    /// interface (the kernel does float atomic adds; only how differs).
    /// (By binding and name: entry points reuse binding numbers.)
    bindings: BTreeSet<(naga::ResourceBinding, Option<String>)>,
    /// naga's WGSL of the lowered, specialized module, for wgpu.
    wgsl: String,
}

impl CompiledFamily {
    /// Compile a family of `kernels/`, its imports resolved against [`COMMON`].
    pub fn new(source: &KernelSource, spec: &Specialization) -> Result<Self> {
        Self::with_modules(source, spec, COMMON)
    }

    /// Compile with imports resolved against `modules` instead of
    /// `kernels/common/` (for sources that are not in the tree: tests, probes).
    pub fn with_modules(source: &KernelSource, spec: &Specialization, modules: &[CommonModule]) -> Result<Self> {
        let family = source.family.to_string();
        let expanded = front::import::expand(source.family, source.wgsl, modules)?;
        let (module, info) = front::parse_and_validate(source.family, &expanded)?;
        let constants: naga::back::PipelineConstants =
            spec.iter().map(|(k, v)| (k.clone(), *v)).collect();
        let (module, info) =
            naga::back::pipeline_constants::process_overrides(&module, &info, None, &constants)
                .map_err(|e| Error::Specialize { family: family.clone(), message: e.to_string() })?;
        Ok(Self {
            source: *source,
            expanded,
            spec: spec.clone(),
            module: module.into_owned(),
            info: info.into_owned(),
            lowered: None,
        })
    }

    /// The family with its float atomics lowered to compare-exchange loops
    /// on the u32 bits ([`crate::float_atomics`]), for a SPIR-V or WGSL
    /// target without float atomics. Buffers hold the same f32 bits and the
    /// reflected [`interface`](Self::interface) of every entry point is the
    /// native one's. A family without float atomics comes back as it is.
    ///
    /// [`wgsl`](Self::wgsl) is then naga's WGSL of the lowered module, with
    /// the specialization already applied: [`wgsl_constants`](Self::wgsl_constants)
    /// is empty.
    pub fn lower_float_atomics(&self) -> Result<Self> {
        if self.lowered.is_some() {
            return Ok(self.clone());
        }
        let mut module = self.module.clone();
        let bindings = crate::float_atomics::lower(&mut module, &self.info).map_err(|e| Error::Lowering {
            family: self.family().into(),
            at: self.line_of(e.span),
            message: e.message,
        })?;
        if bindings.is_empty() {
            return Ok(self.clone());
        }
        let fail = |stage: &str, message: String| Error::Lowering {
            family: self.family().into(),
            at: self.line_of(naga::Span::UNDEFINED),
            message: format!("{stage}: {message}"),
        };
        // Without SHADER_FLOAT32_ATOMIC: a float atomic left behind is an error here.
        let caps = crate::front::capabilities() - naga::valid::Capabilities::SHADER_FLOAT32_ATOMIC;
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
            .validate(&module)
            .map_err(|e| fail("the lowered module does not validate", format!("{:?}", e.into_inner())))?;
        let wgsl = naga::back::wgsl::write_string(&module, &info, naga::back::wgsl::WriterFlags::empty())
            .map_err(|e| fail("writing WGSL", e.to_string()))?;
        Ok(Self {
            source: self.source,
            expanded: self.expanded.clone(),
            spec: self.spec.clone(),
            module,
            info,
            lowered: Some(Lowered { bindings, wgsl }),
        })
    }

    /// Whether this is the [`lower_float_atomics`](Self::lower_float_atomics)
    /// variant of a family that has float atomics.
    pub fn float_atomics_lowered(&self) -> bool {
        self.lowered.is_some()
    }

    pub fn source(&self) -> &KernelSource {
        &self.source
    }
    pub fn family(&self) -> &'static str {
        self.source.family
    }
    pub fn specialization(&self) -> &Specialization {
        &self.spec
    }
    /// The specialized IR (no overrides left).
    pub fn module(&self) -> &naga::Module {
        &self.module
    }
    pub fn info(&self) -> &ModuleInfo {
        &self.info
    }

    /// WGSL for wgpu: the family's text with its imports pasted in (what
    /// naga parsed here); wgpu applies
    /// [`specialization`](Self::specialization) as pipeline constants.
    ///
    /// For a [lowered](Self::lower_float_atomics) family: naga's WGSL of the
    /// lowered module, specialization applied.
    pub fn wgsl(&self) -> &str {
        match &self.lowered {
            Some(lowered) => &lowered.wgsl,
            None => &self.expanded.text,
        }
    }

    /// The pipeline constants wgpu applies to [`wgsl`](Self::wgsl): the
    /// specialization, or none for a lowered family (its WGSL was written
    /// from the specialized module and has no `override`s left).
    pub fn wgsl_constants(&self) -> Vec<(&str, f64)> {
        match self.lowered {
            Some(_) => Vec::new(),
            None => self.spec.iter().map(|(k, v)| (k.as_str(), *v)).collect(),
        }
    }

    /// The `kernels/common/` modules the family imports, in paste order.
    pub fn imports(&self) -> &[&'static str] {
        &self.expanded.imports
    }

    /// Names of the compute entry points, in source order.
    pub fn entry_points(&self) -> Vec<&str> {
        self.module
            .entry_points
            .iter()
            .filter(|ep| ep.stage == ShaderStage::Compute)
            .map(|ep| ep.name.as_str())
            .collect()
    }

    pub(crate) fn entry_index(&self, entry: &str) -> Result<usize> {
        self.module
            .entry_points
            .iter()
            .position(|ep| ep.name == entry && ep.stage == ShaderStage::Compute)
            .ok_or_else(|| Error::UnknownEntry { family: self.family().into(), entry: entry.into() })
    }

    /// Reflect one entry point's launch interface.
    pub fn interface(&self, entry: &str) -> Result<EntryInterface> {
        let index = self.entry_index(entry)?;
        let ep = &self.module.entry_points[index];
        let fn_info = self.info.get_entry_point(index);
        let bad = |message: String| Error::Interface {
            family: self.family().into(),
            entry: entry.into(),
            message,
        };
        let mut layouter = naga::proc::Layouter::default();
        layouter
            .update(self.module.to_ctx())
            .map_err(|e| bad(format!("type layout: {e}")))?;

        let mut bindings = Vec::new();
        let mut workgroup_memory_bytes = 0u64;
        let mut uses_float_atomics = false;
        for (handle, var) in self.module.global_variables.iter() {
            if fn_info[handle].is_empty() {
                continue;
            }
            let name = var.name.clone().unwrap_or_default();
            let ty = &self.module.types[var.ty].inner;
            let lowered = self
                .lowered
                .as_ref()
                .zip(var.binding)
                .is_some_and(|(l, b)| l.bindings.contains(&(b, var.name.clone())));
            if lowered || crate::float_atomics::holds_float_atomic(&self.module, var.ty) {
                uses_float_atomics = true;
            }
            let kind = match var.space {
                AddressSpace::WorkGroup => {
                    workgroup_memory_bytes += u64::from(layouter[var.ty].size);
                    continue;
                }
                AddressSpace::Private | AddressSpace::Function => continue,
                AddressSpace::Uniform => BindingKind::Uniform,
                AddressSpace::Storage { access } => {
                    if access.contains(StorageAccess::STORE) {
                        BindingKind::StorageReadWrite
                    } else {
                        BindingKind::StorageRead
                    }
                }
                other => return Err(bad(format!("`{name}` is in unsupported address space {other:?}"))),
            };
            let rb = var
                .binding
                .as_ref()
                .ok_or_else(|| bad(format!("`{name}` has no @binding")))?;
            if rb.group != 0 {
                return Err(bad(format!("`{name}` is in @group({}); kernels use @group(0) only", rb.group)));
            }
            let (min_size, runtime_array_stride) = match *ty {
                TypeInner::Array { base, size: naga::ArraySize::Dynamic, stride } => {
                    let _ = base;
                    (u64::from(stride), Some(stride))
                }
                TypeInner::Struct { ref members, .. }
                    if members.last().is_some_and(|m| {
                        matches!(
                            self.module.types[m.ty].inner,
                            TypeInner::Array { size: naga::ArraySize::Dynamic, .. }
                        )
                    }) =>
                {
                    return Err(bad(format!(
                        "`{name}` is a struct ending in a runtime array; bind a plain `array<T>` instead"
                    )));
                }
                _ => (u64::from(layouter[var.ty].size), None),
            };
            bindings.push(Binding {
                binding: rb.binding,
                name,
                kind,
                min_size,
                runtime_array_stride,
                atomic: contains_atomic(&self.module, var.ty),
            });
        }
        bindings.sort_by_key(|b| b.binding);
        if let Some(w) = bindings.windows(2).find(|w| w[0].binding == w[1].binding) {
            return Err(bad(format!("two variables at @binding({})", w[0].binding)));
        }
        if bindings.iter().filter(|b| b.kind == BindingKind::Uniform).count() > 1 {
            return Err(bad("more than one var<uniform>; put all parameters in one struct".into()));
        }
        Ok(EntryInterface {
            family: self.family().into(),
            entry: entry.into(),
            workgroup_size: ep.workgroup_size,
            bindings,
            workgroup_memory_bytes,
            uses_float_atomics,
        })
    }

    /// The file and line a span of the IR was written at, for error messages.
    pub(crate) fn line_of(&self, span: naga::Span) -> SourceLine {
        self.expanded.map.line_of(span)
    }
}

fn contains_atomic(module: &naga::Module, ty: naga::Handle<naga::Type>) -> bool {
    match module.types[ty].inner {
        TypeInner::Atomic(_) => true,
        TypeInner::Array { base, .. } => contains_atomic(module, base),
        TypeInner::Struct { ref members, .. } => members.iter().any(|m| contains_atomic(module, m.ty)),
        _ => false,
    }
}
