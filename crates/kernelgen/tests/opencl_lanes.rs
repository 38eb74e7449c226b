//! The OpenCL C writer's lane structs: which structs become `float8` /
//! `float16`, and which lane-by-lane composes become whole-vector
//! expressions (and which stay lane by lane). The generated code is run on
//! a driver in yamata-backend-opencl's `tests/opencl_c.rs`.

use yamata_kernelgen::{compile, KernelSource, Specialization};

/// The lane struct the tests share, for `concat!`.
macro_rules! rows8 {
    () => {
        "struct Rows8 { r0: f32, r1: f32, r2: f32, r3: f32, r4: f32, r5: f32, r6: f32, r7: f32 }\n"
    };
}

fn opencl(wgsl: &'static str) -> String {
    let src = KernelSource { family: "probe", wgsl };
    let fam = compile(&src, &Specialization::new()).unwrap_or_else(|e| panic!("{e}"));
    fam.opencl().unwrap_or_else(|e| panic!("{e}")).source
}

/// The definition of the helper `name` in the generated code.
fn body(c: &str, name: &str) -> String {
    // The namer appends `_` to names that end in a digit.
    let defines = |l: &str| (l.contains(&format!(" {name}(")) || l.contains(&format!(" {name}_("))) && l.ends_with(") {");
    let mut lines = c.lines().skip_while(|l| !defines(l));
    let mut out: Vec<&str> = Vec::new();
    for l in lines.by_ref() {
        out.push(l);
        if l == "}" {
            return out.join("\n");
        }
    }
    panic!("no definition of {name} in\n{c}")
}

#[test]
fn a_struct_of_eight_floats_is_a_float8_and_a_lane_wise_compose_one_expression() {
    let wgsl = concat!(
        rows8!(),
        "@group(0) @binding(0) var<storage, read_write> out: array<Rows8>;\n",
        "fn mad8(a: Rows8, w: f32, x: Rows8) -> Rows8 {\n",
        "    return Rows8(a.r0 + w * x.r0, a.r1 + w * x.r1, a.r2 + w * x.r2, a.r3 + w * x.r3,\n",
        "        a.r4 + w * x.r4, a.r5 + w * x.r5, a.r6 + w * x.r6, a.r7 + w * x.r7);\n",
        "}\n",
        "fn relu_mask8(g: Rows8, a: Rows8) -> Rows8 {\n",
        "    return Rows8(select(0.0, g.r0, a.r0 > 0.0), select(0.0, g.r1, a.r1 > 0.0),\n",
        "        select(0.0, g.r2, a.r2 > 0.0), select(0.0, g.r3, a.r3 > 0.0),\n",
        "        select(0.0, g.r4, a.r4 > 0.0), select(0.0, g.r5, a.r5 > 0.0),\n",
        "        select(0.0, g.r6, a.r6 > 0.0), select(0.0, g.r7, a.r7 > 0.0));\n",
        "}\n",
        "fn clamp8(x: Rows8) -> Rows8 {\n",
        "    return Rows8(min(max(x.r0, -1.0), 1.0), min(max(x.r1, -1.0), 1.0), min(max(x.r2, -1.0), 1.0),\n",
        "        min(max(x.r3, -1.0), 1.0), min(max(x.r4, -1.0), 1.0), min(max(x.r5, -1.0), 1.0),\n",
        "        min(max(x.r6, -1.0), 1.0), min(max(x.r7, -1.0), 1.0));\n",
        "}\n",
        "@compute @workgroup_size(1)\n",
        "fn main() {\n",
        "    var z = Rows8();\n",
        "    z.r3 = 2.0;\n",
        "    out[0] = clamp8(relu_mask8(mad8(z, out[1].r2, out[2]), out[3]));\n",
        "}\n",
    );
    let c = opencl(wgsl);
    assert!(c.contains("typedef float8 __attribute__((aligned(4))) Rows8_;"), "{c}");
    assert!(!c.contains("typedef struct {\n    float r0"), "{c}");
    assert!(body(&c, "mad8").contains("return a + (w * x);"), "{}", body(&c, "mad8"));
    assert!(
        body(&c, "relu_mask8").contains("return select(((Rows8_)(0.0f)), g, (a_1 > 0.0f));"),
        "{}",
        body(&c, "relu_mask8")
    );
    assert!(
        body(&c, "clamp8").contains("return fmin(fmax(x_1, ((Rows8_)((-1.0f)))), ((Rows8_)(1.0f)));"),
        "{}",
        body(&c, "clamp8")
    );
    // Members are components: `.s3`, through a place too; the zero value
    // is a splat.
    assert!(c.contains(".s3 = 2.0f;"), "{c}");
    assert!(c.contains(".s2"), "{c}");
    assert!(c.contains("((Rows8_)(0.0f))"), "{c}");
}

#[test]
fn a_compose_that_is_not_lane_wise_stays_lane_by_lane() {
    let wgsl = concat!(
        rows8!(),
        "@group(0) @binding(0) var<storage, read_write> out: array<Rows8>;\n",
        "@group(0) @binding(1) var<storage, read_write> s: array<f32>;\n",
        // Lanes 0 and 1 swapped: lane 0 reads member 1.
        "fn swap01(x: Rows8) -> Rows8 { return Rows8(x.r1, x.r0, x.r2, x.r3, x.r4, x.r5, x.r6, x.r7); }\n",
        // Lane 7 adds where the others multiply.
        "fn mixed(x: Rows8, y: Rows8) -> Rows8 {\n",
        "    return Rows8(x.r0 * y.r0, x.r1 * y.r1, x.r2 * y.r2, x.r3 * y.r3, x.r4 * y.r4, x.r5 * y.r5, x.r6 * y.r6, x.r7 + y.r7);\n",
        "}\n",
        // Loads from a buffer, one a lane.
        "fn gather(i: u32) -> Rows8 { return Rows8(s[i], s[i + 1u], s[i + 2u], s[i + 3u], s[i + 4u], s[i + 5u], s[i + 6u], s[i + 7u]); }\n",
        "@compute @workgroup_size(1)\n",
        "fn main() { out[0] = mixed(swap01(out[1]), gather(0u)); }\n",
    );
    let c = opencl(wgsl);
    assert!(c.contains("typedef float8 __attribute__((aligned(4))) Rows8_;"), "{c}");
    assert!(body(&c, "swap01").contains("((Rows8_)(x.s1, x.s0, x.s2,"), "{}", body(&c, "swap01"));
    assert!(body(&c, "mixed").contains(".s7 + y.s7));"), "{}", body(&c, "mixed"));
    assert!(body(&c, "gather").contains("((Rows8_)("), "{}", body(&c, "gather"));
}

#[test]
fn only_free_standing_structs_of_8_or_16_floats_are_vectors() {
    let wgsl = concat!(
        rows8!(),
        // Inside another struct: its C alignment would move `tail`.
        "struct Holder { head: u32, rows: array<Rows8, 2>, tail: u32 }\n",
        // Not all f32.
        "struct Mixed { a: f32, b: f32, c: f32, d: f32, e: f32, f: f32, g: f32, n: u32 }\n",
        // Four floats: not a lane count (a float4 is 16-byte aligned).
        "struct Four { a: f32, b: f32, c: f32, d: f32 }\n",
        "@group(0) @binding(0) var<storage, read_write> h: array<Holder>;\n",
        "@group(0) @binding(1) var<storage, read_write> m: array<Mixed>;\n",
        "@group(0) @binding(2) var<storage, read_write> q: array<Four>;\n",
        "@compute @workgroup_size(1)\n",
        "fn main() { h[0].rows[1].r2 = f32(m[0].n) + q[0].b; }\n",
    );
    let c = opencl(wgsl);
    assert!(!c.contains("typedef float8"), "{c}");
    assert!(!c.contains("typedef float4 "), "{c}");
    assert!(c.contains("rows[1].r2_"), "{c}");
}
