//! What the cpu device does beyond the device contract (`tests/contract.rs`
//! runs that): its name, driver string and limits, fresh buffers zeroed, and
//! the oracle's own refusals (launches a GPU would run out of bounds or
//! with a grid the kernel does not mean, planned for the whole submission
//! before anything runs; entries it has no implementation for).

mod common;

use common::{device, dispatch, kernel, kernel_with, upload};
use yamata_compute::{
    BackendKind, Command, Device, DeviceType, Error, KernelSource, Recording, Specialization,
    SubmitOptions, TypedBuffer,
};
use yamata_kernels::primitives::{Axpy, AxpyParams, Fill, FillParams};
use yamata_kernels::reduce::{Sum, SumParams};
use yamata_kernels::scan::{ScanBlocks, ScanParams};
use yamata_kernels::volume_render::{Forward, RayRange, RayResult, RenderParams, Sample};
use yamata_kernels::{ArrayView, Bindings};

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
    assert!(
        info.driver.starts_with("yamata-backend-cpu ") && info.driver.contains("threads"),
        "{}",
        info.driver
    );
}

#[test]
fn fresh_buffers_are_zeroed() {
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

/// Launches the core accepts (they match the kernel's interface) that the
/// oracle refuses: a grid the kernel does not mean, indices past a buffer.
#[test]
fn launches_out_of_the_kernels_bounds_are_refused() {
    let d = device();
    let axpy = kernel::<Axpy>(&d);
    let x = TypedBuffer::<f32>::zeroed(&d, 8).unwrap();
    let y = TypedBuffer::<f32>::zeroed(&d, 8).unwrap();
    let xy = Axpy { axpy_x: &x, axpy_y: &y };
    let ok = AxpyParams { n: 8, a: 1.0 };
    let invalid = |r: yamata_compute::Result<()>, what: &str| match r {
        Err(Error::InvalidLaunch { kernel, reason }) => {
            assert_eq!(kernel, "primitives::axpy", "{what}");
            reason
        }
        other => panic!("{what}: expected InvalidLaunch, got {other:?}"),
    };
    let r = invalid(dispatch(&d, &axpy, &xy, &ok, [1, 2, 1]), "2-D grid");
    assert!(r.contains("groups.x"), "{r}");
    let long = AxpyParams { n: 9, a: 1.0 };
    let r = invalid(dispatch(&d, &axpy, &xy, &long, [1, 1, 1]), "n > len");
    assert!(r.contains("axpy_x"), "{r}");

    // Scan: block sums must hold one entry per block below n (a 2-D grid may
    // have spare workgroups, which write nothing); z is not a block axis.
    let scan_k = kernel_with::<ScanBlocks>(&d, 4);
    let data = TypedBuffer::<u32>::zeroed(&d, 16).unwrap();
    let out = TypedBuffer::<u32>::zeroed(&d, 16).unwrap();
    let sums = TypedBuffer::<u32>::zeroed(&d, 3).unwrap();
    let short_sums = TypedBuffer::<u32>::zeroed(&d, 2).unwrap();
    let sp = ScanParams { n: 12 };
    let bufs = ScanBlocks { scan_in: &data, scan_out: &out, block_sums: &sums };
    assert!(dispatch(&d, &scan_k, &bufs, &sp, [3, 1, 1]).is_ok());
    assert!(dispatch(&d, &scan_k, &bufs, &sp, [2, 2, 1]).is_ok());
    assert!(matches!(
        dispatch(&d, &scan_k, &ScanBlocks { block_sums: &short_sums, ..bufs }, &sp, [3, 1, 1]),
        Err(Error::InvalidLaunch { .. })
    ));
    assert!(matches!(
        dispatch(&d, &scan_k, &bufs, &sp, [1, 1, 2]),
        Err(Error::InvalidLaunch { .. })
    ));

    // The sum's tree reduction needs a power-of-two workgroup.
    let sum3 = kernel_with::<Sum>(&d, 3);
    let sp = SumParams { n: 8 };
    assert!(matches!(
        dispatch(&d, &sum3, &Sum { sum_in: &x, sum_out: &y }, &sp, [1, 1, 1]),
        Err(Error::InvalidLaunch { .. })
    ));
}

#[test]
fn a_failing_submission_runs_nothing() {
    let d = device();
    let fill = kernel::<Fill>(&d);
    let a = upload(&d, &[5u32; 4]);
    let out = TypedBuffer::<f32>::zeroed(&d, 4).unwrap();
    let too_long = FillParams { n: 5, value: 1.0 };
    let mut rec = Recording::new();
    // All 16 bytes of `a`, then a fill kernel past the end of `out`.
    rec.fill(a.buffer(), 0);
    fill.dispatch(&mut rec, &Fill { fill_out: &out }, &too_long, [1, 1, 1]);
    assert!(matches!(
        rec.submit(&d, SubmitOptions::default()),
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
    let fw = kernel::<Forward>(&d);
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
    let bufs = Forward {
        fw_samples: &samples,
        fw_rays: &rays,
        fw_background: &bg,
        fw_results: &results,
    };
    match dispatch(&d, &fw, &bufs, &p, [1, 1, 1]) {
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
        dispatch(&d, &fw, &bufs, &p, [1, 1, 1]),
        Err(Error::InvalidLaunch { .. })
    ));
}

#[test]
fn unimplemented_kernels_are_unsupported() {
    let d = device();
    let none = Specialization::new();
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

/// The core's checks of buffers against the reflected bindings, on an entry
/// the cpu device implements (the contract checks them on a hand-written
/// kernel, which only the GPU backends build): a runtime array needs a whole
/// number of elements, and at least one; nothing of the submission runs.
#[test]
fn buffers_are_checked_against_the_reflected_bindings() {
    let d = device();
    let fw = kernel::<Forward>(&d);
    let rays = upload(&d, &[RayRange { first: 0, count: 0 }]);
    let bg = TypedBuffer::<f32>::zeroed(&d, 3).unwrap();
    let sentinel = RayResult {
        samples_used: 77,
        ..Default::default()
    };
    let results = upload(&d, &[sentinel]);
    let p = RenderParams {
        n_rays: 1,
        min_transmittance: 0.0,
    };
    let ragged = d.alloc(20).unwrap();
    let short = d.alloc(16).unwrap();
    let samples = upload(&d, &[Sample::default()]);
    let good = Forward { fw_samples: &samples, fw_rays: &rays, fw_background: &bg, fw_results: &results };
    for (bindings, what) in [
        (Forward { fw_samples: ArrayView::assume(&ragged), ..good }, "20 bytes of 24-byte samples"),
        (Forward { fw_results: ArrayView::assume(&short), ..good }, "16 bytes for a 32-byte result"),
    ] {
        let params = bytemuck::bytes_of(&p);
        let bufs = bindings.buffers();
        let commands = [
            Command::Fill { buffer: results.buffer(), offset: 0, size: 4, value: 0 },
            Command::Dispatch { kernel: fw.kernel(), buffers: &bufs, params, groups: [1, 1, 1] },
        ];
        match d.submit(&commands, SubmitOptions::default()) {
            Err(Error::InvalidLaunch { kernel, .. }) => assert_eq!(kernel, "volume_render::forward", "{what}"),
            other => panic!("{what}: expected InvalidLaunch, got {other:?}"),
        }
        assert_eq!(results.read(&d).unwrap(), [sentinel], "{what}: nothing may run");
    }
}

#[test]
fn the_core_counts_submissions_commands_and_host_traffic() {
    let d = device();
    let a = d.alloc(64).unwrap();
    let b = d.alloc(64).unwrap();
    let before = d.traffic();
    d.write(&a, 0, &[1u8; 16]).unwrap();
    let mut out = [0u8; 8];
    d.read(&a, 8, &mut out).unwrap();
    let mut rec = Recording::new();
    rec.fill(&b, 7).copy(&a, &b, 16);
    rec.submit(&d, SubmitOptions::default()).unwrap();
    // An empty submission waits for nothing and is not counted.
    Recording::new().submit(&d, SubmitOptions::default()).unwrap();
    let t = d.traffic().since(&before);
    assert_eq!((t.submissions, t.dispatches, t.fills, t.copies), (1, 0, 1, 1), "{t:?}");
    assert_eq!((t.reads, t.read_bytes, t.writes, t.write_bytes), (1, 8, 1, 16), "{t:?}");
}
