//! The device contract, written once and run on every backend (CubeCL's
//! `testgen` pattern): [`device_contract_tests!`](crate::device_contract_tests)
//! expands, in a backend's `tests/contract.rs`, into one `#[test]` per
//! function of [`contract`], each run on that backend's devices.
//!
//! What the contract covers is what the [`crate::Device`] API promises
//! whatever the backend: allocation sizes; reads and writes at offsets, empty
//! and large ones; fill and copy semantics; order within a submission (each
//! command sees the writes before it) and across submissions; per-dispatch
//! parameter blocks; timestamps, one per command; every kind of invalid
//! launch and access refused before anything runs; objects of another device
//! refused; the kernel cache and specialisation; kernels past the device's
//! limits refused; objects outliving their device; several threads at once.
//! What a backend checks beyond it (capabilities measured on a driver, a
//! driver quirk, a validation layer, a missing library) stays in its own
//! tests, named for what it checks.

use std::sync::Arc;

use crate::{BackendKind, Device};

/// One backend's devices, for the contract tests.
pub trait ContractTarget {
    /// The backend the devices belong to.
    const BACKEND: BackendKind;

    /// The device most tests run on (it may be shared between the tests of
    /// one binary, which run on parallel threads). `None` (after printing
    /// why) skips the test where the driver is missing; a target that must
    /// not skip (CI) panics instead.
    fn device() -> Option<Arc<dyn Device>>;

    /// A second device of the same backend, distinct from [`Self::device`]
    /// (a separate context / logical device): its objects are foreign there.
    fn another_device() -> Arc<dyn Device>;

    /// Whether the device builds any valid WGSL, not only the entry points
    /// of `kernels/` (the contract's hand-written test kernels). The cpu
    /// device runs a Rust implementation per entry point, so it does not.
    const BUILDS_ANY_WGSL: bool = true;

    /// Run at the end of every test (e.g. "the validation layer saw no error").
    fn after_each() {}
}

/// Expand into one `#[test]` per contract check for `$target`, a
/// [`ContractTarget`].
#[macro_export]
macro_rules! device_contract_tests {
    ($target:ty) => {
        $crate::device_contract_tests!(@each $target;
            info_names_the_backend,
            alloc_sizes,
            write_read_at_offsets,
            transfers_of_tens_of_megabytes,
            out_of_range_accesses_are_buffer_range_errors,
            fill_patterns_in_order,
            copies_between_and_within_buffers,
            later_commands_see_earlier_writes,
            many_dispatches_in_one_submission,
            every_dispatch_reads_its_own_parameters,
            timestamps_one_per_command,
            empty_submissions_do_nothing,
            invalid_launches_run_nothing,
            objects_of_another_device_are_refused,
            objects_outlive_their_device,
            kernels_are_cached_by_family_entry_and_specialization,
            specializations_are_applied,
            kernel_writes_what_its_parameters_say_and_no_more,
            unknown_entry_is_a_kernelgen_error,
            kernels_past_the_device_limits_are_unsupported,
            several_threads_share_a_device_and_kernel,
        );
    };
    (@each $target:ty; $($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                $crate::testing::contract::$name::<$target>();
            }
        )*
    };
}

/// The checks; each runs on [`ContractTarget::device`] and ends with
/// [`ContractTarget::after_each`].
pub mod contract {
    use super::ContractTarget;
    use crate::kernelgen::families::{PRIMITIVES, SCAN};
    use crate::{Buffer, Command, Error, KernelSource, Specialization, SubmitOptions, TypedBuffer};

    /// A parameter block of 32-bit words (every kernel's is).
    fn words(w: &[u32]) -> Vec<u8> {
        bytemuck::cast_slice(w).to_vec()
    }

    fn spec(workgroup: u32) -> Specialization {
        [("WORKGROUP_SIZE".to_string(), f64::from(workgroup))].into()
    }

    fn read_u32(device: &dyn crate::Device, buffer: &Buffer) -> Vec<u32> {
        let mut out = vec![0u32; (buffer.size() / 4) as usize];
        device.read(buffer, 0, bytemuck::cast_slice_mut(&mut out)).unwrap();
        out
    }

    fn read_f32(device: &dyn crate::Device, buffer: &Buffer) -> Vec<f32> {
        read_u32(device, buffer).into_iter().map(f32::from_bits).collect()
    }

    fn upload(device: &dyn crate::Device, data: &[u32]) -> Buffer {
        let b = device.alloc(4 * data.len() as u64).unwrap();
        device.write(&b, 0, bytemuck::cast_slice(data)).unwrap();
        b
    }

    fn upload_f32(device: &dyn crate::Device, data: &[f32]) -> Buffer {
        upload(device, &data.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
    }

    fn submit(device: &dyn crate::Device, commands: &[Command<'_>]) {
        device.submit(commands, SubmitOptions::default()).unwrap();
    }

    /// Plain-Rust reference of the `primitives::axpy` entry: `y = a x + y`
    /// with one rounding (WGSL `fma`).
    fn host_axpy(a: f32, x: &[f32], y: &mut [f32]) {
        for (y, x) in y.iter_mut().zip(x) {
            *y = a.mul_add(*x, *y);
        }
    }

    pub fn info_names_the_backend<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let info = device.info();
        assert_eq!(info.backend, T::BACKEND);
        assert!(!info.name.is_empty() && !info.driver.is_empty(), "{info:?}");
        let caps = &info.caps;
        assert!(caps.max_workgroup_invocations >= 64, "{caps:?}");
        assert!(caps.max_workgroups.iter().all(|&g| g >= 1), "{caps:?}");
        assert!(caps.max_buffer_bytes >= 128 << 20, "{caps:?}");
        if let Some(s) = caps.subgroup_size {
            assert!(s.is_power_of_two() && (4..=128).contains(&s), "{caps:?}");
        }
        T::after_each();
    }

    pub fn alloc_sizes<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        assert_eq!(device.alloc(16).unwrap().size(), 16);
        for bad in [0, 6] {
            assert!(matches!(device.alloc(bad), Err(Error::BufferRange(_))), "alloc({bad})");
        }
        // Larger than the device's largest buffer: the size is wrong, whatever memory is free.
        let too_big = (device.info().caps.max_buffer_bytes + 4).next_multiple_of(4);
        assert!(matches!(device.alloc(too_big), Err(Error::BufferRange(_))), "alloc({too_big})");
        assert!(matches!(device.alloc(1 << 50), Err(Error::BufferRange(_))), "alloc(2^50)");
        // Typed buffers keep at least one element and zero through a Fill.
        let z = TypedBuffer::<f32>::zeroed(&*device, 10).unwrap();
        assert_eq!(z.read(&*device).unwrap(), vec![0.0; 10]);
        let empty = TypedBuffer::<u32>::new(&*device, 0).unwrap();
        assert!(empty.is_empty() && empty.buffer().size() == 4);
        assert!(matches!(z.write(&*device, &[1.0; 3]), Err(Error::BufferRange(_))));
        T::after_each();
    }

    pub fn write_read_at_offsets<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let buf = device.alloc(64).unwrap();
        let data: Vec<u32> = (0..16).collect();
        device.write(&buf, 0, bytemuck::cast_slice(&data)).unwrap();
        device.write(&buf, 8, bytemuck::cast_slice(&[100u32, 101])).unwrap();
        let mut want = data.clone();
        want[2] = 100;
        want[3] = 101;
        assert_eq!(read_u32(&*device, &buf), want);
        let mut tail = [0u32; 3];
        device.read(&buf, 52, bytemuck::cast_slice_mut(&mut tail)).unwrap();
        assert_eq!(tail, [13, 14, 15]);
        let mut inner = [0u32; 4];
        device.read(&buf, 4, bytemuck::cast_slice_mut(&mut inner)).unwrap();
        assert_eq!(inner, [1, 100, 101, 4]);
        // Empty transfers are valid anywhere in range (the end included) and do nothing.
        device.write(&buf, 64, &[]).unwrap();
        device.read(&buf, 0, &mut []).unwrap();
        assert_eq!(read_u32(&*device, &buf), want);
        T::after_each();
    }

    pub fn transfers_of_tens_of_megabytes<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        // 20 MiB: more than one staging buffer or transfer chunk holds.
        let n = 5 << 20;
        let data: Vec<u32> = (0..n as u32).map(|i| i.wrapping_mul(2654435761)).collect();
        let buf = TypedBuffer::from_slice(&*device, &data).unwrap();
        assert_eq!(buf.read(&*device).unwrap(), data);
        T::after_each();
    }

    pub fn out_of_range_accesses_are_buffer_range_errors<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let buf = upload(&*device, &[0; 4]);
        let mut out = [0u8; 8];
        let range = |r: crate::Result<()>, what: &str| {
            assert!(matches!(r, Err(Error::BufferRange(_))), "{what}: {r:?}");
        };
        range(device.read(&buf, 12, &mut out), "read past the end");
        range(device.read(&buf, 2, &mut out[..4]), "read at an unaligned offset");
        range(device.read(&buf, u64::MAX - 3, &mut out[..4]), "read whose end overflows");
        range(device.write(&buf, 16, &[0; 4]), "write past the end");
        range(device.write(&buf, 0, &[0; 6]), "write of an unaligned length");
        range(device.write(&buf, u64::MAX - 2, &[0; 4]), "write whose end overflows");
        let fill = Command::Fill { buffer: &buf, offset: 8, size: 12, value: 1 };
        let r = device.submit(&[fill], SubmitOptions::default()).map(drop);
        range(r, "fill past the end");
        let unaligned = Command::Fill { buffer: &buf, offset: 2, size: 4, value: 1 };
        let r = device.submit(&[unaligned], SubmitOptions::default()).map(drop);
        range(r, "fill at an unaligned offset");
        let other = upload(&*device, &[0; 4]);
        let copy = Command::Copy { src: &buf, src_offset: 8, dst: &other, dst_offset: 0, size: 16 };
        let r = device.submit(&[copy], SubmitOptions::default()).map(drop);
        range(r, "copy from past the end");
        let overlap = Command::Copy { src: &buf, src_offset: 0, dst: &buf, dst_offset: 4, size: 8 };
        let r = device.submit(&[overlap], SubmitOptions::default()).map(drop);
        range(r, "copy between overlapping ranges");
        // The device still works after all that, and nothing was written.
        assert_eq!(read_u32(&*device, &buf), vec![0; 4]);
        T::after_each();
    }

    pub fn fill_patterns_in_order<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        // More than 1 MiB: a backend staging the pattern repeats it.
        let n = 300_000usize;
        let buf = upload(&*device, &vec![7u32; n]);
        let pattern = 0xDEAD_BEEF;
        submit(
            &*device,
            &[
                Command::Fill { buffer: &buf, offset: 0, size: (n * 4) as u64, value: pattern },
                // A zero fill over the middle, after the pattern.
                Command::Fill { buffer: &buf, offset: 400, size: 800, value: 0 },
                // The value is a 32-bit pattern, not a byte.
                Command::Fill { buffer: &buf, offset: 1600, size: 8, value: 0x0102_0304 },
                // Zero-sized fills are valid no-ops, even at the end.
                Command::Fill { buffer: &buf, offset: 1200, size: 0, value: 9 },
                Command::Fill { buffer: &buf, offset: (n * 4) as u64, size: 0, value: 9 },
            ],
        );
        let got = read_u32(&*device, &buf);
        for (i, &v) in got.iter().enumerate() {
            let want = match i {
                100..300 => 0,
                400..402 => 0x0102_0304,
                _ => pattern,
            };
            assert_eq!(v, want, "word {i}");
        }
        T::after_each();
    }

    pub fn copies_between_and_within_buffers<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let a: Vec<u32> = (0..1000).collect();
        let src = upload(&*device, &a);
        let dst = upload(&*device, &vec![0u32; 1000]);
        submit(
            &*device,
            &[
                Command::Copy { src: &src, src_offset: 40, dst: &dst, dst_offset: 0, size: 400 },
                // Within one buffer, disjoint ranges, reading what the first copy wrote.
                Command::Copy { src: &dst, src_offset: 0, dst: &dst, dst_offset: 2000, size: 400 },
                // Zero-sized copies are valid no-ops.
                Command::Copy { src: &src, src_offset: 0, dst: &dst, dst_offset: 3000, size: 0 },
            ],
        );
        let got = read_u32(&*device, &dst);
        assert_eq!(&got[..100], &a[10..110]);
        assert_eq!(&got[500..600], &a[10..110], "the second copy saw the first");
        assert!(got[100..500].iter().chain(&got[600..]).all(|&v| v == 0));
        T::after_each();
    }

    pub fn later_commands_see_earlier_writes<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        // fill kernel -> copy -> axpy reading the copy -> Fill command over
        // part of it -> axpy again: one submission, each step depends on the last.
        let n = 4096usize;
        let fill = device.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        let axpy = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        let x = device.alloc(4 * n as u64).unwrap();
        let x2 = device.alloc(4 * n as u64).unwrap();
        let y = upload_f32(&*device, &vec![1.0; n]);
        let fill_params = words(&[n as u32, 3.0f32.to_bits()]);
        let axpy_params = words(&[n as u32, 2.0f32.to_bits()]);
        let bytes = (n * 4) as u64;
        submit(
            &*device,
            &[
                Command::Dispatch { kernel: &fill, buffers: &[&x], params: &fill_params, groups: [4, 1, 1] },
                Command::Copy { src: &x, src_offset: 0, dst: &x2, dst_offset: 0, size: bytes },
                Command::Dispatch { kernel: &axpy, buffers: &[&x2, &y], params: &axpy_params, groups: [4, 1, 1] },
                Command::Fill { buffer: &x2, offset: 0, size: bytes / 2, value: 1.0f32.to_bits() },
                Command::Dispatch { kernel: &axpy, buffers: &[&x2, &y], params: &axpy_params, groups: [4, 1, 1] },
            ],
        );
        let got = read_f32(&*device, &y);
        // y = 1 + 2*3 = 7, then + 2*1 (first half) or + 2*3 (second half).
        assert!(got[..n / 2].iter().all(|&v| v == 9.0), "first half {:?}", &got[..4]);
        assert!(got[n / 2..].iter().all(|&v| v == 13.0), "second half {:?}", &got[n / 2..n / 2 + 4]);
        // And a later submission sees this one's writes (an upload in between).
        device.write(&x2, 0, bytemuck::cast_slice(&vec![0.5f32; n])).unwrap();
        submit(&*device, &[Command::Dispatch { kernel: &axpy, buffers: &[&x2, &y], params: &axpy_params, groups: [4, 1, 1] }]);
        let again = read_f32(&*device, &y);
        assert!(again.iter().zip(&got).all(|(a, g)| *a == g + 1.0), "{:?}", &again[..4]);
        T::after_each();
    }

    pub fn many_dispatches_in_one_submission<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        // 40 chained axpy dispatches (more than a first descriptor pool
        // holds), each reading the previous result: y += 1 * x forty times.
        let n = 300usize;
        let x = upload_f32(&*device, &vec![1.0; n]);
        let y = upload_f32(&*device, &vec![0.5; n]);
        let k = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        let params = words(&[n as u32, 1.0f32.to_bits()]);
        let buffers = [&x, &y];
        let cmds: Vec<_> = (0..40)
            .map(|_| Command::Dispatch { kernel: &k, buffers: &buffers, params: &params, groups: [2, 1, 1] })
            .collect();
        device.submit(&cmds, SubmitOptions { timestamps: true }).unwrap();
        assert!(read_f32(&*device, &y).iter().all(|&v| v == 40.5));
        T::after_each();
    }

    pub fn every_dispatch_reads_its_own_parameters<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        // 2100 dispatches (4200 timestamp queries: more than one query set
        // holds). Dispatch i fills the first 2100 - i elements with i, so
        // element j ends as 2099 - j only if every dispatch read its own
        // parameter block, in order.
        let n = 2100u32;
        let fill = device.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        let out = device.alloc(4 * u64::from(n)).unwrap();
        let params: Vec<Vec<u8>> = (0..n).map(|i| words(&[n - i, (i as f32).to_bits()])).collect();
        let bound = [&out];
        let commands: Vec<_> = params
            .iter()
            .map(|p| Command::Dispatch { kernel: &fill, buffers: &bound, params: p, groups: [1, 1, 1] })
            .collect();
        let report = device.submit(&commands, SubmitOptions { timestamps: true }).unwrap();
        assert_eq!(report.command_ns.len(), n as usize);
        if device.info().caps.timestamps {
            assert!(report.command_ns.iter().all(Option::is_some));
        }
        for (j, &v) in read_f32(&*device, &out).iter().enumerate() {
            assert_eq!(v, (n - 1 - j as u32) as f32, "element {j}");
        }
        T::after_each();
    }

    pub fn timestamps_one_per_command<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let n = 1 << 18;
        let axpy = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        let x_host: Vec<f32> = (0..n).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
        let x = upload_f32(&*device, &x_host);
        let y = upload_f32(&*device, &vec![0.0; n]);
        let tmp = device.alloc(4 * n as u64).unwrap();
        let params = words(&[n as u32, 0.5f32.to_bits()]);
        let bytes = (n * 4) as u64;
        let commands = [
            Command::Fill { buffer: &y, offset: 0, size: bytes, value: 0 },
            Command::Dispatch { kernel: &axpy, buffers: &[&x, &y], params: &params, groups: [256, 1, 1] },
            Command::Copy { src: &y, src_offset: 0, dst: &tmp, dst_offset: 0, size: bytes },
            Command::Dispatch { kernel: &axpy, buffers: &[&x, &tmp], params: &params, groups: [256, 1, 1] },
            Command::Fill { buffer: &y, offset: 0, size: 0, value: 0 },
        ];
        let report = device.submit(&commands, SubmitOptions { timestamps: true }).unwrap();
        eprintln!("fill, axpy, copy, axpy, empty fill: {:?} ns", report.command_ns);
        // One entry per command whether or not the device has timestamps.
        assert_eq!(report.command_ns.len(), commands.len());
        if device.info().caps.timestamps {
            for i in [1, 3] {
                let ns = report.command_ns[i].expect("dispatches are always timed");
                // 2^18 fmas cannot take no time, nor a minute.
                assert!(ns > 0 && ns < 60_000_000_000, "dispatch {i}: {ns} ns");
            }
        } else {
            assert!(report.command_ns.iter().all(Option::is_none));
        }
        // Timing does not change results.
        let mut want = vec![0.0f32; n];
        host_axpy(0.5, &x_host, &mut want);
        host_axpy(0.5, &x_host, &mut want);
        assert_eq!(read_f32(&*device, &tmp), want);
        let untimed = device.submit(&commands, SubmitOptions::default()).unwrap();
        assert!(untimed.command_ns.is_empty());
        // More commands than a first query pool holds: it grows.
        let many: Vec<_> = (0..100)
            .map(|i| Command::Fill { buffer: &y, offset: 4 * i, size: 4, value: i as u32 })
            .collect();
        let report = device.submit(&many, SubmitOptions { timestamps: true }).unwrap();
        assert_eq!(report.command_ns.len(), 100);
        let head = read_u32(&*device, &y);
        assert!(head[..100].iter().enumerate().all(|(i, &v)| v == i as u32));
        T::after_each();
    }

    pub fn empty_submissions_do_nothing<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        for timestamps in [false, true] {
            let report = device.submit(&[], SubmitOptions { timestamps }).unwrap();
            assert!(report.command_ns.is_empty());
        }
        T::after_each();
    }

    pub fn invalid_launches_run_nothing<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let caps = device.info().caps.clone();
        let k = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        let x = upload(&*device, &[5; 16]);
        let y = device.alloc(64).unwrap();
        let params = words(&[16, 1.0f32.to_bits()]);
        let invalid = |commands: &[Command<'_>], what: &str| {
            let r = device.submit(commands, SubmitOptions::default());
            assert!(matches!(r, Err(Error::InvalidLaunch { .. })), "{what}: {r:?}");
        };
        // A fill that would run first, then a dispatch with one buffer too
        // few: the whole submission is refused before anything runs.
        invalid(
            &[
                Command::Fill { buffer: &x, offset: 0, size: 64, value: 0 },
                Command::Dispatch { kernel: &k, buffers: &[&x], params: &params, groups: [1, 1, 1] },
            ],
            "one buffer too few",
        );
        assert_eq!(read_u32(&*device, &x), vec![5; 16], "a refused submission ran its first command");
        let d = |buffers: &[&Buffer], params: &[u8], groups: [u32; 3]| -> crate::Result<()> {
            device.submit(&[Command::Dispatch { kernel: &k, buffers, params, groups }], SubmitOptions::default()).map(drop)
        };
        let is_invalid = |r: crate::Result<()>, what: &str| {
            assert!(matches!(r, Err(Error::InvalidLaunch { .. })), "{what}: {r:?}");
        };
        is_invalid(d(&[&x, &y, &y], &params, [1, 1, 1]), "one buffer too many");
        is_invalid(d(&[&x, &y], &params[..4], [1, 1, 1]), "a short parameter block");
        is_invalid(d(&[&x, &y], &[params.clone(), vec![0; 4]].concat(), [1, 1, 1]), "a long parameter block");
        is_invalid(d(&[&x, &y], &params, [0, 1, 1]), "zero workgroups");
        is_invalid(d(&[&x, &y], &params, [1, 0, 1]), "zero workgroups on axis 1");
        is_invalid(d(&[&y, &y], &params, [1, 1, 1]), "the written buffer bound twice");
        let over = caps.max_workgroups[0].saturating_add(1);
        if over > caps.max_workgroups[0] {
            is_invalid(d(&[&x, &y], &params, [over, 1, 1]), "more workgroups than the device takes");
        }
        // A grid whose invocation ids would not fit in u32.
        is_invalid(d(&[&x, &y], &params, [u32::MAX, 1, 1]), "a grid past 32-bit invocation ids");
        // Buffers against the reflected binding sizes: a fixed-size array
        // needs its whole size; a runtime array a whole number of elements.
        let bindings = KernelSource {
            family: "contract_bindings",
            wgsl: "@group(0) @binding(0) var<storage, read_write> fixed: array<f32, 16>;\n\
                   @group(0) @binding(1) var<storage, read> quads: array<vec4<f32>>;\n\
                   @compute @workgroup_size(1)\n\
                   fn touch() { fixed[0] = quads[0].x; }\n",
        };
        // (A device that runs only the entry points of `kernels/` checks
        // the same core validation on one of those, in its own tests.)
        if T::BUILDS_ANY_WGSL {
            let touch = device.kernel(&bindings, "touch", &Specialization::new()).unwrap();
            let (b16, b20, b32, b64) =
                (device.alloc(16).unwrap(), device.alloc(20).unwrap(), device.alloc(32).unwrap(), device.alloc(64).unwrap());
            let t = |buffers: &[&Buffer]| -> crate::Result<()> {
                device
                    .submit(&[Command::Dispatch { kernel: &touch, buffers, params: &[], groups: [1, 1, 1] }], SubmitOptions::default())
                    .map(drop)
            };
            is_invalid(t(&[&b16, &b32]), "a 16-byte buffer for a 64-byte array");
            is_invalid(t(&[&b64, &b20]), "20 bytes of 16-byte elements");
            t(&[&b64, &b32]).unwrap();
        }
        let sum_in = device.kernel(&SCAN, "scan_blocks", &Specialization::new()).unwrap();
        // Reading and writing the same buffer in one dispatch is aliasing too.
        let scan_params = words(&[16]);
        let r = device.submit(
            &[Command::Dispatch { kernel: &sum_in, buffers: &[&x, &x, &y], params: &scan_params, groups: [1, 1, 1] }],
            SubmitOptions::default(),
        );
        assert!(matches!(r, Err(Error::InvalidLaunch { .. })), "input bound as the output: {r:?}");
        assert_eq!(read_u32(&*device, &x), vec![5; 16], "nothing ran");
        T::after_each();
    }

    pub fn objects_of_another_device_are_refused<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let other = T::another_device();
        let theirs = other.alloc(16).unwrap();
        let ours = device.alloc(16).unwrap();
        let foreign = |r: crate::Result<()>, what: &str| {
            assert!(matches!(r, Err(Error::ForeignObject(_))), "{what}: {r:?}");
        };
        foreign(device.write(&theirs, 0, &[0; 4]), "write");
        foreign(device.read(&theirs, 0, &mut [0; 4]), "read");
        let run = |commands: &[Command<'_>]| device.submit(commands, SubmitOptions::default()).map(drop);
        foreign(run(&[Command::Fill { buffer: &theirs, offset: 0, size: 16, value: 0 }]), "fill");
        foreign(run(&[Command::Copy { src: &theirs, src_offset: 0, dst: &ours, dst_offset: 0, size: 16 }]), "copy from");
        foreign(run(&[Command::Copy { src: &ours, src_offset: 0, dst: &theirs, dst_offset: 0, size: 16 }]), "copy into");
        let params = words(&[4, 0]);
        let their_kernel = other.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        foreign(run(&[Command::Dispatch { kernel: &their_kernel, buffers: &[&ours], params: &params, groups: [1, 1, 1] }]), "their kernel");
        let our_kernel = device.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        foreign(run(&[Command::Dispatch { kernel: &our_kernel, buffers: &[&theirs], params: &params, groups: [1, 1, 1] }]), "their buffer");
        // Each device still works with its own objects.
        run(&[Command::Dispatch { kernel: &our_kernel, buffers: &[&ours], params: &params, groups: [1, 1, 1] }]).unwrap();
        other
            .submit(&[Command::Dispatch { kernel: &their_kernel, buffers: &[&theirs], params: &params, groups: [1, 1, 1] }], SubmitOptions::default())
            .unwrap();
        T::after_each();
    }

    pub fn objects_outlive_their_device<T: ContractTarget>() {
        if T::device().is_none() {
            return;
        }
        // Dropping the device first must leave buffers and kernels valid to
        // drop later, with every API object destroyed in order.
        let dev = T::another_device();
        let buf = TypedBuffer::from_slice(&*dev, &[1.0f32, 2.0]).unwrap();
        let k = dev.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        dev.submit(
            &[Command::Dispatch { kernel: &k, buffers: &[buf.buffer()], params: &words(&[2, 0]), groups: [1, 1, 1] }],
            SubmitOptions { timestamps: true },
        )
        .unwrap();
        assert_eq!(buf.read(&*dev).unwrap(), vec![0.0, 0.0]);
        drop(dev);
        drop(k);
        drop(buf);
        T::after_each();
    }

    pub fn kernels_are_cached_by_family_entry_and_specialization<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let a = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        let b = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        assert!(a.same(&b), "the same kernel asked twice is built once");
        let fill = device.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        assert!(!a.same(&fill), "another entry point is another kernel");
        let small = device.kernel(&PRIMITIVES, "fill", &spec(32)).unwrap();
        let large = device.kernel(&PRIMITIVES, "fill", &spec(128)).unwrap();
        let again = device.kernel(&PRIMITIVES, "fill", &spec(32)).unwrap();
        assert!(small.same(&again) && !small.same(&large) && !small.same(&fill));
        // Another source under the same family name is another kernel.
        let renamed = KernelSource {
            family: PRIMITIVES.family,
            wgsl: Box::leak(format!("{}\n// another text\n", PRIMITIVES.wgsl).into_boxed_str()),
        };
        let other_text = device.kernel(&renamed, "fill", &Specialization::new()).unwrap();
        assert!(!other_text.same(&fill));
        T::after_each();
    }

    pub fn specializations_are_applied<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        for (workgroup, value) in [(32u32, 1.0f32), (128, 2.0), (32, 3.0)] {
            let k = device.kernel(&PRIMITIVES, "fill", &spec(workgroup)).unwrap();
            assert_eq!(k.workgroup_size(), [workgroup, 1, 1]);
            let out = device.alloc(4 * 300).unwrap();
            let p = words(&[300, value.to_bits()]);
            submit(&*device, &[Command::Dispatch { kernel: &k, buffers: &[&out], params: &p, groups: [1, 1, 1] }]);
            assert_eq!(read_f32(&*device, &out), vec![value; 300], "{}", k.name());
        }
        // The scan's block is its workgroup: if the override were not
        // applied, the blocks (and their totals) would be 256 long.
        let k = device.kernel(&SCAN, "scan_blocks", &spec(64)).unwrap();
        assert_eq!(k.workgroup_size(), [64, 1, 1]);
        let n = 3 * 64 + 17;
        let data: Vec<u32> = (0..n as u32).map(|i| (i * 7 + 3) % 11).collect();
        let input = upload(&*device, &data);
        let out = upload(&*device, &vec![u32::MAX; n]);
        let sums = upload(&*device, &[u32::MAX; 4]);
        submit(&*device, &[Command::Dispatch { kernel: &k, buffers: &[&input, &out, &sums], params: &words(&[n as u32]), groups: [4, 1, 1] }]);
        let (mut want, mut want_sums) = (Vec::new(), Vec::new());
        for block in data.chunks(64) {
            let mut acc = 0u32;
            for &v in block {
                want.push(acc);
                acc += v;
            }
            want_sums.push(acc);
        }
        assert_eq!(read_u32(&*device, &out), want, "per-block exclusive scan (block 64)");
        assert_eq!(read_u32(&*device, &sums), want_sums, "block totals (block 64)");
        T::after_each();
    }

    pub fn kernel_writes_what_its_parameters_say_and_no_more<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let kernel = device.kernel(&PRIMITIVES, "fill", &Specialization::new()).unwrap();
        assert_eq!(kernel.workgroup_size(), [256, 1, 1]);
        let out = device.alloc(4 * 1200).unwrap();
        submit(
            &*device,
            &[
                Command::Fill { buffer: &out, offset: 0, size: 4 * 1200, value: (-1.0f32).to_bits() },
                // 2 groups of 256 < 1000: the grid-stride loop covers the rest.
                Command::Dispatch { kernel: &kernel, buffers: &[&out], params: &words(&[1000, 3.5f32.to_bits()]), groups: [2, 1, 1] },
            ],
        );
        let got = read_f32(&*device, &out);
        assert!(got[..1000].iter().all(|&v| v == 3.5) && got[1000..].iter().all(|&v| v == -1.0));
        T::after_each();
    }

    pub fn unknown_entry_is_a_kernelgen_error<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let r = device.kernel(&PRIMITIVES, "no_such_entry", &Specialization::new());
        assert!(matches!(r, Err(Error::Kernelgen(_))), "{r:?}");
        T::after_each();
    }

    pub fn kernels_past_the_device_limits_are_unsupported<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let caps = device.info().caps.clone();
        // kernelgen accepts any size; the device must refuse to build past its limit.
        let too_big = caps.max_workgroup_size[0] + 1;
        match device.kernel(&PRIMITIVES, "axpy", &spec(too_big)) {
            Err(Error::Unsupported { feature, kernel, .. }) => {
                assert!(feature.contains("workgroup") && kernel == "primitives::axpy", "{feature}")
            }
            other => panic!("a {too_big}-wide workgroup: expected Unsupported, got {other:?}"),
        }
        // One invocation, one f32 more workgroup memory than the device has.
        let words = caps.shared_memory_bytes / 4 + 1;
        let wgsl = format!(
            "var<workgroup> big: array<f32, {words}>;\n\
             @group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
             @compute @workgroup_size(1)\n\
             fn hog() {{ big[{last}] = 1.0; workgroupBarrier(); out[0] = big[{last}]; }}\n",
            last = words - 1
        );
        let source = KernelSource { family: "hog", wgsl: Box::leak(wgsl.into_boxed_str()) };
        match device.kernel(&source, "hog", &Specialization::new()) {
            Err(Error::Unsupported { feature, .. }) => assert!(feature.contains("workgroup memory"), "{feature}"),
            other => panic!("expected Unsupported, got {other:?}"),
        }
        T::after_each();
    }

    pub fn several_threads_share_a_device_and_kernel<T: ContractTarget>() {
        let Some(device) = T::device() else { return };
        let axpy = device.kernel(&PRIMITIVES, "axpy", &Specialization::new()).unwrap();
        std::thread::scope(|s| {
            for t in 0..4u32 {
                let (device, axpy) = (&device, &axpy);
                s.spawn(move || {
                    let n = 2000usize;
                    let x = upload_f32(&**device, &vec![t as f32; n]);
                    let y = upload_f32(&**device, &vec![1.0; n]);
                    let params = words(&[n as u32, 1.0f32.to_bits()]);
                    for _ in 0..5 {
                        submit(&**device, &[Command::Dispatch { kernel: axpy, buffers: &[&x, &y], params: &params, groups: [8, 1, 1] }]);
                    }
                    assert!(read_f32(&**device, &y).iter().all(|&v| v == 1.0 + 5.0 * t as f32));
                });
            }
        });
        T::after_each();
    }
}
