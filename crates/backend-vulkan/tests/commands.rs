//! Fill/Copy commands, transfers, errors, timestamps, capabilities and
//! object lifetimes on the first Vulkan device.

mod common;

use common::{assert_no_validation_errors, bytes, device, validated};
use yamata_backend_vulkan::{devices_with, validation_layer_active, InstanceOptions};
use yamata_compute::kernelgen::families::PRIMITIVES;
use yamata_compute::{
    BackendKind, Command, DeviceType, Error, Specialization, SubmitOptions, TypedBuffer,
};

#[test]
fn capabilities_are_the_drivers() {
    let Some(dev) = device() else { return };
    let info = dev.info();
    let caps = &info.caps;
    assert_eq!(info.backend, BackendKind::Vulkan);
    assert!(caps.max_workgroup_invocations >= 128, "{caps:?}");
    assert!(caps.max_workgroups.iter().all(|&g| g >= 65535), "{caps:?}");
    assert!(caps.shared_memory_bytes >= 16384, "{caps:?}");
    if info.name.contains("llvmpipe") {
        // Measured on lavapipe (DESIGN.md section 2).
        assert_eq!(info.device_type, DeviceType::Cpu);
        assert_eq!(caps.subgroup_size, Some(8));
        assert!(
            caps.f16 && caps.float_atomics && caps.timestamps,
            "{caps:?}"
        );
        assert!(!caps.cooperative_matrix);
        assert_eq!(caps.shared_memory_bytes, 32 << 10);
        assert_eq!(caps.max_workgroup_invocations, 1024);
        assert_eq!(caps.max_buffer_bytes, 1 << 27, "maxStorageBufferRange");
        assert!(info.driver.contains("Mesa"), "{}", info.driver);
    }
}

#[test]
fn validation_layer_is_on_where_installed() {
    let Some(_dev) = device() else { return };
    let manifest =
        std::path::Path::new("/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json");
    if manifest.exists() {
        assert!(
            validation_layer_active(),
            "the layer is installed but was not enabled"
        );
    } else {
        eprintln!("vulkan-validationlayers not installed: zero validation errors mean little");
    }
}

#[test]
fn write_read_round_trip_with_offsets() {
    let Some(dev) = device() else { return };
    let buf = dev.alloc(64).unwrap();
    let data: Vec<u32> = (0..16).collect();
    dev.write(&buf, 0, bytes(&data)).unwrap();
    dev.write(&buf, 8, bytes(&[100u32, 101])).unwrap();
    let mut all = [0u32; 16];
    dev.read(&buf, 0, bytemuck::cast_slice_mut(&mut all))
        .unwrap();
    let mut want = data.clone();
    want[2] = 100;
    want[3] = 101;
    assert_eq!(all.to_vec(), want);
    let mut tail = [0u32; 3];
    dev.read(&buf, 52, bytemuck::cast_slice_mut(&mut tail))
        .unwrap();
    assert_eq!(tail, [13, 14, 15]);
    // Empty transfers are valid and do nothing.
    dev.write(&buf, 64, &[]).unwrap();
    dev.read(&buf, 0, &mut []).unwrap();
    assert_no_validation_errors();
}

#[test]
fn transfers_larger_than_the_staging_buffer() {
    let Some(dev) = device() else { return };
    // 20 MiB goes through the 16 MiB staging buffer in two pieces.
    let n = 5 << 20;
    let data: Vec<u32> = (0..n as u32).map(|i| i.wrapping_mul(2654435761)).collect();
    let buf = TypedBuffer::from_slice(&*dev, &data).unwrap();
    assert_eq!(buf.read(&*dev).unwrap(), data);
    assert_no_validation_errors();
}

#[test]
fn fill_and_copy_commands() {
    let Some(dev) = device() else { return };
    let a = dev.alloc(256).unwrap();
    let b = dev.alloc(256).unwrap();
    let b_init: Vec<u32> = (0..64).map(|i| 1000 + i).collect();
    dev.write(&b, 0, bytes(&b_init)).unwrap();
    dev.submit(
        &[
            Command::Fill {
                buffer: &a,
                offset: 0,
                size: 256,
                value: 0xdead_beef,
            },
            Command::Fill {
                buffer: &a,
                offset: 16,
                size: 16,
                value: 7,
            },
            // Zero-sized commands are valid no-ops.
            Command::Fill {
                buffer: &a,
                offset: 32,
                size: 0,
                value: 9,
            },
            Command::Copy {
                src: &a,
                src_offset: 0,
                dst: &b,
                dst_offset: 128,
                size: 64,
            },
            Command::Copy {
                src: &a,
                src_offset: 0,
                dst: &b,
                dst_offset: 0,
                size: 0,
            },
            // Copy within one buffer, non-overlapping: b[0..4] = b[32..36] (= a[0..4]).
            Command::Copy {
                src: &b,
                src_offset: 128,
                dst: &b,
                dst_offset: 0,
                size: 16,
            },
        ],
        SubmitOptions::default(),
    )
    .unwrap();
    let mut a_want = vec![0xdead_beefu32; 64];
    a_want[4..8].fill(7);
    let mut b_want = b_init.clone();
    b_want[32..48].copy_from_slice(&a_want[..16]);
    let (head, _) = a_want.split_at(4);
    b_want[..4].copy_from_slice(head);
    let mut got = vec![0u32; 64];
    dev.read(&a, 0, bytemuck::cast_slice_mut(&mut got)).unwrap();
    assert_eq!(got, a_want);
    dev.read(&b, 0, bytemuck::cast_slice_mut(&mut got)).unwrap();
    assert_eq!(got, b_want);
    // A typed zeroed buffer goes through Fill as well.
    let z = TypedBuffer::<f32>::zeroed(&*dev, 10).unwrap();
    assert_eq!(z.read(&*dev).unwrap(), vec![0.0; 10]);
    assert_no_validation_errors();
}

#[test]
fn timestamps_per_command() {
    let Some(dev) = device() else { return };
    let buf = dev.alloc(1 << 20).unwrap();
    let other = dev.alloc(1 << 20).unwrap();
    let cmds = [
        Command::Fill {
            buffer: &buf,
            offset: 0,
            size: 1 << 20,
            value: 1,
        },
        Command::Copy {
            src: &buf,
            src_offset: 0,
            dst: &other,
            dst_offset: 0,
            size: 1 << 20,
        },
        Command::Fill {
            buffer: &buf,
            offset: 0,
            size: 4,
            value: 2,
        },
    ];
    let timed = dev
        .submit(&cmds, SubmitOptions { timestamps: true })
        .unwrap();
    assert_eq!(timed.command_ns.len(), 3);
    eprintln!(
        "fill 1 MiB, copy 1 MiB, fill 4 B: {:?} ns",
        timed.command_ns
    );
    if dev.info().caps.timestamps {
        assert!(
            timed.command_ns.iter().all(Option::is_some),
            "{:?}",
            timed.command_ns
        );
        // Copying a MiB is not free, and not over a second either.
        let copy = timed.command_ns[1].unwrap_or(0);
        assert!(copy > 0 && copy < 1_000_000_000, "copy took {copy} ns");
    } else {
        assert!(timed.command_ns.iter().all(Option::is_none));
    }
    let untimed = dev.submit(&cmds, SubmitOptions::default()).unwrap();
    assert!(untimed.command_ns.is_empty());
    // More commands than the query pool was first made for: it grows.
    let many: Vec<_> = (0..100)
        .map(|i| Command::Fill {
            buffer: &buf,
            offset: 4 * i,
            size: 4,
            value: i as u32,
        })
        .collect();
    let report = dev
        .submit(&many, SubmitOptions { timestamps: true })
        .unwrap();
    assert_eq!(report.command_ns.len(), 100);
    let mut head = [0u32; 100];
    dev.read(&buf, 0, bytemuck::cast_slice_mut(&mut head))
        .unwrap();
    assert!(head.iter().enumerate().all(|(i, &v)| v == i as u32));
    assert_no_validation_errors();
}

#[test]
fn many_dispatches_in_one_submission() {
    let Some(dev) = device() else { return };
    // 40 chained axpy dispatches (more than the descriptor pool's first
    // size), each reading the previous result: y += 1 * x forty times.
    let n = 300usize;
    let x = TypedBuffer::from_slice(&*dev, &vec![1.0f32; n]).unwrap();
    let y = TypedBuffer::from_slice(&*dev, &vec![0.5f32; n]).unwrap();
    let k = dev
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let params = [n as u32, 1.0f32.to_bits()];
    let buffers = [x.buffer(), y.buffer()];
    let cmds: Vec<_> = (0..40)
        .map(|_| Command::Dispatch {
            kernel: &k,
            buffers: &buffers,
            params: bytes(&params),
            groups: [2, 1, 1],
        })
        .collect();
    dev.submit(&cmds, SubmitOptions { timestamps: true })
        .unwrap();
    assert!(y.read(&*dev).unwrap().iter().all(|&v| v == 40.5));
    assert_no_validation_errors();
}

#[test]
fn invalid_launch_records_nothing() {
    let Some(dev) = device() else { return };
    let k = dev
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let x = dev.alloc(64).unwrap();
    let y = dev.alloc(64).unwrap();
    dev.write(&x, 0, bytes(&[5u32; 16])).unwrap();
    let params = [16u32, 1.0f32.to_bits()];
    // A fill that would run first, then a dispatch with one buffer too few:
    // the whole submission is refused before anything is recorded.
    let err = dev
        .submit(
            &[
                Command::Fill {
                    buffer: &x,
                    offset: 0,
                    size: 64,
                    value: 0,
                },
                Command::Dispatch {
                    kernel: &k,
                    buffers: &[&x],
                    params: bytes(&params),
                    groups: [1, 1, 1],
                },
            ],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(err, Error::InvalidLaunch { .. }), "{err}");
    let mut got = [0u32; 16];
    dev.read(&x, 0, bytemuck::cast_slice_mut(&mut got)).unwrap();
    assert_eq!(got, [5; 16], "a refused submission ran its first command");

    let bad_params = dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[&x, &y],
            params: &[0; 4],
            groups: [1, 1, 1],
        }],
        SubmitOptions::default(),
    );
    assert!(
        matches!(bad_params, Err(Error::InvalidLaunch { .. })),
        "{bad_params:?}"
    );
    let no_groups = dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[&x, &y],
            params: bytes(&params),
            groups: [0, 1, 1],
        }],
        SubmitOptions::default(),
    );
    assert!(
        matches!(no_groups, Err(Error::InvalidLaunch { .. })),
        "{no_groups:?}"
    );
    let aliased = dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[&y, &y],
            params: bytes(&params),
            groups: [1, 1, 1],
        }],
        SubmitOptions::default(),
    );
    assert!(
        matches!(aliased, Err(Error::InvalidLaunch { .. })),
        "{aliased:?}"
    );
    assert_no_validation_errors();
}

#[test]
fn out_of_range_accesses_are_buffer_range_errors() {
    let Some(dev) = device() else { return };
    let buf = dev.alloc(16).unwrap();
    let mut out = [0u8; 8];
    assert!(matches!(
        dev.read(&buf, 12, &mut out),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        dev.read(&buf, 2, &mut out[..4]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        dev.read(&buf, u64::MAX - 3, &mut out[..4]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        dev.write(&buf, 16, &[0; 4]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        dev.write(&buf, 0, &[0; 6]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(dev.alloc(0), Err(Error::BufferRange(_))));
    assert!(matches!(dev.alloc(6), Err(Error::BufferRange(_))));
    let fill = dev.submit(
        &[Command::Fill {
            buffer: &buf,
            offset: 8,
            size: 12,
            value: 0,
        }],
        SubmitOptions::default(),
    );
    assert!(matches!(fill, Err(Error::BufferRange(_))), "{fill:?}");
    let copy = dev.submit(
        &[Command::Copy {
            src: &buf,
            src_offset: 0,
            dst: &buf,
            dst_offset: 4,
            size: 8,
        }],
        SubmitOptions::default(),
    );
    assert!(
        matches!(copy, Err(Error::BufferRange(_))),
        "overlapping copy: {copy:?}"
    );
    assert_no_validation_errors();
}

#[test]
fn too_large_allocation_is_out_of_memory() {
    let Some(dev) = device() else { return };
    let err = dev.alloc(1 << 50).unwrap_err();
    assert!(
        matches!(err, Error::OutOfMemory { bytes, .. } if bytes == 1 << 50),
        "{err}"
    );
    assert_no_validation_errors();
}

#[test]
fn objects_of_another_device_are_refused() {
    let Some(dev) = device() else { return };
    let other = devices_with(&validated()).unwrap().remove(0);
    let theirs = other.alloc(16).unwrap();
    let ours = dev.alloc(16).unwrap();
    assert!(matches!(
        dev.write(&theirs, 0, &[0; 4]),
        Err(Error::ForeignObject(_))
    ));
    assert!(matches!(
        dev.read(&theirs, 0, &mut [0; 4]),
        Err(Error::ForeignObject(_))
    ));
    let copy = dev.submit(
        &[Command::Copy {
            src: &theirs,
            src_offset: 0,
            dst: &ours,
            dst_offset: 0,
            size: 16,
        }],
        SubmitOptions::default(),
    );
    assert!(matches!(copy, Err(Error::ForeignObject(_))), "{copy:?}");
    let k = other
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    let run = dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[&ours],
            params: &[0; 8],
            groups: [1, 1, 1],
        }],
        SubmitOptions::default(),
    );
    assert!(matches!(run, Err(Error::ForeignObject(_))), "{run:?}");
    assert_no_validation_errors();
}

#[test]
fn buffers_and_kernels_outlive_their_device() {
    let Some(_) = device() else { return };
    // Dropping the device first must leave buffers and kernels valid to
    // drop later, with every Vulkan object destroyed in order (the
    // validation layer reports leaked or early-destroyed objects).
    let dev = devices_with(&validated()).unwrap().remove(0);
    let buf = TypedBuffer::from_slice(&*dev, &[1.0f32, 2.0]).unwrap();
    let k = dev
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[buf.buffer()],
            params: bytes(&[2u32, 0]),
            groups: [1, 1, 1],
        }],
        SubmitOptions { timestamps: true },
    )
    .unwrap();
    assert_eq!(buf.read(&*dev).unwrap(), vec![0.0, 0.0]);
    drop(dev);
    drop(k);
    drop(buf);
    assert_no_validation_errors();
}

#[test]
fn missing_library_is_a_missing_driver_error() {
    let options = InstanceOptions {
        validation: false,
        library: Some("/nonexistent/libvulkan.so.1".into()),
    };
    let err = devices_with(&options).unwrap_err();
    match err {
        Error::MissingDriver {
            backend,
            what,
            package,
            detail,
        } => {
            assert_eq!(backend, BackendKind::Vulkan);
            assert_eq!(what, "libvulkan.so.1");
            assert_eq!(package, "libvulkan1 mesa-vulkan-drivers");
            assert!(detail.contains("/nonexistent/libvulkan.so.1"), "{detail}");
        }
        other => panic!("expected MissingDriver, got {other}"),
    }
}
