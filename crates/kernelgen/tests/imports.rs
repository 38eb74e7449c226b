//! `// #import common/NAME`: shared helpers pasted into families, and every
//! error still naming the file and line it was written at, whether the
//! mistake is in an imported helper or in the family itself.

use yamata_kernelgen::{families, CommonModule, CompiledFamily, Error, KernelSource, Specialization};

/// A helper module with one line per item, so lines are easy to count.
const HELPER: CommonModule = CommonModule {
    name: "common/helper",
    wgsl: "// common/helper: a probe module.\n\
           fn helper_twice(x: u32) -> u32 { return 2u * x; }\n",
};

/// The same, with a second helper the OpenCL C writer refuses on line 3.
const HELPER_CTZ: CommonModule = CommonModule {
    name: "common/helper",
    wgsl: "// common/helper: a probe module.\n\
           fn helper_twice(x: u32) -> u32 { return 2u * x; }\n\
           fn helper_ctz(x: u32) -> u32 { return countTrailingZeros(x); }\n",
};

/// The family's body starts on line 4, after its header and the directive;
/// the expanded text has the helper's three lines in between.
fn family(body: &'static str) -> KernelSource {
    let wgsl: &'static str = Box::leak(
        format!(
            "// probe: a family importing a helper.\n\
             // #import common/helper\n\
             @group(0) @binding(0) var<storage, read_write> out: array<u32>;\n\
             {body}"
        )
        .into_boxed_str(),
    );
    KernelSource { family: "probe", wgsl }
}

fn compile_err(source: &KernelSource, modules: &[CommonModule]) -> String {
    match CompiledFamily::with_modules(source, &Specialization::new(), modules) {
        Ok(_) => panic!("expected an error from:\n{}", source.wgsl),
        Err(e) => e.to_string(),
    }
}

fn opencl_err(source: &KernelSource, modules: &[CommonModule]) -> Error {
    let fam =
        CompiledFamily::with_modules(source, &Specialization::new(), modules).unwrap_or_else(|e| panic!("{e}"));
    match fam.opencl() {
        Ok(p) => panic!("expected an error, got:\n{}", p.source),
        Err(e) => e,
    }
}

#[test]
fn the_helper_is_pasted_after_its_directive_and_compiles() {
    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = helper_twice(out[1]); }\n");
    let fam = CompiledFamily::with_modules(&src, &Specialization::new(), &[HELPER]).unwrap();
    assert_eq!(fam.imports(), ["common/helper"]);
    let wgsl = fam.wgsl();
    let directive = wgsl.find("// #import common/helper\n").unwrap();
    let after = directive + "// #import common/helper\n".len() + "// common/helper: a probe module.\n".len();
    assert_eq!(wgsl.find("fn helper_twice").unwrap(), after);
    assert!(fam.opencl().unwrap().source.contains("kernels/probe.wgsl, kernels/common/helper.wgsl"));
}

#[test]
fn parse_errors_name_the_helper_or_the_family() {
    let broken =
        CommonModule { name: "common/helper", wgsl: "// common/helper\n\nfn helper_twice(x: u32) -> u32 { return 2u * x }\n" };
    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = helper_twice(out[1]); }\n");
    let e = compile_err(&src, &[broken]);
    assert!(e.contains("kernels/common/helper.wgsl:3:"), "{e}");
    assert!(!e.contains("probe.wgsl:"), "{e}");

    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = helper_twice(out[1]) }\n");
    let e = compile_err(&src, &[HELPER]);
    assert!(e.contains("kernels/probe.wgsl:5:"), "{e}");
    assert!(!e.contains("helper.wgsl:"), "{e}");
}

#[test]
fn validation_errors_name_the_helper_or_the_family() {
    // Returning an f32 from a u32 function: valid syntax, invalid types.
    let wrong = CommonModule {
        name: "common/helper",
        wgsl: "// common/helper\nfn helper_twice(x: u32) -> u32 {\n    return f32(x);\n}\n",
    };
    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = helper_twice(out[1]); }\n");
    let e = compile_err(&src, &[wrong]);
    // naga labels the function (from line 2) and the expression (line 3);
    // the excerpt numbers the module's own lines.
    assert!(e.contains("kernels/common/helper.wgsl:2:1"), "{e}");
    assert!(e.contains("3 │ │     return f32(x);"), "{e}");
    assert!(!e.contains("probe.wgsl:"), "{e}");

    let src = family(
        "fn local(x: u32) -> u32 {\n    return f32(x);\n}\n\
         @compute @workgroup_size(1)\nfn main() { out[0] = local(helper_twice(out[1])); }\n",
    );
    let e = compile_err(&src, &[HELPER]);
    assert!(e.contains("kernels/probe.wgsl:4:1"), "{e}");
    assert!(e.contains("5 │ │     return f32(x);"), "{e}");
    assert!(!e.contains("helper.wgsl:"), "{e}");
}

#[test]
fn opencl_writer_errors_name_the_helper_or_the_family() {
    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = helper_ctz(out[1]); }\n");
    let e = opencl_err(&src, &[HELPER_CTZ]).to_string();
    assert!(e.contains("common/helper.wgsl:3: OpenCL C writer: unsupported"), "{e}");
    assert!(e.contains("CountTrailingZeros"), "{e}");

    let src =
        family("@compute @workgroup_size(1)\nfn main() {\n    out[0] = helper_twice(countTrailingZeros(out[1]));\n}\n");
    let e = opencl_err(&src, &[HELPER]).to_string();
    assert!(e.contains("probe.wgsl:6: OpenCL C writer: unsupported"), "{e}");
}

#[test]
fn unknown_modules_and_cycles_name_the_directive() {
    let src = family("@compute @workgroup_size(1)\nfn main() { out[0] = 1u; }\n");
    let e = compile_err(&src, &[]);
    assert_eq!(e, "probe.wgsl:2: unknown module `common/helper` (no modules to import from)");
    let a = CommonModule { name: "common/helper", wgsl: "// #import common/other\n" };
    let b = CommonModule { name: "common/other", wgsl: "\n// #import common/helper\n" };
    let e = compile_err(&src, &[a, b]);
    assert_eq!(e, "common/other.wgsl:2: import cycle: common/helper -> common/other -> common/helper");
}

#[test]
fn shared_helpers_are_written_once_in_kernels_common() {
    // Each helper is defined in its module only, and a module earns its
    // place: at least two families import it.
    let helpers = [
        (families::RANDOM, &["fn pcg(", "fn unit_float("][..]),
        (families::SAMPLE, &["struct Sample {"][..]),
        (families::TRUNC_EXP, &["fn trunc_exp_grad(", "const TRUNC_EXP_CLAMP"][..]),
        (families::HALF, &["fn half_bits(", "fn half_pair(", "const HALF_MAX"][..]),
        (families::BITFIELD, &["fn mip_words(", "fn mip_first_word("][..]),
    ];
    for (module, definitions) in helpers {
        let mut importers = Vec::new();
        for src in families::ALL {
            for d in definitions {
                assert!(!src.wgsl.contains(d), "{}.wgsl defines `{d}` again: import {}", src.family, module.name);
            }
            let fam = yamata_kernelgen::compile(src, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
            if fam.imports().contains(&module.name) {
                for d in definitions {
                    assert_eq!(fam.wgsl().matches(d).count(), 1, "{}: `{d}`", src.family);
                }
                importers.push(src.family);
            }
        }
        for d in definitions {
            assert!(module.wgsl.contains(d), "{} lost `{d}`", module.name);
        }
        assert!(importers.len() >= 2, "{} is imported by {importers:?} only", module.name);
    }
    assert_eq!(families::COMMON, &[families::RANDOM, families::SAMPLE, families::TRUNC_EXP, families::HALF, families::BITFIELD]);
}

#[test]
fn every_file_under_kernels_is_compiled_in() {
    // A .wgsl file the tables do not name would never reach a backend (nor
    // an import: `// #import` resolves against the compiled-in table only).
    let kernels = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../kernels");
    let stems = |dir: std::path::PathBuf| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .filter_map(|e| {
                let p = e.ok()?.path();
                if p.extension()? != "wgsl" {
                    return None;
                }
                Some(p.file_stem()?.to_str()?.to_string())
            })
            .collect();
        v.sort();
        v
    };
    let mut families: Vec<String> = families::ALL.iter().map(|f| f.family.to_string()).collect();
    families.sort();
    assert_eq!(stems(kernels.join(".")), families);
    let mut common: Vec<String> =
        families::COMMON.iter().map(|m| m.name.trim_start_matches("common/").to_string()).collect();
    common.sort();
    assert_eq!(stems(kernels.join("common")), common);
}
