//! The float-atomic lowering (`CompiledFamily::lower_float_atomics`) over
//! every build the project makes: what it must keep (the reflected
//! interface, entry points), what it must remove (every `atomic<f32>`, so
//! naga validates the result without float atomics), that both of its
//! outputs (SPIR-V for Vulkan, WGSL for wgpu) are accepted, and golden
//! snapshots of the lowered SPIR-V and WGSL of the families that use float
//! atomics (at one specialization each: the loop is the same at every one).

mod specializations;

use naga::valid::{Capabilities, ValidationFlags, Validator};
use yamata_kernelgen::{compile, families, Error, KernelSource, SpirvOptions};

/// Validate WGSL as a device without float atomics would (wgpu parses and
/// validates the text again with naga; its capability check is this one).
fn validate_without_float_atomics(wgsl: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(wgsl).map_err(|e| e.emit_to_string(wgsl))?;
    // Everything kernelgen allows but float atomics (binary16 packing is
    // core on every API, see kernelgen's front end).
    Validator::new(ValidationFlags::all(), Capabilities::SHADER_FLOAT16_IN_FLOAT32)
        .validate(&module)
        .map_err(|e| format!("{:?}", e.into_inner()))?;
    Ok(module)
}

#[test]
fn every_build_lowers_with_its_interface_unchanged() {
    specializations::check_table();
    let mut lowered_somewhere = Vec::new();
    for build in specializations::BUILDS {
        let name = build.name();
        let native = compile(&build.family, &build.specialization()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let lowered = native.lower_float_atomics().unwrap_or_else(|e| panic!("{name}: {e}"));
        let uses = native
            .entry_points()
            .iter()
            .any(|e| native.interface(e).is_ok_and(|i| i.uses_float_atomics));
        assert_eq!(lowered.float_atomics_lowered(), uses, "{name}");
        if uses {
            lowered_somewhere.push(build.family.family);
            assert!(lowered.wgsl_constants().is_empty(), "{name}: the lowered WGSL is already specialized");
            // The native WGSL needs float atomics; the lowered one does not.
            assert!(validate_without_float_atomics(native.wgsl()).is_err(), "{name}");
            let reparsed = validate_without_float_atomics(lowered.wgsl())
                .unwrap_or_else(|e| panic!("{name}: lowered WGSL:\n{e}\n{}", lowered.wgsl()));
            assert!(!lowered.wgsl().contains("atomic<f32>"), "{name}");
            assert!(lowered.wgsl().contains("atomicCompareExchangeWeak"), "{name}");
            let names: Vec<_> = reparsed.entry_points.iter().map(|e| e.name.as_str()).collect();
            assert_eq!(names, native.entry_points(), "{name}: wgpu finds entry points by name");
        } else {
            assert_eq!(lowered.wgsl(), native.wgsl(), "{name}");
        }
        assert_eq!(lowered.entry_points(), native.entry_points(), "{name}");
        for entry in native.entry_points() {
            let want = native.interface(entry).unwrap_or_else(|e| panic!("{name}::{entry}: {e}"));
            let got = lowered.interface(entry).unwrap_or_else(|e| panic!("{name}::{entry}: {e}"));
            // What the core validates launches against and the backends build
            // their layouts from: the same, float-atomic flag included.
            assert_eq!(got, want, "{name}::{entry}");
            let words = lowered.spirv(entry, SpirvOptions::default()).unwrap_or_else(|e| panic!("{name}::{entry}: {e}"));
            let asm = yamata_kernelgen::spirv::disassemble(&words).unwrap_or_else(|e| panic!("{name}::{entry}: {e}"));
            if want.uses_float_atomics {
                assert!(asm.contains("OpAtomicCompareExchange"), "{name}::{entry}");
            }
            // Native float adds need the extension's capability; the lowered ones never.
            assert!(!asm.contains("AtomicFloat32AddEXT"), "{name}::{entry}: a float atomic survived");
        }
    }
    lowered_somewhere.sort_unstable();
    lowered_somewhere.dedup();
    assert_eq!(lowered_somewhere, ["hash_grid", "loss", "mlp", "reduce"], "the families with float atomics");
}

/// Golden output of the lowering, for review: the WGSL wgpu gets (naga's
/// writer, so the loop reads as the module docs write it) and the SPIR-V
/// Vulkan gets, one file per family.
#[test]
fn lowered_snapshots() {
    let builds = specializations::BUILDS;
    for family in [families::REDUCE, families::LOSS, families::HASH_GRID, families::MLP] {
        let build = builds
            .iter()
            .find(|b| b.family == family)
            .unwrap_or_else(|| panic!("no build of {}", family.family));
        let lowered = compile(&build.family, &build.specialization())
            .and_then(|f| f.lower_float_atomics())
            .unwrap_or_else(|e| panic!("{}: {e}", build.name()));
        let mut spirv = String::new();
        for entry in lowered.entry_points() {
            let asm = lowered
                .spirv_disassembly(entry, SpirvOptions::default())
                .unwrap_or_else(|e| panic!("{}::{entry}: {e}", build.name()));
            spirv.push_str(&format!("; ---------------- entry point `{entry}`\n{asm}\n"));
        }
        let mut settings = insta::Settings::clone_current();
        settings.set_description(format!("float atomics lowered: {}", build.description()));
        settings.bind(|| {
            insta::assert_snapshot!(format!("{}-wgsl", build.name()), lowered.wgsl());
            insta::assert_snapshot!(format!("{}-spirv", build.name()), spirv);
        });
    }
}

fn probe(wgsl: &'static str) -> Result<yamata_kernelgen::CompiledFamily, Error> {
    let source = KernelSource { family: "probe", wgsl };
    compile(&source, &Default::default())?.lower_float_atomics()
}

/// The pass on a hand-made kernel: adds and subtracts in nested control
/// flow, a store, a struct member, and an integer atomic it must leave alone.
#[test]
fn the_pass_rewrites_every_float_atomic_and_nothing_else() {
    let lowered = probe(
        r#"
struct Acc { count: atomic<u32>, total: atomic<f32>, }
@group(0) @binding(0) var<storage, read_write> sums: array<atomic<f32>>;
@group(0) @binding(1) var<storage, read_write> acc: Acc;
@group(0) @binding(2) var<storage, read> values: array<f32>;
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let v = values[id.x];
    if v > 0.0 {
        atomicAdd(&sums[id.x % 4u], v);
    } else {
        for (var i = 0u; i < 2u; i++) { atomicSub(&sums[i], v); }
    }
    switch id.x { case 0u: { atomicStore(&acc.total, 1.5); } default: { atomicAdd(&acc.total, v); } }
    atomicAdd(&acc.count, 1u);
}
"#,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(lowered.float_atomics_lowered());
    let wgsl = lowered.wgsl();
    validate_without_float_atomics(wgsl).unwrap_or_else(|e| panic!("{e}\n{wgsl}"));
    assert!(!wgsl.contains("atomic<f32>"), "{wgsl}");
    // Three adds and subtracts, each 8 straight-line attempts and a loop of
    // one (9 exchanges), one loop each; the store of the bits; the integer
    // add as it was.
    const EXCHANGES_PER_SITE: usize = 9;
    assert_eq!(wgsl.matches("atomicCompareExchangeWeak").count(), 3 * EXCHANGES_PER_SITE, "{wgsl}");
    assert_eq!(wgsl.matches("loop {").count(), 1 + 3, "the for loop and one per site: {wgsl}");
    assert!(wgsl.contains("atomicStore((&acc.total), bitcast<u32>(1.5f))"), "{wgsl}");
    assert!(wgsl.contains("atomicAdd((&acc.count), 1u)"), "{wgsl}");
    assert_eq!(wgsl.matches(") + v)))").count(), 2 * EXCHANGES_PER_SITE, "two adds: {wgsl}");
    assert_eq!(wgsl.matches(") - v)))").count(), EXCHANGES_PER_SITE, "atomicSub subtracts: {wgsl}");
    let iface = lowered.interface("main").unwrap_or_else(|e| panic!("{e}"));
    assert!(iface.uses_float_atomics);
    // Same layout: the struct is still 8 bytes, the array 4-byte strided.
    assert_eq!(iface.bindings[0].runtime_array_stride, Some(4));
    assert_eq!(iface.bindings[1].min_size, 8);
    assert!(iface.bindings[0].atomic && iface.bindings[1].atomic);
}

#[test]
fn what_the_pass_does_not_rewrite_is_refused_with_its_line() {
    let head = "@group(0) @binding(0) var<storage, read_write> s: array<atomic<f32>>;\n\
                @group(0) @binding(1) var<storage, read_write> out: array<f32>;\n\
                @compute @workgroup_size(1) fn main() {\n";
    for (body, what) in [
        ("    out[0] = atomicLoad(&s[0]);\n}\n", "atomicLoad"),
        ("    out[0] = atomicAdd(&s[0], 1.0);\n}\n", "result is used"),
        ("    out[0] = atomicExchange(&s[0], 1.0);\n}\n", "Exchange"),
    ] {
        let wgsl: &'static str = Box::leak(format!("{head}{body}").into_boxed_str());
        let err = probe(wgsl).expect_err(what);
        let text = err.to_string();
        assert!(matches!(err, Error::Lowering { .. }), "{text}");
        assert!(text.contains(what) && text.contains("probe.wgsl:4"), "{text}");
    }
}

#[test]
fn a_family_without_float_atomics_is_left_as_it_is() {
    let native = compile(&families::ADAM, &Default::default()).unwrap_or_else(|e| panic!("{e}"));
    let lowered = native.lower_float_atomics().unwrap_or_else(|e| panic!("{e}"));
    assert!(!lowered.float_atomics_lowered());
    assert_eq!(lowered.wgsl(), native.wgsl());
    assert_eq!(lowered.wgsl_constants(), native.wgsl_constants());
}
