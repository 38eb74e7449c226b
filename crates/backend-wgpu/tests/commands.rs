//! Fill / Copy commands, multi-command submissions, timestamps, host
//! access, and the errors a user can cause.

mod common;

use common::{device, download, raw, uniform_f32, upload, words};
use yamata_compute::kernelgen::families::PRIMITIVES;
use yamata_compute::{
    BackendKind, Command, Device, Error, Specialization, SubmitOptions, TypedBuffer,
};

#[test]
fn reports_a_wgpu_device_with_sane_capabilities() {
    let Some(device) = device() else { return };
    let info = device.info();
    assert_eq!(info.backend, BackendKind::Wgpu);
    assert!(!info.name.is_empty() && !info.driver.is_empty());
    let caps = &info.caps;
    // WebGPU's guaranteed minimums: any adapter wgpu opens has at least these.
    assert!(caps.max_workgroup_invocations >= 256, "{caps:?}");
    assert!(
        caps.max_workgroup_size[0] >= 256 && caps.max_workgroup_size[2] >= 64,
        "{caps:?}"
    );
    assert!(caps.max_workgroups.iter().all(|&g| g >= 65535), "{caps:?}");
    assert!(caps.shared_memory_bytes >= 16384, "{caps:?}");
    assert!(caps.max_buffer_bytes >= 128 << 20, "{caps:?}");
    if let Some(s) = caps.subgroup_size {
        assert!(s.is_power_of_two() && (4..=128).contains(&s), "{caps:?}");
    }
}

#[test]
fn fill_patterns_and_zeroes_in_order() {
    let Some(device) = device() else { return };
    let n = 300_000usize; // > the 1 MiB pattern chunk: the fill repeats its copy
    let buf = upload(&*device, &vec![7u32; n]);
    let pattern = 0xDEAD_BEEF;
    device
        .submit(
            &[
                Command::Fill {
                    buffer: raw(&buf),
                    offset: 0,
                    size: (n * 4) as u64,
                    value: pattern,
                },
                // A zero fill over the middle, after the pattern.
                Command::Fill {
                    buffer: raw(&buf),
                    offset: 400,
                    size: 800,
                    value: 0,
                },
            ],
            SubmitOptions::default(),
        )
        .unwrap();
    let got = download(&*device, &buf);
    for (i, &v) in got.iter().enumerate() {
        let want = if (100..300).contains(&i) { 0 } else { pattern };
        assert_eq!(v, want, "word {i}");
    }
}

#[test]
fn copy_between_and_within_buffers() {
    let Some(device) = device() else { return };
    let a: Vec<u32> = (0..1000).collect();
    let src = upload(&*device, &a);
    let dst = upload(&*device, &vec![0u32; 1000]);
    device
        .submit(
            &[
                Command::Copy {
                    src: raw(&src),
                    src_offset: 40,
                    dst: raw(&dst),
                    dst_offset: 0,
                    size: 400,
                },
                // Within one buffer, disjoint ranges (wgpu itself refuses this).
                Command::Copy {
                    src: raw(&dst),
                    src_offset: 0,
                    dst: raw(&dst),
                    dst_offset: 2000,
                    size: 400,
                },
            ],
            SubmitOptions::default(),
        )
        .unwrap();
    let got = download(&*device, &dst);
    assert_eq!(&got[..100], &a[10..110]);
    assert_eq!(&got[500..600], &a[10..110], "the second copy saw the first");
    assert!(got[100..500].iter().chain(&got[600..]).all(|&v| v == 0));
}

#[test]
fn later_commands_see_earlier_writes() {
    let Some(device) = device() else { return };
    // fill kernel -> copy -> axpy reading the copy -> Fill command over part
    // of it -> axpy again: one submission, each step depends on the last.
    let n = 4096usize;
    let fill = device
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    let axpy = device
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let x = TypedBuffer::<f32>::new(&*device, n).unwrap();
    let x2 = TypedBuffer::<f32>::new(&*device, n).unwrap();
    let y = upload(&*device, &vec![1.0f32; n]);
    let fill_params = words(&[n as u32, 3.0f32.to_bits()]);
    let axpy_params = words(&[n as u32, 2.0f32.to_bits()]);
    let bytes = (n * 4) as u64;
    device
        .submit(
            &[
                Command::Dispatch {
                    kernel: &fill,
                    buffers: &[raw(&x)],
                    params: &fill_params,
                    groups: [4, 1, 1],
                },
                Command::Copy {
                    src: raw(&x),
                    src_offset: 0,
                    dst: raw(&x2),
                    dst_offset: 0,
                    size: bytes,
                },
                Command::Dispatch {
                    kernel: &axpy,
                    buffers: &[raw(&x2), raw(&y)],
                    params: &axpy_params,
                    groups: [4, 1, 1],
                },
                Command::Fill {
                    buffer: raw(&x2),
                    offset: 0,
                    size: bytes / 2,
                    value: 1.0f32.to_bits(),
                },
                Command::Dispatch {
                    kernel: &axpy,
                    buffers: &[raw(&x2), raw(&y)],
                    params: &axpy_params,
                    groups: [4, 1, 1],
                },
            ],
            SubmitOptions::default(),
        )
        .unwrap();
    let got = download(&*device, &y);
    // y = 1 + 2*3 = 7, then + 2*1 (first half) or + 2*3 (second half).
    assert!(
        got[..n / 2].iter().all(|&v| v == 9.0),
        "first half {:?}",
        &got[..4]
    );
    assert!(
        got[n / 2..].iter().all(|&v| v == 13.0),
        "second half {:?}",
        &got[n / 2..n / 2 + 4]
    );
}

#[test]
fn timestamps_measure_each_command() {
    let Some(device) = device() else { return };
    let n = 1 << 18;
    let axpy = device
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let x = upload(&*device, &uniform_f32(n, 3));
    let y = upload(&*device, &vec![0.0f32; n]);
    let tmp = TypedBuffer::<f32>::new(&*device, n).unwrap();
    let params = words(&[n as u32, 0.5f32.to_bits()]);
    let bytes = (n * 4) as u64;
    let commands = [
        Command::Fill {
            buffer: raw(&y),
            offset: 0,
            size: bytes,
            value: 0,
        },
        Command::Dispatch {
            kernel: &axpy,
            buffers: &[raw(&x), raw(&y)],
            params: &params,
            groups: [256, 1, 1],
        },
        Command::Copy {
            src: raw(&y),
            src_offset: 0,
            dst: raw(&tmp),
            dst_offset: 0,
            size: bytes,
        },
        Command::Dispatch {
            kernel: &axpy,
            buffers: &[raw(&x), raw(&tmp)],
            params: &params,
            groups: [256, 1, 1],
        },
    ];
    let report = device
        .submit(&commands, SubmitOptions { timestamps: true })
        .unwrap();
    if device.info().caps.timestamps {
        assert_eq!(report.command_ns.len(), commands.len());
        for i in [1, 3] {
            let ns = report.command_ns[i].expect("dispatches are always timed");
            // 2^18 fmas cannot take no time, nor a minute.
            assert!(ns > 0 && ns < 60_000_000_000, "dispatch {i}: {ns} ns");
        }
    } else {
        assert!(report.command_ns.iter().all(Option::is_none));
    }
    // Timing must not change results.
    let x_host = uniform_f32(n, 3);
    let got = download(&*device, &tmp);
    for i in (0..n).step_by(997) {
        let once = 0.5f32.mul_add(x_host[i], 0.0);
        assert!(
            (got[i] - 2.0 * once).abs() <= 1e-6 * once.abs().max(1.0),
            "tmp[{i}]"
        );
    }
    let plain = device
        .submit(&commands[..1], SubmitOptions::default())
        .unwrap();
    assert!(plain.command_ns.iter().all(Option::is_none));
}

#[test]
fn many_timestamped_commands_span_several_query_sets() {
    let Some(device) = device() else { return };
    if !device.info().caps.timestamps {
        return;
    }
    // 2100 dispatches need 4200 queries: more than one query set holds.
    // Dispatch i fills the first 2100 - i elements with i, so element j ends
    // as 2099 - j only if every dispatch read its own parameter block.
    let n = 2100u32;
    let fill = device
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    let out = TypedBuffer::<f32>::new(&*device, n as usize).unwrap();
    let params: Vec<Vec<u8>> = (0..n)
        .map(|i| words(&[n - i, (i as f32).to_bits()]))
        .collect();
    let bound = [raw(&out)];
    let commands: Vec<_> = params
        .iter()
        .map(|p| Command::Dispatch {
            kernel: &fill,
            buffers: &bound,
            params: p,
            groups: [1, 1, 1],
        })
        .collect();
    let report = device
        .submit(&commands, SubmitOptions { timestamps: true })
        .unwrap();
    assert_eq!(report.command_ns.len(), n as usize);
    assert!(report.command_ns.iter().all(Option::is_some));
    let got = download(&*device, &out);
    for (j, &v) in got.iter().enumerate() {
        assert_eq!(v, (n - 1 - j as u32) as f32, "element {j}");
    }
}

#[test]
fn partial_writes_and_reads_at_offsets() {
    let Some(device) = device() else { return };
    let buf = upload(&*device, &[0u32; 16]);
    device
        .write(raw(&buf), 8, bytemuck::cast_slice(&[5u32, 6, 7]))
        .unwrap();
    let mut out = [0u32; 4];
    device
        .read(raw(&buf), 4, bytemuck::cast_slice_mut(&mut out))
        .unwrap();
    assert_eq!(out, [0, 5, 6, 7]);
    // Empty accesses are fine anywhere in range.
    device.write(raw(&buf), 64, &[]).unwrap();
    device.read(raw(&buf), 0, &mut []).unwrap();
}

#[test]
fn wrong_buffer_count_is_an_invalid_launch() {
    let Some(device) = device() else { return };
    let axpy = device
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let x = upload(&*device, &[1.0f32; 8]);
    let y = upload(&*device, &[2.0f32; 8]);
    let params = words(&[8, 1.0f32.to_bits()]);
    let err = device
        .submit(
            &[
                // A valid command first: nothing may run when a later one is bad.
                Command::Fill {
                    buffer: raw(&y),
                    offset: 0,
                    size: 32,
                    value: 0,
                },
                Command::Dispatch {
                    kernel: &axpy,
                    buffers: &[raw(&x)],
                    params: &params,
                    groups: [1, 1, 1],
                },
            ],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(err, Error::InvalidLaunch { .. }), "{err}");
    assert_eq!(download(&*device, &y), vec![2.0; 8], "nothing was recorded");
    // Wrong parameter size and zero groups are refused too.
    let err = device
        .submit(
            &[Command::Dispatch {
                kernel: &axpy,
                buffers: &[raw(&x), raw(&y)],
                params: &params[..4],
                groups: [1, 1, 1],
            }],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(err, Error::InvalidLaunch { .. }), "{err}");
    let err = device
        .submit(
            &[Command::Dispatch {
                kernel: &axpy,
                buffers: &[raw(&x), raw(&y)],
                params: &params,
                groups: [0, 1, 1],
            }],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(err, Error::InvalidLaunch { .. }), "{err}");
}

#[test]
fn out_of_range_accesses_are_buffer_range_errors() {
    let Some(device) = device() else { return };
    let buf = upload(&*device, &[0u32; 4]);
    let mut out = [0u8; 8];
    assert!(matches!(
        device.read(raw(&buf), 12, &mut out),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        device.read(raw(&buf), 2, &mut out[..4]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(
        device.write(raw(&buf), 16, &[0; 4]),
        Err(Error::BufferRange(_))
    ));
    assert!(matches!(device.alloc(6), Err(Error::BufferRange(_))));
    assert!(matches!(device.alloc(0), Err(Error::BufferRange(_))));
    let too_big = (device.info().caps.max_buffer_bytes + 4).next_multiple_of(4);
    assert!(matches!(device.alloc(too_big), Err(Error::BufferRange(_))));
    let err = device
        .submit(
            &[Command::Fill {
                buffer: raw(&buf),
                offset: 8,
                size: 16,
                value: 1,
            }],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(matches!(err, Error::BufferRange(_)), "{err}");
    let err = device
        .submit(
            &[Command::Copy {
                src: raw(&buf),
                src_offset: 0,
                dst: raw(&buf),
                dst_offset: 4,
                size: 8,
            }],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(
        matches!(err, Error::BufferRange(_)),
        "overlapping copy: {err}"
    );
    // The device still works after all that.
    assert_eq!(download(&*device, &buf), vec![0; 4]);
}

#[test]
fn several_threads_share_the_device() {
    let Some(device) = device() else { return };
    let axpy = device
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    std::thread::scope(|s| {
        for t in 0..4u32 {
            let (device, axpy) = (&device, &axpy);
            s.spawn(move || {
                let n = 2000usize;
                let x = upload(&**device, &vec![t as f32; n]);
                let y = upload(&**device, &vec![1.0f32; n]);
                for _ in 0..5 {
                    let params = words(&[n as u32, 1.0f32.to_bits()]);
                    device
                        .submit(
                            &[Command::Dispatch {
                                kernel: axpy,
                                buffers: &[raw(&x), raw(&y)],
                                params: &params,
                                groups: [8, 1, 1],
                            }],
                            SubmitOptions::default(),
                        )
                        .unwrap();
                }
                assert!(download(&**device, &y)
                    .iter()
                    .all(|&v| v == 1.0 + 5.0 * t as f32));
            });
        }
    });
}

#[test]
fn a_lost_device_gives_errors_not_panics() {
    // A device of its own: destroying it must not disturb the other tests.
    if device().is_none() {
        return;
    }
    let device = yamata_backend_wgpu::open_all().unwrap().remove(0);
    let buf = device.alloc(64).unwrap();
    device.wgpu_device().destroy();
    // WebGPU reports a loss at the next wait, not at the destroy: the first
    // submission fails, and from then on every call does.
    let fill = [Command::Fill {
        buffer: &buf,
        offset: 0,
        size: 64,
        value: 0,
    }];
    let first = device.submit(&fill, SubmitOptions::default()).unwrap_err();
    assert!(matches!(first, Error::Driver { .. }), "{first}");
    let mut out = [0u8; 16];
    let results = [
        device.alloc(64).map(|_| ()),
        device.write(&buf, 0, &[0; 16]),
        device.read(&buf, 0, &mut out),
        device
            .kernel(&PRIMITIVES, "fill", &Specialization::new())
            .map(|_| ()),
        device.submit(&fill, SubmitOptions::default()).map(|_| ()),
    ];
    for (i, r) in results.iter().enumerate() {
        match r {
            Err(Error::Driver { message, .. }) => {
                assert!(message.contains("lost"), "call {i}: {message}")
            }
            other => panic!("call {i} on a destroyed device: {other:?}"),
        }
    }
}
