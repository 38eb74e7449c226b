//! The declarations against the WGSL: for every family, under every
//! specialisation the project builds it with, every declared entry point
//! matches kernelgen's reflected interface ([`EntryDecl::check`]: binding
//! order, names, access, strides, parameter block size), every element and
//! parameter type matches its WGSL type in naga's IR (scalar kinds, vector
//! widths, struct names, member names and offsets), and every WGSL entry
//! point is declared.

use naga::{ArraySize, Handle, Module, ScalarKind, Type, TypeInner};
use yamata_compute::kernelgen::{self, families, BindingKind, CompiledFamily, EntryInterface};
use yamata_compute::Specialization;

use crate::entry::{BindingDecl, EntryDecl};
use crate::layout::{Layout, Scalar, WgslType};
use crate::{Family, FAMILIES};

fn spec(pairs: &[(&str, f64)]) -> Specialization {
    pairs.iter().map(|&(k, v)| (k.to_string(), v)).collect()
}

/// The override values the project builds `family` with (the NeRF's
/// networks and encodings, the tests' workgroup sizes), besides the defaults.
fn specializations(family: &str) -> Vec<Specialization> {
    let mut specs = vec![Specialization::new(), spec(&[("WORKGROUP_SIZE", 32.0)]), spec(&[("WORKGROUP_SIZE", 128.0)])];
    match family {
        // mlp.wgsl has no WORKGROUP_SIZE; its shapes: the density MLP, the
        // color MLP, and an exp-output one.
        "mlp" => {
            specs = vec![
                Specialization::new(),
                spec(&[("IN_DIM", 32.0), ("WIDTH", 64.0), ("HIDDEN_LAYERS", 1.0), ("OUT_DIM", 16.0), ("OUTPUT_ACTIVATION", 0.0)]),
                spec(&[("IN_DIM", 32.0), ("WIDTH", 64.0), ("HIDDEN_LAYERS", 2.0), ("OUT_DIM", 3.0), ("OUTPUT_ACTIVATION", 1.0)]),
                spec(&[("IN_DIM", 3.0), ("WIDTH", 16.0), ("HIDDEN_LAYERS", 3.0), ("OUT_DIM", 1.0), ("OUTPUT_ACTIVATION", 2.0)]),
            ]
        }
        "hash_grid" => specs.extend([1.0, 4.0, 8.0].map(|f| spec(&[("N_FEATURES", f)]))),
        "network" => specs.extend([4.0, 9.0, 16.0].map(|w| spec(&[("DENSITY_WIDTH", 16.0), ("SH_WIDTH", w)]))),
        _ => {}
    }
    specs
}

/// Everything wrong with `entries` as the declaration of `family`: one
/// line per problem, naming family, entry and binding.
fn family_problems(source: &kernelgen::KernelSource, entries: &[EntryDecl], spec: &Specialization) -> Vec<String> {
    let compiled = match kernelgen::compile(source, spec) {
        Ok(c) => c,
        Err(e) => return vec![format!("{} does not compile with {spec:?}: {e}", source.family)],
    };
    let mut problems = Vec::new();
    for name in compiled.entry_points() {
        if !entries.iter().any(|e| e.name == name) {
            problems.push(format!("{}::{name} is a WGSL entry point with no declaration", source.family));
        }
    }
    for decl in entries {
        match compiled.interface(decl.name) {
            Ok(iface) => problems.extend(entry_problems(&compiled, decl, &iface)),
            Err(e) => problems.push(format!("{}::{}: {e}", source.family, decl.name)),
        }
    }
    problems
}

fn entry_problems(compiled: &CompiledFamily, decl: &EntryDecl, iface: &EntryInterface) -> Vec<String> {
    let label = format!("{}::{}", decl.family(), decl.name);
    let mut problems: Vec<String> = match decl.check(iface) {
        Ok(()) => Vec::new(),
        Err(mismatch) => mismatch.problems.into_iter().map(|p| format!("{label}: {p}")).collect(),
    };
    let module = compiled.module();
    // The types of the bindings that are where they are declared.
    let same_name = |(d, r): &(&BindingDecl, &kernelgen::Binding)| d.name == r.name;
    for (declared, reflected) in decl.bindings.iter().zip(iface.storage_bindings()).filter(same_name) {
        let path = format!("{label}: `{}`", declared.name);
        match global_type(module, &reflected.name) {
            Some(ty) => {
                let element = match module.types[ty].inner {
                    TypeInner::Array { base, size: ArraySize::Dynamic, .. } => base,
                    _ => ty,
                };
                compare(module, element, &(declared.element)(), &path, &mut problems);
            }
            None => problems.push(format!("{path}: no such global variable")),
        }
    }
    if let Some(uniform) = iface.bindings.iter().find(|b| b.kind == BindingKind::Uniform) {
        let path = format!("{label}: parameter block `{}`", uniform.name);
        match global_type(module, &uniform.name) {
            Some(ty) => compare(module, ty, &(decl.params)(), &path, &mut problems),
            None => problems.push(format!("{path}: no such global variable")),
        }
    }
    problems
}

fn global_type(module: &Module, name: &str) -> Option<Handle<Type>> {
    module.global_variables.iter().find(|(_, v)| v.name.as_deref() == Some(name)).map(|(_, v)| v.ty)
}

fn scalar_of(s: naga::Scalar) -> Option<Scalar> {
    match (s.kind, s.width) {
        (ScalarKind::Uint, 4) => Some(Scalar::U32),
        (ScalarKind::Sint, 4) => Some(Scalar::I32),
        (ScalarKind::Float, 4) => Some(Scalar::F32),
        _ => None,
    }
}

fn describe_scalar(s: naga::Scalar) -> String {
    scalar_of(s).map_or_else(|| format!("{s:?}"), |k| k.wgsl().to_string())
}

/// The WGSL spelling of `ty`, for messages.
fn describe(module: &Module, ty: Handle<Type>) -> String {
    let t = &module.types[ty];
    match (&t.name, &t.inner) {
        (Some(name), _) => name.clone(),
        (None, TypeInner::Scalar(s)) => describe_scalar(*s),
        (None, TypeInner::Atomic(s)) => format!("atomic<{}>", describe_scalar(*s)),
        (None, &TypeInner::Vector { size, scalar }) => format!("vec{}<{}>", size as u8, describe_scalar(scalar)),
        (None, inner) => format!("{inner:?}"),
    }
}

/// Whether the host `layout` is how a kernel sees the WGSL type `ty`:
/// scalars (atomics as their scalar) by kind; `vecN<K>` as `[K; N]` or a
/// struct of N `K` fields; arrays by length and stride; structs by name,
/// size, and member name, offset and type, where a host field `x: [T; N]`
/// stands for the members `x0 .. x{N-1}`.
fn compare(module: &Module, ty: Handle<Type>, layout: &Layout, path: &str, problems: &mut Vec<String>) {
    let mismatch = |problems: &mut Vec<String>| {
        problems.push(format!("{path}: the WGSL type is {}, the host type {layout:?}", describe(module, ty)));
    };
    match (&module.types[ty].inner, layout) {
        (TypeInner::Scalar(s) | TypeInner::Atomic(s), Layout::Scalar(k)) => {
            if scalar_of(*s) != Some(*k) {
                problems.push(format!("{path}: the WGSL type is {}, declared {}", describe(module, ty), k.wgsl()));
            }
        }
        (&TypeInner::Vector { size, scalar }, Layout::Array { element, len, .. }) => {
            let k = scalar_of(scalar);
            if *len != size as usize || k.is_none() || **element != Layout::Scalar(k.unwrap_or(Scalar::U32)) {
                mismatch(problems);
            }
        }
        (&TypeInner::Vector { size, scalar }, Layout::Struct { fields, .. }) => {
            let fits = fields.len() == size as usize
                && fields.iter().enumerate().all(|(i, f)| {
                    f.offset == 4 * i && scalar_of(scalar).is_some_and(|k| f.layout == Layout::Scalar(k))
                });
            if !fits {
                mismatch(problems);
            }
        }
        (&TypeInner::Array { base, size: ArraySize::Constant(n), stride }, Layout::Array { element, len, stride: s }) => {
            if n.get() as usize != *len || stride as usize != *s {
                mismatch(problems);
            } else {
                compare(module, base, element, &format!("{path}[]"), problems);
            }
        }
        (TypeInner::Struct { members, span }, Layout::Struct { name, size, fields }) => {
            let wgsl_name = module.types[ty].name.as_deref().unwrap_or("");
            if wgsl_name != *name {
                problems.push(format!("{path}: the WGSL struct is `{wgsl_name}`, the host twin `{name}`"));
            }
            if *span as usize != *size {
                problems.push(format!("{path}: `{wgsl_name}` is {span} bytes in the WGSL, the host twin {size}"));
            }
            let member_name = |m: usize| members.get(m).and_then(|m| m.name.as_deref()).unwrap_or("(end)");
            let mut m = 0;
            for field in fields {
                let field_path = format!("{path}.{}", field.name);
                if member_name(m) == field.name {
                    if members[m].offset as usize != field.offset {
                        problems.push(format!(
                            "{field_path} is at byte {} in the WGSL, {} in the host twin",
                            members[m].offset, field.offset
                        ));
                    }
                    compare(module, members[m].ty, &field.layout, &field_path, problems);
                    m += 1;
                    continue;
                }
                // `x: [T; N]` for members x0 .. x{N-1}.
                if let Layout::Array { element, len, stride } = &field.layout {
                    if (0..*len).all(|k| member_name(m + k) == format!("{}{k}", field.name)) {
                        for k in 0..*len {
                            let member = &members[m + k];
                            let at = field.offset + k * stride;
                            if member.offset as usize != at {
                                problems.push(format!(
                                    "{field_path}[{k}] is at byte {at} in the host twin, `{}{k}` at {} in the WGSL",
                                    field.name, member.offset
                                ));
                            }
                            compare(module, member.ty, element, &format!("{field_path}[{k}]"), problems);
                        }
                        m += len;
                        continue;
                    }
                }
                problems.push(format!(
                    "{field_path} (byte {}) is not the WGSL's next member `{}`",
                    field.offset,
                    member_name(m)
                ));
                return;
            }
            if m < members.len() {
                let rest: Vec<_> = (m..members.len()).map(member_name).collect();
                problems.push(format!("{path}: WGSL members {rest:?} have no host field"));
            }
        }
        _ => mismatch(problems),
    }
}

#[test]
fn every_wgsl_family_has_a_module_in_kernelgen_order() {
    let declared: Vec<_> = FAMILIES.iter().map(|f| f.source).collect();
    assert_eq!(declared, families::ALL);
}

#[test]
fn every_entry_point_matches_its_declaration_under_every_specialisation() {
    let mut problems = Vec::new();
    let mut checked = 0;
    for Family { source, entries } in FAMILIES {
        for spec in specializations(source.family) {
            problems.extend(family_problems(source, entries, &spec));
            checked += entries.len();
        }
    }
    // The same problem under several specialisations is one problem.
    problems.sort();
    problems.dedup();
    assert!(problems.is_empty(), "{} problems:\n{}", problems.len(), problems.join("\n"));
    let declared: usize = FAMILIES.iter().map(|f| f.entries.len()).sum();
    // 49 entry points in 12 families (the cpu device implements the same 49).
    assert_eq!(declared, 49);
    assert!(checked > 3 * declared, "{checked} checks");
}

#[test]
fn find_looks_entries_up_by_family_and_name() {
    let splat = crate::find("occupancy", "splat_max").map(|e| e.bindings.iter().map(|b| b.name).collect::<Vec<_>>());
    assert_eq!(splat, Some(vec!["sm_cells", "sm_sigma", "sm_tmp"]));
    assert!(crate::find("occupancy", "forward").is_none());
    assert!(crate::find("volume_render", "forward").is_some());
}

/// Declarations that are wrong in the ways the type system cannot see.
mod misdeclared {
    use crate::entry::kernel_family;
    use crate::layout::wgsl_struct;
    use crate::scan::{OffsetParams, ScanParams};

    wgsl_struct! {
        /// `RenderParams` with its two fields swapped: the same size.
        pub struct RenderParams {
            pub min_transmittance: f32,
            pub n_rays: u32,
        }
    }

    kernel_family! {
        family: SCAN;

        /// `scan_out` and `block_sums` swapped: both `read_write u32`.
        ScanBlocks = "scan_blocks"; params ScanParams; {
            scan_in: read u32,
            block_sums: read_write u32,
            scan_out: read_write u32,
        }

        /// `offset_data` declared read-only, `block_offsets` as f32 (same stride).
        AddBlockOffsets = "add_block_offsets"; params OffsetParams; {
            offset_data: read u32,
            block_offsets: read f32,
        }
    }
}

#[test]
fn a_misdeclared_entry_is_reported_by_binding_name() {
    let problems = family_problems(&misdeclared::SOURCE, misdeclared::ENTRIES, &Specialization::new());
    let has = |needles: &[&str]| problems.iter().any(|p| needles.iter().all(|n| p.contains(n)));
    assert!(has(&["scan::scan_blocks", "binding 1", "`scan_out`", "`block_sums`"]), "{problems:#?}");
    assert!(has(&["scan::scan_blocks", "binding 2", "`block_sums`", "`scan_out`"]), "{problems:#?}");
    assert!(has(&["scan::add_block_offsets", "`offset_data`", "StorageReadWrite"]), "{problems:#?}");
    // Same stride, so only the type walk sees it.
    assert!(has(&["scan::add_block_offsets", "`block_offsets`", "declared f32"]), "{problems:#?}");
    assert_eq!(problems.len(), 4, "{problems:#?}");

    let forward = <crate::volume_render::Forward as crate::EntryPoint>::DECL;
    let render = |decl: EntryDecl| family_problems(&crate::volume_render::SOURCE, &[decl], &Specialization::new());
    let swapped = render(EntryDecl { params: <misdeclared::RenderParams as WgslType>::layout, ..forward });
    assert_eq!(
        swapped,
        [
            "volume_render::backward is a WGSL entry point with no declaration",
            "volume_render::forward: parameter block `fw_params`.min_transmittance (byte 0) is not the WGSL's next member `n_rays`",
        ]
    );
    // `fw_results` as 24-byte `Sample`s instead of 32-byte `RayResult`s.
    let mut bindings = forward.bindings.to_vec();
    bindings[3] = BindingDecl {
        element_bytes: std::mem::size_of::<crate::volume_render::Sample>(),
        element: <crate::volume_render::Sample as WgslType>::layout,
        ..bindings[3]
    };
    let stride = render(EntryDecl { bindings: bindings.leak(), ..forward });
    assert!(
        stride.iter().any(|p| p == "volume_render::forward: `fw_results` has 32-byte elements in the WGSL, declared 24"),
        "{stride:#?}"
    );
}
