//! The backend with hand-written OpenCL C that follows the OpenCL C writer's
//! argument convention (buffers, the uniform block by value, runtime array
//! lengths), launched through real kernel interfaces reflected by kernelgen
//! where there is one. These test the backend independently of the writer.

mod common;

use common::{device, download, upload, values};
use yamata_backend_opencl::{OpenClDevice, Programs};
use yamata_kernels::primitives::{Axpy, AxpyParams, FillParams};
use yamata_kernels::EntryPoint;
use yamata_kernels::reduce::{Sum, SumParams};
use yamata_compute::{BackendKind, Command, Device, DeviceType, Error, Kernel, SubmitOptions};
use yamata_kernelgen::families::{PRIMITIVES, REDUCE};
use yamata_kernelgen::{
    Binding, BindingKind, EntryInterface, OpenClArg, OpenClKernel, OpenClProgram, Specialization,
};

fn spec(workgroup: u32) -> Specialization {
    [("WORKGROUP_SIZE".to_string(), f64::from(workgroup))]
        .into_iter()
        .collect()
}

fn program(source: &str, kernels: &[(&str, Vec<OpenClArg>)]) -> OpenClProgram {
    OpenClProgram {
        source: source.to_string(),
        kernels: kernels
            .iter()
            .map(|(entry, args)| OpenClKernel {
                entry: entry.to_string(),
                function: entry.to_string(),
                args: args.clone(),
            })
            .collect(),
    }
}

fn build(
    device: &OpenClDevice,
    name: &str,
    p: &OpenClProgram,
    interface: EntryInterface,
) -> Kernel {
    let built = device.build_program(name, p).expect("build");
    device
        .kernel_from_program(&built, interface)
        .expect("kernel")
}

const AXPY: &str = r#"
typedef struct { uint n; float a; } AxpyParams;

__kernel __attribute__((reqd_work_group_size(64, 1, 1)))
void axpy(__global const float* x, __global float* y, AxpyParams p, uint y_len) {
    uint stride = (uint)get_num_groups(0) * 64u;
    uint n = min(p.n, y_len);
    for (uint i = (uint)get_global_id(0); i < n; i += stride) {
        y[i] = fma(p.a, x[i], y[i]);
    }
}
"#;

fn axpy_kernel(device: &OpenClDevice) -> Kernel {
    let interface = yamata_kernelgen::compile(&PRIMITIVES, &spec(64))
        .unwrap()
        .interface(<Axpy as EntryPoint>::NAME)
        .unwrap();
    assert_eq!(interface.workgroup_size, [64, 1, 1]);
    let p = program(
        AXPY,
        &[(
            "axpy",
            vec![
                OpenClArg::Buffer { binding: 0 },
                OpenClArg::Buffer { binding: 1 },
                OpenClArg::Uniform {
                    binding: 2,
                    size: 8,
                },
                OpenClArg::ArrayLength {
                    binding: 1,
                    stride: 4,
                },
            ],
        )],
    );
    build(device, "axpy", &p, interface)
}

fn axpy_params(n: u32, a: f32) -> Vec<u8> {
    bytemuck::bytes_of(&AxpyParams { n, a }).to_vec()
}

#[test]
fn device_info_is_honest() {
    let Some(d) = device() else { return };
    let info = d.info();
    assert_eq!(info.backend, BackendKind::OpenCl);
    assert!(!info.name.is_empty());
    let caps = &info.caps;
    assert_eq!(caps.subgroup_size, None);
    assert!(!caps.float_atomics, "OpenCL 1.2 has no float atomics");
    assert!(!caps.cooperative_matrix);
    assert!(
        caps.timestamps,
        "every OpenCL device supports profiling queues"
    );
    assert!(caps.max_workgroup_invocations >= 1);
    assert!(caps.max_workgroup_size.iter().all(|&s| s >= 1));
    // OpenCL 1.2 minimums: 16 KiB local memory on full profile, 128 MiB allocations.
    assert!(caps.shared_memory_bytes >= 16 * 1024, "{caps:?}");
    assert!(caps.max_buffer_bytes >= 128 << 20, "{caps:?}");
    if info.driver.contains("PoCL") && info.name.starts_with("pthread") {
        // This machine's PoCL: a CPU device without fp16 (measured with clinfo).
        assert_eq!(info.device_type, DeviceType::Cpu);
        assert!(!caps.f16);
    }
    println!("{info:#?}");
}

#[test]
fn axpy_matches_plain_rust_exactly() {
    let Some(d) = device() else { return };
    let kernel = axpy_kernel(&d);
    let n = 1000;
    let (x, y) = (values(n, 1), values(n, 2));
    let (bx, by) = (upload(&*d, &x), upload(&*d, &y));
    // 4 groups of 64 < 1000 items: the kernel's grid-stride loop covers the rest.
    let params = axpy_params(n as u32, 0.75);
    d.submit(
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[&bx, &by],
            params: &params,
            groups: [4, 1, 1],
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let got: Vec<f32> = download(&*d, &by);
    // OpenCL's fma and Rust's mul_add are both correctly rounded.
    let want: Vec<f32> = x
        .iter()
        .zip(&y)
        .map(|(x, y)| 0.75f32.mul_add(*x, *y))
        .collect();
    assert_eq!(got, want);
}

const SUM: &str = r#"
typedef struct { uint n; } SumParams;

// f32 atomic add as a compare-exchange loop on the bits (what the writer emits).
void atomic_add_f32(volatile __global float* p, float v) {
    volatile __global uint* bits = (volatile __global uint*)p;
    uint seen = *bits;
    uint expected;
    do {
        expected = seen;
        seen = atomic_cmpxchg(bits, expected, as_uint(as_float(expected) + v));
    } while (seen != expected);
}

__kernel __attribute__((reqd_work_group_size(64, 1, 1)))
void sum(__global const float* input, __global float* out, SumParams p) {
    __local float partial[64];
    uint lid = (uint)get_local_id(0);
    uint stride = (uint)get_num_groups(0) * 64u;
    float acc = 0.0f;
    for (uint i = (uint)get_global_id(0); i < p.n; i += stride) {
        acc += input[i];
    }
    partial[lid] = acc;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint step = 32u; step > 0u; step /= 2u) {
        if (lid < step) {
            partial[lid] += partial[lid + step];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0u) {
        atomic_add_f32(out, partial[0]);
    }
}
"#;

#[test]
fn float_atomic_sum_through_local_memory() {
    let Some(d) = device() else { return };
    let interface = yamata_kernelgen::compile(&REDUCE, &spec(64))
        .unwrap()
        .interface(<Sum as EntryPoint>::NAME)
        .unwrap();
    assert!(interface.uses_float_atomics);
    assert_eq!(interface.workgroup_memory_bytes, 64 * 4);
    let p = program(
        SUM,
        &[(
            "sum",
            vec![
                OpenClArg::Buffer { binding: 0 },
                OpenClArg::Buffer { binding: 1 },
                OpenClArg::Uniform {
                    binding: 2,
                    size: 4,
                },
            ],
        )],
    );
    let kernel = build(&d, "sum", &p, interface);
    let n = 10_000usize;
    let x = values(n, 3);
    let input = upload(&*d, &x);
    let out = d.alloc(4).unwrap();
    let params = SumParams { n: n as u32 };
    // Zero the result and sum in one submission: the dispatch must see the fill.
    d.submit(
        &[
            Command::Fill {
                buffer: &out,
                offset: 0,
                size: 4,
                value: 0,
            },
            Command::Dispatch {
                kernel: &kernel,
                buffers: &[&input, &out],
                params: bytemuck::bytes_of(&params),
                groups: [8, 1, 1],
            },
        ],
        SubmitOptions::default(),
    )
    .unwrap();
    let got: Vec<f32> = download(&*d, &out);
    let want = yamata_reference::reduce::sum(&x);
    // f32 summation of n values in [-1, 1): error bound ~ n * eps * sum|x|,
    // far looser than this; the order differs from the host's, so not exact.
    let bound = (n as f64) * f64::from(f32::EPSILON) * 1.0;
    assert!(
        (f64::from(got[0]) - want).abs() < bound,
        "got {} want {want}",
        got[0]
    );
}

const LENGTH: &str = r#"
typedef struct { uint n; float value; } FillParams;

__kernel __attribute__((reqd_work_group_size(32, 1, 1)))
void fill(__global float* out, FillParams p, uint out_len) {
    uint i = (uint)get_global_id(0);
    if (i < out_len) {
        out[i] = p.value + (float)out_len;
    }
}
"#;

#[test]
fn array_length_is_buffer_size_over_stride() {
    let Some(d) = device() else { return };
    let interface = yamata_kernelgen::compile(&PRIMITIVES, &spec(32))
        .unwrap()
        .interface("fill")
        .unwrap();
    let p = program(
        LENGTH,
        &[(
            "fill",
            vec![
                OpenClArg::Buffer { binding: 0 },
                OpenClArg::Uniform {
                    binding: 1,
                    size: 8,
                },
                OpenClArg::ArrayLength {
                    binding: 0,
                    stride: 4,
                },
            ],
        )],
    );
    let kernel = build(&d, "fill", &p, interface);
    let out = d.alloc(4 * 40).unwrap();
    let params = FillParams { n: 0, value: 0.5 };
    d.submit(
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[&out],
            params: bytemuck::bytes_of(&params),
            groups: [2, 1, 1],
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let got: Vec<f32> = download(&*d, &out);
    assert_eq!(got, vec![40.5f32; 40]);
}

fn storage(binding: u32, kind: BindingKind) -> Binding {
    Binding {
        binding,
        name: format!("b{binding}"),
        kind,
        min_size: 4,
        runtime_array_stride: Some(4),
        atomic: false,
    }
}

fn grid_interface() -> EntryInterface {
    EntryInterface {
        family: "hand".into(),
        entry: "grid".into(),
        workgroup_size: [4, 2, 1],
        bindings: vec![storage(0, BindingKind::StorageReadWrite)],
        workgroup_memory_bytes: 0,
        uses_float_atomics: false,
    }
}

const GRID: &str = r#"
__kernel __attribute__((reqd_work_group_size(4, 2, 1)))
void grid(__global uint* out) {
    uint x = (uint)get_global_id(0);
    uint y = (uint)get_global_id(1);
    uint width = (uint)get_global_size(0);
    out[y * width + x] = x + 1000u * y + 1000000u * (uint)get_num_groups(1);
}
"#;

#[test]
fn two_dimensional_grid_is_groups_times_workgroup() {
    let Some(d) = device() else { return };
    let p = program(GRID, &[("grid", vec![OpenClArg::Buffer { binding: 0 }])]);
    let kernel = build(&d, "grid", &p, grid_interface());
    // 3 x 5 groups of 4 x 2 = 12 x 10 invocations.
    let out = d.alloc(4 * 12 * 10).unwrap();
    d.submit(
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[&out],
            params: &[],
            groups: [3, 5, 1],
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let got: Vec<u32> = download(&*d, &out);
    let want: Vec<u32> = (0..10)
        .flat_map(|y| (0..12).map(move |x| x + 1000 * y + 5_000_000))
        .collect();
    assert_eq!(got, want);
}

#[test]
fn compile_error_carries_source_and_log() {
    let Some(d) = device() else { return };
    let source = "__kernel void broken(__global float* out) { out[0] = undefined_name; }";
    let p = program(
        source,
        &[("broken", vec![OpenClArg::Buffer { binding: 0 }])],
    );
    match d.build_program("broken", &p) {
        Err(Error::Compile {
            generated,
            log,
            target,
            ..
        }) => {
            assert_eq!(generated, source);
            assert!(log.contains("undefined_name"), "log: {log}");
            assert!(target.contains("OpenCL C"));
        }
        other => panic!("expected a compile error, got {other:?}"),
    }
}

#[test]
fn argument_list_disagreeing_with_the_kernel_is_refused() {
    let Some(d) = device() else { return };
    // The `__kernel` takes one argument; the list names two.
    let p = program(
        GRID,
        &[(
            "grid",
            vec![
                OpenClArg::Buffer { binding: 0 },
                OpenClArg::ArrayLength {
                    binding: 0,
                    stride: 4,
                },
            ],
        )],
    );
    let built = d.build_program("grid", &p).unwrap();
    let err = d.kernel_from_program(&built, grid_interface()).unwrap_err();
    assert!(matches!(err, Error::Compile { .. }), "{err}");

    // reqd_work_group_size (4, 2, 1) against an interface saying (8, 1, 1).
    let p = program(GRID, &[("grid", vec![OpenClArg::Buffer { binding: 0 }])]);
    let built = d.build_program("grid", &p).unwrap();
    let mut wrong = grid_interface();
    wrong.workgroup_size = [8, 1, 1];
    let err = d.kernel_from_program(&built, wrong).unwrap_err();
    assert!(
        matches!(err, Error::Compile { ref log, .. } if log.contains("reqd_work_group_size")),
        "{err}"
    );

    // An entry the program does not declare.
    let mut missing = grid_interface();
    missing.entry = "nowhere".into();
    assert!(d.kernel_from_program(&built, missing).is_err());
}

