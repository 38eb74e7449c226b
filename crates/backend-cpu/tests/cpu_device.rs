//! The cpu device's `Device` semantics: buffers, Fill/Copy, submissions,
//! timestamps, and the errors every backend must give.

mod common;

use common::{device, dispatch, kernel, kernel_with, upload};
use yamata_compute::kernelgen::families;
use yamata_compute::{
    BackendKind, Command, Device, DeviceType, Error, KernelSource, Specialization, SubmitOptions,
    TypedBuffer,
};
use yamata_reference::primitives::{AxpyParams, FillParams};
use yamata_reference::reduce::SumParams;
use yamata_reference::scan::ScanParams;
use yamata_reference::volume_render::{RayRange, RayResult, RenderParams, Sample};

#[test]
fn devices_lists_one_cpu_device() {
    let list = yamata_backend_cpu::devices().unwrap();
    assert_eq!(list.len(), 1);
    let info = list[0].info();
    assert_eq!(info.backend, BackendKind::Cpu);
    assert_eq!(info.device_type, DeviceType::Cpu);
    assert_eq!(info.name, "yamata reference (host CPU)");
    assert_eq!(info.caps.max_workgroups, [65535; 3]);
    assert_eq!(info.caps.subgroup_size, None);
    assert!(info.caps.float_atomics && info.caps.timestamps);
}

#[test]
fn alloc_write_read() {
    let d = device();
    let b = d.alloc(16).unwrap();
    assert_eq!(b.size(), 16);
    let mut zero = [1u8; 16];
    d.read(&b, 0, &mut zero).unwrap();
    assert_eq!(zero, [0; 16], "fresh buffers are zeroed");
    d.write(&b, 4, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    let mut out = [0u8; 12];
    d.read(&b, 4, &mut out).unwrap();
    assert_eq!(out, [1, 2, 3, 4, 5, 6, 7, 8, 0, 0, 0, 0]);
}

#[test]
fn buffer_range_errors() {
    let d = device();
    for bad in [0, 6] {
        assert!(
            matches!(d.alloc(bad), Err(Error::BufferRange(_))),
            "alloc({bad})"
        );
    }
    assert!(
        matches!(d.alloc(8 << 30), Err(Error::BufferRange(_))),
        "beyond max_buffer_bytes"
    );
    let b = d.alloc(16).unwrap();
    let mut out = [0u8; 8];
    assert!(
        matches!(d.read(&b, 12, &mut out), Err(Error::BufferRange(_))),
        "read past the end"
    );
    assert!(
        matches!(
            d.read(&b, u64::MAX - 3, &mut out),
            Err(Error::BufferRange(_))
        ),
        "offset overflow"
    );
    assert!(
        matches!(d.write(&b, 2, &[0; 4]), Err(Error::BufferRange(_))),
        "misaligned write"
    );
    assert!(
        matches!(d.write(&b, 0, &[0; 3]), Err(Error::BufferRange(_))),
        "partial word"
    );
    let fill = Command::Fill {
        buffer: &b,
        offset: 8,
        size: 12,
        value: 0,
    };
    assert!(matches!(
        d.submit(&[fill], SubmitOptions::default()),
        Err(Error::BufferRange(_))
    ));
}

#[test]
fn fill_and_copy_commands() {
    let d = device();
    let a = upload(&d, &[1u32, 2, 3, 4, 5, 6]);
    let b = TypedBuffer::<u32>::zeroed(&d, 6).unwrap();
    let commands = [
        Command::Fill {
            buffer: a.buffer(),
            offset: 4,
            size: 8,
            value: 0xabcd_0123,
        },
        // Sees the fill: copies a[0..4] = 1, f, f, 4 into b[2..6].
        Command::Copy {
            src: a.buffer(),
            src_offset: 0,
            dst: b.buffer(),
            dst_offset: 8,
            size: 16,
        },
        // Within one buffer, non-overlapping.
        Command::Copy {
            src: a.buffer(),
            src_offset: 0,
            dst: a.buffer(),
            dst_offset: 16,
            size: 8,
        },
    ];
    d.submit(&commands, SubmitOptions::default()).unwrap();
    let f = 0xabcd_0123;
    assert_eq!(a.read(&d).unwrap(), [1, f, f, 4, 1, f]);
    assert_eq!(b.read(&d).unwrap(), [0, 0, 1, f, f, 4]);
    let overlap = Command::Copy {
        src: a.buffer(),
        src_offset: 0,
        dst: a.buffer(),
        dst_offset: 4,
        size: 8,
    };
    assert!(matches!(
        d.submit(&[overlap], SubmitOptions::default()),
        Err(Error::BufferRange(_))
    ));
}

#[test]
fn later_commands_see_earlier_writes_and_timestamps_are_reported() {
    let d = device();
    let fill = kernel(&d, families::PRIMITIVES, "fill");
    let axpy = kernel(&d, families::PRIMITIVES, "axpy");
    let sum = kernel(&d, families::REDUCE, "sum");
    let x = TypedBuffer::<f32>::zeroed(&d, 100).unwrap();
    let y = TypedBuffer::<f32>::zeroed(&d, 100).unwrap();
    let total = upload(&d, &[123.0f32]);
    let fp = FillParams { n: 100, value: 2.0 };
    let ap = AxpyParams { n: 100, a: 3.0 };
    let sp = SumParams { n: 100 };
    let fill_bufs = [x.buffer()];
    let axpy_bufs = [x.buffer(), y.buffer()];
    let sum_bufs = [y.buffer(), total.buffer()];
    let commands = [
        Command::Fill {
            buffer: y.buffer(),
            offset: 0,
            size: 400,
            value: 1.0f32.to_bits(),
        },
        Command::Fill {
            buffer: total.buffer(),
            offset: 0,
            size: 4,
            value: 0,
        },
        Command::Dispatch {
            kernel: &fill,
            buffers: &fill_bufs,
            params: bytemuck::bytes_of(&fp),
            groups: [1, 1, 1],
        },
        Command::Dispatch {
            kernel: &axpy,
            buffers: &axpy_bufs,
            params: bytemuck::bytes_of(&ap),
            groups: [1, 1, 1],
        },
        Command::Dispatch {
            kernel: &sum,
            buffers: &sum_bufs,
            params: bytemuck::bytes_of(&sp),
            groups: [1, 1, 1],
        },
    ];
    let report = d
        .submit(&commands, SubmitOptions { timestamps: true })
        .unwrap();
    // y = 3 * 2 + 1 = 7 everywhere; the sum of 100 of them = 700.
    assert_eq!(y.read(&d).unwrap(), vec![7.0; 100]);
    assert_eq!(total.read(&d).unwrap(), [700.0]);
    assert_eq!(report.command_ns.len(), commands.len());
    assert!(report.command_ns.iter().all(Option::is_some));
    let quiet = d.submit(&commands[..1], SubmitOptions::default()).unwrap();
    assert!(quiet.command_ns.is_empty());
}

#[test]
fn invalid_launches() {
    let d = device();
    let axpy = kernel(&d, families::PRIMITIVES, "axpy");
    let x = TypedBuffer::<f32>::zeroed(&d, 8).unwrap();
    let y = TypedBuffer::<f32>::zeroed(&d, 8).unwrap();
    let ok = AxpyParams { n: 8, a: 1.0 };
    let p = bytemuck::bytes_of(&ok);
    let invalid = |r: yamata_compute::Result<()>, what: &str| match r {
        Err(Error::InvalidLaunch { kernel, reason }) => {
            assert_eq!(kernel, "primitives::axpy", "{what}");
            reason
        }
        other => panic!("{what}: expected InvalidLaunch, got {other:?}"),
    };
    invalid(
        dispatch(&d, &axpy, &[x.buffer()], p, [1, 1, 1]),
        "one buffer for two bindings",
    );
    invalid(
        dispatch(&d, &axpy, &[x.buffer(), y.buffer()], &p[..4], [1, 1, 1]),
        "short parameter block",
    );
    invalid(
        dispatch(&d, &axpy, &[x.buffer(), y.buffer()], p, [0, 1, 1]),
        "no workgroups",
    );
    invalid(
        dispatch(&d, &axpy, &[x.buffer(), y.buffer()], p, [65536, 1, 1]),
        "too many workgroups",
    );
    invalid(
        dispatch(&d, &axpy, &[x.buffer(), x.buffer()], p, [1, 1, 1]),
        "written buffer aliased",
    );
    let r = invalid(
        dispatch(&d, &axpy, &[x.buffer(), y.buffer()], p, [1, 2, 1]),
        "2-D grid",
    );
    assert!(r.contains("groups.x"), "{r}");
    let long = AxpyParams { n: 9, a: 1.0 };
    let r = invalid(
        dispatch(
            &d,
            &axpy,
            &[x.buffer(), y.buffer()],
            bytemuck::bytes_of(&long),
            [1, 1, 1],
        ),
        "n > len",
    );
    assert!(r.contains("axpy_x"), "{r}");

    // Scan: block sums must hold one entry per block below n (a 2-D grid may
    // have spare workgroups, which write nothing); z is not a block axis.
    let scan_k = kernel_with(&d, families::SCAN, "scan_blocks", 4);
    let data = TypedBuffer::<u32>::zeroed(&d, 16).unwrap();
    let out = TypedBuffer::<u32>::zeroed(&d, 16).unwrap();
    let sums = TypedBuffer::<u32>::zeroed(&d, 3).unwrap();
    let short_sums = TypedBuffer::<u32>::zeroed(&d, 2).unwrap();
    let sp = ScanParams { n: 12 };
    let bufs = [data.buffer(), out.buffer(), sums.buffer()];
    assert!(dispatch(&d, &scan_k, &bufs, bytemuck::bytes_of(&sp), [3, 1, 1]).is_ok());
    assert!(dispatch(&d, &scan_k, &bufs, bytemuck::bytes_of(&sp), [2, 2, 1]).is_ok());
    assert!(matches!(
        dispatch(&d, &scan_k, &[data.buffer(), out.buffer(), short_sums.buffer()], bytemuck::bytes_of(&sp), [3, 1, 1]),
        Err(Error::InvalidLaunch { .. })
    ));
    assert!(matches!(
        dispatch(&d, &scan_k, &bufs, bytemuck::bytes_of(&sp), [1, 1, 2]),
        Err(Error::InvalidLaunch { .. })
    ));

    // The sum's tree reduction needs a power-of-two workgroup.
    let sum3 = kernel_with(&d, families::REDUCE, "sum", 3);
    let sp = SumParams { n: 8 };
    assert!(matches!(
        dispatch(
            &d,
            &sum3,
            &[x.buffer(), y.buffer()],
            bytemuck::bytes_of(&sp),
            [1, 1, 1]
        ),
        Err(Error::InvalidLaunch { .. })
    ));
}

#[test]
fn a_failing_submission_runs_nothing() {
    let d = device();
    let fill = kernel(&d, families::PRIMITIVES, "fill");
    let a = upload(&d, &[5u32; 4]);
    let out = TypedBuffer::<f32>::zeroed(&d, 4).unwrap();
    let too_long = FillParams { n: 5, value: 1.0 };
    let bufs = [out.buffer()];
    let commands = [
        Command::Fill {
            buffer: a.buffer(),
            offset: 0,
            size: 16,
            value: 0,
        },
        Command::Dispatch {
            kernel: &fill,
            buffers: &bufs,
            params: bytemuck::bytes_of(&too_long),
            groups: [1, 1, 1],
        },
    ];
    assert!(matches!(
        d.submit(&commands, SubmitOptions::default()),
        Err(Error::InvalidLaunch { .. })
    ));
    assert_eq!(
        a.read(&d).unwrap(),
        [5; 4],
        "the first command must not have run"
    );
}

#[test]
fn rays_outside_the_sample_buffer_are_refused_before_writing() {
    let d = device();
    let fw = kernel(&d, families::VOLUME_RENDER, "forward");
    let samples = upload(
        &d,
        &[Sample {
            sigma: 1.0,
            delta: 1.0,
            ..Default::default()
        }; 4],
    );
    let rays = upload(
        &d,
        &[
            RayRange { first: 0, count: 2 },
            RayRange { first: 3, count: 2 },
        ],
    );
    let bg = TypedBuffer::<f32>::zeroed(&d, 6).unwrap();
    let sentinel = RayResult {
        samples_used: 77,
        ..Default::default()
    };
    let results = upload(&d, &[sentinel; 2]);
    let p = RenderParams {
        n_rays: 2,
        min_transmittance: 0.0,
    };
    let bufs = [
        samples.buffer(),
        rays.buffer(),
        bg.buffer(),
        results.buffer(),
    ];
    match dispatch(&d, &fw, &bufs, bytemuck::bytes_of(&p), [1, 1, 1]) {
        Err(Error::InvalidLaunch { reason, .. }) => assert!(reason.contains("ray 1"), "{reason}"),
        other => panic!("expected InvalidLaunch, got {other:?}"),
    }
    assert_eq!(
        results.read(&d).unwrap(),
        [sentinel; 2],
        "no ray's result may be written"
    );
    // n_rays beyond the rays buffer is refused too.
    let p = RenderParams {
        n_rays: 3,
        min_transmittance: 0.0,
    };
    assert!(matches!(
        dispatch(&d, &fw, &bufs, bytemuck::bytes_of(&p), [1, 1, 1]),
        Err(Error::InvalidLaunch { .. })
    ));
}

#[test]
fn unknown_and_unimplemented_kernels() {
    let d = device();
    let none = Specialization::new();
    assert!(matches!(
        d.kernel(&families::PRIMITIVES, "no_such_entry", &none),
        Err(Error::Kernelgen(_))
    ));
    const CUSTOM: KernelSource = KernelSource {
        family: "custom",
        wgsl: "@group(0) @binding(0) var<storage, read_write> data: array<f32>;\n\
               @compute @workgroup_size(64) fn double(@builtin(global_invocation_id) g: vec3<u32>) {\n\
               if (g.x < arrayLength(&data)) { data[g.x] *= 2.0; } }\n",
    };
    match d.kernel(&CUSTOM, "double", &none) {
        Err(Error::Unsupported {
            kernel, feature, ..
        }) => {
            assert_eq!(kernel, "custom::double");
            assert!(
                feature.contains("a cpu reference implementation of custom::double"),
                "{feature}"
            );
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
    // A kernel named like a known one but with another interface is not run
    // with a stale contract.
    const CHANGED: KernelSource = KernelSource {
        family: "primitives",
        wgsl: "@group(0) @binding(0) var<storage, read_write> data: array<f32>;\n\
               @compute @workgroup_size(64) fn fill(@builtin(global_invocation_id) g: vec3<u32>) {\n\
               if (g.x < arrayLength(&data)) { data[g.x] = 1.0; } }\n",
    };
    match d.kernel(&CHANGED, "fill", &none) {
        Err(Error::Unsupported { feature, .. }) => {
            assert!(feature.contains("interface"), "{feature}")
        }
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn objects_of_another_device_are_refused() {
    let d = device();
    let other = device();
    let theirs = other.alloc(16).unwrap();
    let mut out = [0u8; 4];
    assert!(matches!(
        d.read(&theirs, 0, &mut out),
        Err(Error::ForeignObject(_))
    ));
    let k = kernel(&other, families::PRIMITIVES, "fill");
    let mine = TypedBuffer::<f32>::zeroed(&d, 4).unwrap();
    let p = FillParams { n: 4, value: 1.0 };
    assert!(matches!(
        dispatch(&d, &k, &[mine.buffer()], bytemuck::bytes_of(&p), [1, 1, 1]),
        Err(Error::ForeignObject(_))
    ));
}

#[test]
fn kernels_are_cached_and_usable_from_threads() {
    let d = std::sync::Arc::new(device());
    let handles: Vec<_> = (0..4)
        .map(|t| {
            let d = d.clone();
            std::thread::spawn(move || {
                let k = kernel(&d, families::PRIMITIVES, "fill");
                let out = TypedBuffer::<f32>::zeroed(&*d, 64).unwrap();
                let p = FillParams {
                    n: 64,
                    value: t as f32,
                };
                dispatch(&d, &k, &[out.buffer()], bytemuck::bytes_of(&p), [1, 1, 1]).unwrap();
                out.read(&*d).unwrap() == vec![t as f32; 64]
            })
        })
        .collect();
    for h in handles {
        assert!(h.join().unwrap());
    }
}
