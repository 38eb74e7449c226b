//! What the wgpu backend is checked for beyond the device contract (in
//! `contract.rs`): WebGPU's guaranteed capabilities, a lost device giving
//! errors rather than panics, and wgpu's own validation errors coming back
//! as `Error::Compile`.

mod common;

use common::{device, download, raw, upload};
use yamata_compute::{BackendKind, Command, Device, Error, Specialization, SubmitOptions};
use yamata_kernels::primitives::Fill;
use yamata_kernels::EntryPoint;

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
fn a_lost_device_gives_errors_not_panics() {
    // A device of its own: destroying it must not disturb the other tests.
    if device().is_none() {
        return;
    }
    let device = yamata_backend_wgpu::open_all().unwrap().remove(0);
    let buf = device.alloc(64).unwrap();
    device.hal().wgpu_device().destroy();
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
        Fill::kernel(&*device, &Specialization::new()).map(|_| ()),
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

/// A kernel binding `n` read-only storage buffers and summing their first words.
fn many_bindings_source(n: usize) -> yamata_compute::KernelSource {
    let mut wgsl = String::new();
    for i in 0..n {
        wgsl += &format!("@group(0) @binding({i}) var<storage, read> b{i}: array<u32>;\n");
    }
    wgsl += &format!("@group(0) @binding({n}) var<storage, read_write> total: array<u32>;\n");
    wgsl += "@compute @workgroup_size(1)\nfn many() {\n    var s = 0u;\n";
    for i in 0..n {
        wgsl += &format!("    s += b{i}[0];\n");
    }
    wgsl += "    total[0] = s;\n}\n";
    yamata_compute::KernelSource {
        family: "many_bindings",
        wgsl: Box::leak(wgsl.into_boxed_str()),
    }
}

#[test]
fn wgpu_validation_errors_become_compile_errors() {
    let Some(device) = device() else { return };
    // 64 storage buffers in one stage is past most devices' limit (WebGPU's
    // default is 8, lavapipe's 32): kernelgen accepts the WGSL, and wgpu's
    // bind group layout validation must come back as Error::Compile, not a
    // panic. Where a device does take 64, the kernel must then work.
    let n = 64;
    let source = many_bindings_source(n);
    match device.kernel(&source, "many", &Specialization::new()) {
        Err(Error::Compile { log, .. }) => {
            eprintln!("{log}");
            assert!(log.contains("storage"), "{log}")
        }
        Err(e) => panic!("expected a compile error, got {e}"),
        Ok(kernel) => {
            let inputs: Vec<_> = (0..n as u32).map(|i| upload(&*device, &[i + 1])).collect();
            let total = upload(&*device, &[0u32]);
            let mut buffers: Vec<_> = inputs.iter().map(raw).collect();
            buffers.push(raw(&total));
            device
                .submit(
                &[Command::Dispatch {
                    kernel: &kernel,
                    buffers: &buffers,
                    params: &[],
                    groups: [1, 1, 1],
                }],
                SubmitOptions::default(),
            )
            .unwrap();
            assert_eq!(download(&*device, &total)[0], (n * (n + 1) / 2) as u32);
        }
    }
}
