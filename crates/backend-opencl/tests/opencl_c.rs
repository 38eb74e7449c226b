//! What the OpenCL C path is checked for beyond the device contract and the
//! conformance table: programs are built without fast-math (so `fma` is one
//! exact rounding, bit for bit), and the writer renames entry points that
//! collide with OpenCL C built-ins.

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
