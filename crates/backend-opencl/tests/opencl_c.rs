//! What the OpenCL C path is checked for beyond the device contract and the
//! conformance table: programs are built without fast-math (so `fma` is one
//! exact rounding, bit for bit), the writer renames entry points that
//! collide with OpenCL C built-ins, and its lane structs (`float16`
//! values, whole-vector expressions) give each lane's scalar bits.

mod common;

use common::{device, download, values};
use yamata_compute::{Command, Device, Recording, SubmitOptions, TypedBuffer};
use yamata_kernelgen::Specialization;
use yamata_kernels::primitives::{Axpy, AxpyParams};
use yamata_kernels::EntryPoint;

fn spec(workgroup: u32) -> Specialization {
    [("WORKGROUP_SIZE".to_string(), f64::from(workgroup))]
        .into_iter()
        .collect()
}

fn run(d: &dyn Device, commands: &[Command<'_>]) {
    d.submit(commands, SubmitOptions::default()).unwrap();
}

#[test]
fn axpy_is_one_exact_fma_without_fast_math() {
    let Some(d) = device() else { return };
    let kernel = Axpy::kernel(&*d, &spec(64)).unwrap();
    assert_eq!(kernel.workgroup_size(), [64, 1, 1]);
    let n = 5000;
    let (x, y) = (values(n, 10), values(n, 11));
    let (bx, by) = (TypedBuffer::from_slice(&*d, &x).unwrap(), TypedBuffer::from_slice(&*d, &y).unwrap());
    let a = -1.25f32;
    let p = AxpyParams { n: n as u32, a };
    let mut rec = Recording::new();
    kernel.dispatch(&mut rec, &Axpy { axpy_x: &bx, axpy_y: &by }, &p, [7, 1, 1]);
    rec.submit(&*d, SubmitOptions::default()).unwrap();
    let got: Vec<f32> = by.read(&*d).unwrap();
    let want: Vec<f32> = x.iter().zip(&y).map(|(x, y)| a.mul_add(*x, *y)).collect();
    assert_eq!(got, want);
}

#[test]
fn entry_named_like_an_opencl_builtin_runs() {
    // `step` is an OpenCL C built-in, so the writer names the `__kernel`
    // `step_`; the backend must create it by that name.
    let Some(d) = device() else { return };
    const SOURCE: yamata_kernelgen::KernelSource = yamata_kernelgen::KernelSource {
        family: "probe_step",
        wgsl: "@group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
               @compute @workgroup_size(4)\n\
               fn step(@builtin(global_invocation_id) gid: vec3<u32>) { out[gid.x] = f32(gid.x) + 0.5; }\n",
    };
    let kernel = d.kernel(&SOURCE, "step", &Specialization::new()).unwrap();
    let out = d.alloc(4 * 8).unwrap();
    run(&*d, &[Command::Dispatch { kernel: &kernel, buffers: &[&out], params: &[], groups: [2, 1, 1] }]);
    let got: Vec<f32> = download(&*d, &out);
    assert_eq!(got, (0..8).map(|i| i as f32 + 0.5).collect::<Vec<_>>());
}

#[test]
fn lane_structs_compute_what_their_lanes_would() {
    // A struct of 16 f32 is a float16 on OpenCL and a lane-wise compose one
    // vector expression (kernelgen's `opencl/writer/lanes.rs`): the same
    // bits as each lane's scalar code, members in order (`.s0` .. `.sf`),
    // `select` taking the accept value where the condition holds.
    let Some(d) = device() else { return };
    const SOURCE: yamata_kernelgen::KernelSource = yamata_kernelgen::KernelSource {
        family: "probe_lanes",
        wgsl: "struct R { r0: f32, r1: f32, r2: f32, r3: f32, r4: f32, r5: f32, r6: f32, r7: f32,\n\
                   r8: f32, r9: f32, r10: f32, r11: f32, r12: f32, r13: f32, r14: f32, r15: f32 }\n\
               @group(0) @binding(0) var<storage, read> x: array<R>;\n\
               @group(0) @binding(1) var<storage, read_write> out: array<R>;\n\
               fn mad(a: R, w: f32, v: R) -> R {\n\
                   return R(a.r0 + w * v.r0, a.r1 + w * v.r1, a.r2 + w * v.r2, a.r3 + w * v.r3,\n\
                       a.r4 + w * v.r4, a.r5 + w * v.r5, a.r6 + w * v.r6, a.r7 + w * v.r7,\n\
                       a.r8 + w * v.r8, a.r9 + w * v.r9, a.r10 + w * v.r10, a.r11 + w * v.r11,\n\
                       a.r12 + w * v.r12, a.r13 + w * v.r13, a.r14 + w * v.r14, a.r15 + w * v.r15);\n\
               }\n\
               fn mask(g: R, a: R) -> R {\n\
                   return R(select(0.0, g.r0, a.r0 > 0.0), select(0.0, g.r1, a.r1 > 0.0),\n\
                       select(0.0, g.r2, a.r2 > 0.0), select(0.0, g.r3, a.r3 > 0.0),\n\
                       select(0.0, g.r4, a.r4 > 0.0), select(0.0, g.r5, a.r5 > 0.0),\n\
                       select(0.0, g.r6, a.r6 > 0.0), select(0.0, g.r7, a.r7 > 0.0),\n\
                       select(0.0, g.r8, a.r8 > 0.0), select(0.0, g.r9, a.r9 > 0.0),\n\
                       select(0.0, g.r10, a.r10 > 0.0), select(0.0, g.r11, a.r11 > 0.0),\n\
                       select(0.0, g.r12, a.r12 > 0.0), select(0.0, g.r13, a.r13 > 0.0),\n\
                       select(0.0, g.r14, a.r14 > 0.0), select(0.0, g.r15, a.r15 > 0.0));\n\
               }\n\
               fn reverse(v: R) -> R {\n\
                   return R(v.r15, v.r14, v.r13, v.r12, v.r11, v.r10, v.r9, v.r8,\n\
                       v.r7, v.r6, v.r5, v.r4, v.r3, v.r2, v.r1, v.r0);\n\
               }\n\
               @compute @workgroup_size(1)\n\
               fn main() {\n\
                   out[0] = mad(x[0], x[1].r3, x[2]);\n\
                   out[1] = mask(x[0], x[2]);\n\
                   out[2] = reverse(x[1]);\n\
                   out[3] = R();\n\
                   out[3].r10 = x[1].r11;\n\
               }\n",
    };
    let kernel = d.kernel(&SOURCE, "main", &Specialization::new()).unwrap();
    let mut xs = values(48, 21);
    // Signs and zeros for the mask: lanes with a > 0, a = 0, a = -0, a < 0.
    for (i, v) in xs[32..48].iter_mut().enumerate() {
        *v = match i % 4 {
            0 => v.abs() + 0.5,
            1 => 0.0,
            2 => -0.0,
            _ => -v.abs() - 0.5,
        };
    }
    let bx = TypedBuffer::from_slice(&*d, &xs).unwrap();
    let out = d.alloc(4 * 64).unwrap();
    run(&*d, &[Command::Dispatch { kernel: &kernel, buffers: &[bx.buffer(), &out], params: &[], groups: [1, 1, 1] }]);
    let got: Vec<f32> = download(&*d, &out);
    let (a, v, w) = (&xs[0..16], &xs[32..48], xs[16 + 3]);
    for i in 0..16 {
        assert_eq!(got[i].to_bits(), w.mul_add(v[i], a[i]).to_bits(), "mad lane {i}");
        let masked = if v[i] > 0.0 { a[i] } else { 0.0 };
        assert_eq!(got[16 + i].to_bits(), masked.to_bits(), "mask lane {i}");
        assert_eq!(got[32 + i].to_bits(), xs[16 + 15 - i].to_bits(), "reverse lane {i}");
        let member = if i == 10 { xs[16 + 11] } else { 0.0 };
        assert_eq!(got[48 + i].to_bits(), member.to_bits(), "member store lane {i}");
    }
}
