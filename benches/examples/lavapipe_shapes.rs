//! How a driver's compiler runs one 64x64 dense layer (and a plain stream)
//! written in several shapes: the measurements behind docs/design.md,
//! "What lavapipe's JIT does with a memory access". Each shape is a small
//! WGSL kernel built on the first device of a backend and timed over
//! repeated dispatches (wall time; run it on an idle machine).
//!
//! `cargo build --release --workspace --examples` (the whole workspace, so
//! that no shared dependency's features change), then
//! `target/release/examples/lavapipe_shapes [BACKEND] [FILTER] [REPS]`
//! (BACKEND: vulkan by default; FILTER: shapes whose name contains it).
//!
//! The layer: y_r = relu(W x_r) for 2^16 rows r, one invocation per row
//! (rows across the SIMD lanes), W 64x64 read by every invocation at the
//! same addresses. The shapes differ only in where W is read from (a
//! storage buffer or the uniform block), whether the loops stay loops, and
//! whether the arithmetic is written as dot products or fma chains. The
//! stream: y += 2 x over 2^22 floats, f32 or vec4 elements, with and without
//! a bounds guard.

use yamata::{BackendKind, Buffer, Command, KernelSource, Specialization, SubmitOptions, TypedBuffer};

const ROWS: u32 = 1 << 16;
const STREAM: u32 = 1 << 22;

/// Where the layer's weights are read from.
#[derive(Clone, Copy, PartialEq)]
enum Weights {
    /// `var<storage, read> w: array<vec4<f32>>` (binding 0).
    Storage,
    /// A 16 KiB array in the uniform parameter block.
    Uniform,
}

impl Weights {
    fn decl(self) -> &'static str {
        match self {
            Weights::Storage => {
                "struct P { n: u32, pad: u32, n_j4: u32, pad2: u32 }\n\
                 @group(0) @binding(0) var<storage, read> w: array<vec4<f32>>;\n\
                 @group(0) @binding(3) var<uniform> p: P;\n"
            }
            Weights::Uniform => {
                "struct P { n: u32, pad: u32, n_j4: u32, pad2: u32, w: array<vec4<f32>, 1024> }\n\
                 @group(0) @binding(3) var<uniform> p: P;\n"
            }
        }
    }

    /// The WGSL expression for weight vec4 `index`.
    fn at(self, index: &str) -> String {
        match self {
            Weights::Storage => format!("w[{index}]"),
            Weights::Uniform => format!("p.w[{index}]"),
        }
    }
}

fn layer_header(w: Weights) -> String {
    format!(
        "{}@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;\n\
         @group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;\n\
         @compute @workgroup_size(64)\n\
         fn main(@builtin(global_invocation_id) gid: vec3<u32>) {{\n\
         // No guard: a clamp keeps the kernel free of control flow.\n\
         let r = min(gid.x, p.n - 1u);\n",
        w.decl()
    )
}

/// Loops over the 16 output quads (`j_bound`: a constant, or `p.n_j4`
/// read at run time so that the loop stays a loop) and the 16 input quads,
/// the row in a private array; weight vec4 `4 (16 j4 + k4) + d` holds row
/// 4 j4 + d's columns 4 k4..4 k4 + 3.
fn looped(w: Weights, j_bound: &str) -> String {
    let mut s = layer_header(w);
    s += "  var a: array<vec4<f32>, 16>;\n  for (var i = 0u; i < 16u; i++) { a[i] = x[r * 16u + i]; }\n";
    s += "  var o: array<vec4<f32>, 16>;\n";
    s += &format!("  for (var j4 = 0u; j4 < {j_bound}; j4++) {{\n    var acc = vec4<f32>(0.0);\n");
    s += "    for (var k4 = 0u; k4 < 16u; k4++) {\n      let v = a[k4];\n      let base = (j4 * 16u + k4) * 4u;\n";
    let dots: Vec<String> = (0..4).map(|d| format!("dot({}, v)", w.at(&format!("base + {d}u")))).collect();
    s += &format!("      acc = acc + vec4<f32>({});\n    }}\n", dots.join(", "));
    s += "    o[j4] = max(acc, vec4<f32>(0.0));\n  }\n";
    s += "  for (var i = 0u; i < 16u; i++) { y[r * 16u + i] = o[i]; }\n}\n";
    s
}

/// The same layer written out: no loops, every weight at a constant
/// index; `fma`: as fma chains over the weight vec4 of four outputs'
/// column k (`4 j4 + d`'s weight k at vec4 `64 j4 + k`, lane d), else as
/// `looped`'s dot products.
fn unrolled(w: Weights, fma: bool) -> String {
    let mut s = layer_header(w);
    for i in 0..16 {
        s += &format!("  let a{i} = x[r * 16u + {i}u];\n");
    }
    let lane = ["x", "y", "z", "w"];
    for j4 in 0..16 {
        s += &format!("  var acc{j4} = vec4<f32>(0.0);\n");
        if fma {
            for k in 0..64 {
                let wk = w.at(&format!("{}u", 64 * j4 + k));
                s += &format!("  acc{j4} = fma({wk}, vec4<f32>(a{}.{}), acc{j4});\n", k / 4, lane[k % 4]);
            }
        } else {
            for k4 in 0..16 {
                let dots: Vec<String> =
                    (0..4).map(|d| format!("dot({}, a{k4})", w.at(&format!("{}u", (16 * j4 + k4) * 4 + d)))).collect();
                s += &format!("  acc{j4} = acc{j4} + vec4<f32>({});\n", dots.join(", "));
            }
        }
    }
    for j4 in 0..16 {
        s += &format!("  y[r * 16u + {j4}u] = max(acc{j4}, vec4<f32>(0.0));\n");
    }
    s += "}\n";
    s
}

/// y += 2 x over `STREAM` floats in elements of `per` floats (`ty`: f32 or
/// vec4<f32>), a 2-D grid of exactly one invocation per element.
fn stream(ty: &str, per: u32, guarded: bool) -> String {
    let update = "y[i] = y[i] + 2.0 * x[i];";
    let body = if guarded { format!("if (k < items) {{ {update} }}") } else { update.to_string() };
    format!(
        "struct P {{ n: u32, pad: u32, pad1: u32, pad2: u32 }}\n\
         @group(0) @binding(1) var<storage, read> x: array<{ty}>;\n\
         @group(0) @binding(2) var<storage, read_write> y: array<{ty}>;\n\
         @group(0) @binding(3) var<uniform> p: P;\n\
         @compute @workgroup_size(64)\n\
         fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) g: vec3<u32>) {{\n\
         let items = p.n / {per}u;\n\
         let k = gid.x + gid.y * g.x * 64u;\n\
         let i = min(k, items - 1u);\n\
         {body}\n}}\n"
    )
}

/// The vec4 stream's work in f32 elements: four consecutive scalar
/// accesses an invocation (whether the compiler merges them into one).
fn stream_scalar_quads() -> String {
    "struct P { n: u32, pad: u32, pad1: u32, pad2: u32 }\n\
     @group(0) @binding(1) var<storage, read> x: array<f32>;\n\
     @group(0) @binding(2) var<storage, read_write> y: array<f32>;\n\
     @group(0) @binding(3) var<uniform> p: P;\n\
     @compute @workgroup_size(64)\n\
     fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) g: vec3<u32>) {\n\
     let i = 4u * min(gid.x + gid.y * g.x * 64u, p.n / 4u - 1u);\n\
     y[i] = y[i] + 2.0 * x[i];\n\
     y[i + 1u] = y[i + 1u] + 2.0 * x[i + 1u];\n\
     y[i + 2u] = y[i + 2u] + 2.0 * x[i + 2u];\n\
     y[i + 3u] = y[i + 3u] + 2.0 * x[i + 3u];\n}\n"
        .to_string()
}

struct Shape {
    name: &'static str,
    wgsl: String,
    /// The layer (else the stream).
    layer: bool,
    weights: Weights,
    /// Floats per stream element.
    per: u32,
}

fn shapes() -> Vec<Shape> {
    let layer = |name, wgsl, weights| Shape { name, wgsl, layer: true, weights, per: 1 };
    let stream_shape = |name, ty, guarded, per| Shape { name, wgsl: stream(ty, per, guarded), layer: false, weights: Weights::Storage, per };
    vec![
        layer("layer, storage W, loops (constant bounds)", looped(Weights::Storage, "16u"), Weights::Storage),
        layer("layer, uniform W, loops (constant bounds)", looped(Weights::Uniform, "16u"), Weights::Uniform),
        layer("layer, storage W, output loop bound at run time", looped(Weights::Storage, "p.n_j4"), Weights::Storage),
        layer("layer, uniform W, output loop bound at run time", looped(Weights::Uniform, "p.n_j4"), Weights::Uniform),
        layer("layer, storage W, unrolled, dot", unrolled(Weights::Storage, false), Weights::Storage),
        layer("layer, storage W, unrolled, fma", unrolled(Weights::Storage, true), Weights::Storage),
        layer("layer, uniform W, unrolled, fma", unrolled(Weights::Uniform, true), Weights::Uniform),
        stream_shape("stream, f32", "f32", false, 1),
        stream_shape("stream, f32, guarded", "f32", true, 1),
        stream_shape("stream, vec4", "vec4<f32>", false, 4),
        stream_shape("stream, vec4, guarded", "vec4<f32>", true, 4),
        Shape { name: "stream, four consecutive f32 an invocation", wgsl: stream_scalar_quads(), layer: false, weights: Weights::Storage, per: 4 },
    ]
}

fn params(n: u32, weights: Option<&[f32]>) -> Vec<u8> {
    let mut p: Vec<u8> = [n, 0, 16, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
    if let Some(w) = weights {
        p.extend(w.iter().flat_map(|v| v.to_le_bytes()));
    }
    p
}

fn main() -> yamata::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let backend: BackendKind = match args.first().map(|b| b.parse()) {
        Some(Ok(b)) => b,
        Some(Err(_)) => {
            eprintln!("lavapipe_shapes: `{}` is not a backend (vulkan, wgpu, opencl, cpu)", args[0]);
            std::process::exit(2);
        }
        None => BackendKind::Vulkan,
    };
    let filter = args.get(1).cloned().unwrap_or_default();
    let reps: u32 = args.get(2).and_then(|r| r.parse().ok()).unwrap_or(5).max(1);
    let Some(device) = yamata::probe(backend)?.into_iter().next() else {
        eprintln!("lavapipe_shapes: no {backend} device");
        std::process::exit(2);
    };
    let d = device.as_ref();
    println!("{} ({})", d.info().name, d.info().driver);
    let w: Vec<f32> = (0..4096).map(|i| ((i % 7) as f32 - 3.0) * 0.01).collect();
    let big = (ROWS as usize * 64).max(STREAM as usize);
    let x: Vec<f32> = (0..big).map(|i| (i % 5) as f32 * 0.1).collect();
    let (wb, xb) = (TypedBuffer::from_slice(d, &w)?, TypedBuffer::from_slice(d, &x)?);
    let yb = TypedBuffer::<f32>::zeroed(d, big)?;
    for shape in shapes().into_iter().filter(|s| s.name.contains(filter.as_str())) {
        let family: &'static str = Box::leak(format!("shape_{}", shape.name.replace([' ', ',', '(', ')'], "_")).into_boxed_str());
        let source = KernelSource { family, wgsl: Box::leak(shape.wgsl.into_boxed_str()) };
        let kernel = match d.kernel(&source, "main", &Specialization::new()) {
            Ok(k) => k,
            Err(e) => {
                println!("{:52} not built: {e}", shape.name);
                continue;
            }
        };
        let uniform_w = shape.layer && shape.weights == Weights::Uniform;
        let (p, groups, flops, bytes) = if shape.layer {
            (params(ROWS, uniform_w.then_some(&w[..])), ROWS / 64, f64::from(ROWS) * 64.0 * 64.0 * 2.0, 0.0)
        } else {
            let items = STREAM / shape.per;
            (params(STREAM, None), items / 64, 0.0, f64::from(STREAM) * 12.0)
        };
        let gx = groups.min(65535);
        let grid = [gx, groups.div_ceil(gx), 1];
        let buffers: Vec<&Buffer> =
            if uniform_w || !shape.layer { vec![xb.buffer(), yb.buffer()] } else { vec![wb.buffer(), xb.buffer(), yb.buffer()] };
        let cmd = [Command::Dispatch { kernel: &kernel, buffers: &buffers, params: &p, groups: grid }];
        // The first dispatch compiles (lavapipe builds the pipeline's code then).
        let t0 = std::time::Instant::now();
        d.submit(&cmd, SubmitOptions::default())?;
        let first = t0.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        for _ in 0..reps {
            d.submit(&cmd, SubmitOptions::default())?;
        }
        let dt = t.elapsed().as_secs_f64() / f64::from(reps);
        let rate = if shape.layer { format!("{:7.2} GFLOP/s", flops / dt / 1e9) } else { format!("{:7.2} GB/s", bytes / dt / 1e9) };
        println!("{:52} {:8.2} ms  {rate}  (first dispatch {:.2} s)", shape.name, dt * 1e3, first);
    }
    Ok(())
}
