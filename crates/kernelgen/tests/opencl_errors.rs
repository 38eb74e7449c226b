//! The OpenCL C writer refuses what it cannot translate, naming the construct
//! and the source line, instead of writing wrong code.

use yamata_kernelgen::{compile, Error, KernelSource, Specialization};

fn opencl_error(wgsl: &'static str) -> Error {
    let src = KernelSource { family: "probe", wgsl };
    let fam = compile(&src, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
    match fam.opencl() {
        Ok(p) => panic!("expected an error, got:\n{}", p.source),
        Err(e) => e,
    }
}

#[test]
fn unsupported_math_names_the_function_and_line() {
    let e = opencl_error(
        "@group(0) @binding(0) var<storage, read_write> out: array<u32>;\n\
         @compute @workgroup_size(1)\n\
         fn main() {\n\
             out[0] = countTrailingZeros(out[1]);\n\
         }\n",
    );
    let msg = e.to_string();
    assert!(msg.contains("CountTrailingZeros"), "{msg}");
    assert!(msg.contains("probe.wgsl:4"), "{msg}");
}

#[test]
fn vec3_followed_by_scalar_is_a_layout_error() {
    // WGSL puts `w` at byte 12, inside OpenCL's 16-byte float3.
    let e = opencl_error(
        "struct P { v: vec3<f32>, w: f32 }\n\
         @group(0) @binding(0) var<storage, read_write> out: array<P>;\n\
         @compute @workgroup_size(1)\n\
         fn main() { out[0].w = 1.0; }\n",
    );
    let msg = e.to_string();
    assert!(msg.contains("layout of struct `P`") && msg.contains("byte 12"), "{msg}");
}

#[test]
fn vector_comparisons_are_refused() {
    let e = opencl_error(
        "@group(0) @binding(0) var<storage, read_write> out: array<vec2<f32>>;\n\
         @compute @workgroup_size(1)\n\
         fn main() { if (all(out[0] < out[1])) { out[2] = out[0]; } }\n",
    );
    assert!(e.to_string().contains("vector"), "{e}");
}

#[test]
fn helpers_receive_the_globals_they_use() {
    let src = KernelSource {
        family: "probe",
        wgsl: "@group(0) @binding(0) var<storage, read_write> data: array<f32>;\n\
               var<workgroup> scratch: array<f32, 4>;\n\
               fn twice(i: u32) -> f32 { scratch[i % 4u] = data[i]; return 2.0 * scratch[i % 4u]; }\n\
               @compute @workgroup_size(4)\n\
               fn main(@builtin(local_invocation_index) i: u32) { data[i] = twice(i) + f32(arrayLength(&data)); }\n",
    };
    let fam = compile(&src, &Specialization::new()).unwrap();
    let c = fam.opencl().unwrap().source;
    assert!(c.contains(", __global float *data, const uint data_len, __local float (*scratch)[4])"), "{c}");
    assert!(c.contains("__local float scratch_storage[4];"), "{c}");
    assert!(c.contains(", data, data_len, scratch)"), "{c}");
    assert!(c.contains("convert_float(data_len)"), "{c}");
}

#[test]
fn entry_points_named_like_opencl_builtins_get_a_legal_kernel_name() {
    // `step` is an OpenCL C built-in: the `__kernel` is renamed, and the
    // program says so (backends create the kernel by `function`).
    let src = KernelSource {
        family: "probe",
        wgsl: "@group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
               @compute @workgroup_size(1)\n\
               fn step() { out[0] = 1.0; }\n",
    };
    let program = compile(&src, &Specialization::new()).unwrap().opencl().unwrap();
    let k = program.kernel("step").expect("the entry point is still found by its WGSL name");
    assert_ne!(k.function, "step");
    assert!(program.source.contains(&format!("void {}(", k.function)), "{}", program.source);
}
