//! Real kernels from `kernels/*.wgsl`, through kernelgen, on the wgpu
//! device, checked against the `yamata-reference` oracles.

mod common;

use bytemuck::bytes_of;
use common::{device, download, raw, uniform_f32, upload};
use yamata_compute::kernelgen::families::{PRIMITIVES, REDUCE, SCAN, VOLUME_RENDER};
use yamata_compute::ops::primitives::{AxpyParams, FillParams};
use yamata_compute::ops::reduce::SumParams;
use yamata_compute::ops::scan::ScanParams;
use yamata_compute::ops::volume_render::{RayResult, RenderParams, Sample};
use yamata_compute::{
    groups_for, Command, Device, Error, Specialization, SubmitOptions, TypedBuffer,
};
use yamata_reference::reduce;
use yamata_reference::scan::{exclusive_scan, scan_blocks, BlockScan, OffsetParams};
use yamata_reference::volume_render::{forward_rays, RayRange};

fn spec(pairs: &[(&str, f64)]) -> Specialization {
    pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect()
}

fn run(device: &dyn Device, commands: &[Command<'_>]) {
    device
        .submit(commands, SubmitOptions::default())
        .expect("submit");
}

fn axpy_case(device: &dyn Device, spec: &Specialization, n: usize, groups: u32) {
    let kernel = device
        .kernel(&PRIMITIVES, "axpy", spec)
        .expect("axpy builds");
    let x = uniform_f32(n, 1);
    let y0 = uniform_f32(n, 2);
    let a = -1.75f32;
    let xb = upload(device, &x);
    let yb = upload(device, &y0);
    let params = AxpyParams { n: n as u32, a };
    run(
        device,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[raw(&xb), raw(&yb)],
            params: bytes_of(&params),
            groups: [groups, 1, 1],
        }],
    );
    let y = download(device, &yb);
    for i in 0..n {
        // WGSL fma may be fused (one rounding) or not (two): either result
        // is correct, anything else is not.
        let fused = a.mul_add(x[i], y0[i]);
        let unfused = a * x[i] + y0[i];
        assert!(
            y[i] == fused || y[i] == unfused,
            "y[{i}] = {} (fused {fused}, unfused {unfused})",
            y[i]
        );
    }
}

#[test]
fn axpy_matches_rust() {
    let Some(device) = device() else { return };
    // Few groups, so the grid-stride loop runs several times per invocation.
    axpy_case(&*device, &Specialization::new(), 10_000, 3);
}

#[test]
fn axpy_specialized_to_workgroup_128() {
    let Some(device) = device() else { return };
    let s = spec(&[("WORKGROUP_SIZE", 128.0)]);
    let kernel = device.kernel(&PRIMITIVES, "axpy", &s).unwrap();
    assert_eq!(kernel.workgroup_size(), [128, 1, 1]);
    let default = device
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    assert_eq!(default.workgroup_size(), [256, 1, 1]);
    axpy_case(&*device, &s, 1000, 3);
    // Enough groups for one item each.
    axpy_case(
        &*device,
        &s,
        1000,
        groups_for(1000, 128, device.info().caps.max_workgroups[0]),
    );
}

#[test]
fn fill_kernel_writes_every_element() {
    let Some(device) = device() else { return };
    let n = 5000usize;
    let kernel = device
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    let out = upload(&*device, &vec![0.0f32; n + 3]);
    let params = FillParams {
        n: n as u32,
        value: 2.5,
    };
    run(
        &*device,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[raw(&out)],
            params: bytes_of(&params),
            groups: [2, 1, 1],
        }],
    );
    let got = download(&*device, &out);
    assert!(got[..n].iter().all(|&v| v == 2.5), "first n filled");
    assert_eq!(&got[n..], &[0.0; 3], "nothing past n");
}

/// Zero the result and sum in one submission (the fill must land first).
fn device_sum(device: &dyn Device, data: &[f32], groups: u32) -> Result<f32, Error> {
    let kernel = device.kernel(&REDUCE, "sum", &Specialization::new())?;
    let input = upload(device, data);
    // Garbage first: the Fill in the submission must clear it.
    let out = upload(device, &[12345.0f32]);
    let params = SumParams {
        n: data.len() as u32,
    };
    device.submit(
        &[
            Command::Fill {
                buffer: raw(&out),
                offset: 0,
                size: 4,
                value: 0,
            },
            Command::Dispatch {
                kernel: &kernel,
                buffers: &[raw(&input), raw(&out)],
                params: bytes_of(&params),
                groups: [groups, 1, 1],
            },
        ],
        SubmitOptions::default(),
    )?;
    Ok(download(device, &out)[0])
}

#[test]
fn sum_of_small_integers_is_exact() {
    let Some(device) = device() else { return };
    // Integers 0..=3: every partial sum is an integer below 2^24, so f32
    // addition is exact in any order and the result must be exact.
    let data: Vec<f32> = (0..100_000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 30) as f32)
        .collect();
    let want = reduce::sum(&data);
    match device_sum(&*device, &data, 37) {
        Ok(got) => assert_eq!(f64::from(got), want),
        Err(Error::Unsupported { .. }) => assert!(!device.info().caps.float_atomics),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn sum_matches_f64_within_the_rounding_bound() {
    let Some(device) = device() else { return };
    let n = 100_000usize;
    let data = uniform_f32(n, 7);
    let reduce::Summation {
        sum: want, abs_sum, ..
    } = reduce::summation(&data);
    let groups = 16u32;
    let got = match device_sum(&*device, &data, groups) {
        Ok(v) => f64::from(v),
        Err(Error::Unsupported { .. }) => {
            assert!(!device.info().caps.float_atomics);
            return;
        }
        Err(e) => panic!("{e}"),
    };
    // Error model (Higham, recursive summation): every element reaches the
    // result through at most m roundings, m = per-invocation loop length +
    // log2(workgroup) tree levels + one atomic per group, so
    // |err| <= gamma_m * sum|x|, gamma_m = m u / (1 - m u), u = 2^-24.
    let per_invocation = n.div_ceil(groups as usize * 256) as f64;
    let m = per_invocation + 8.0 + f64::from(groups);
    let u = 2f64.powi(-24);
    let bound = m * u / (1.0 - m * u) * abs_sum;
    assert!(
        (got - want).abs() <= bound,
        "sum {got} vs {want}: error {} > bound {bound}",
        (got - want).abs()
    );
    // And the bound is tight enough to catch a lost element (mean 0.5).
    assert!(bound < 0.25, "bound {bound} too loose to be a test");
}

fn scan_case(device: &dyn Device, workgroup: u32) {
    let s = if workgroup == 256 {
        Specialization::new()
    } else {
        spec(&[("WORKGROUP_SIZE", f64::from(workgroup))])
    };
    let kernel = device.kernel(&SCAN, "scan_blocks", &s).unwrap();
    assert_eq!(kernel.workgroup_size(), [workgroup, 1, 1]);
    let block = workgroup as usize;
    let n = 3 * block + 17; // four blocks, the last one partial
    let blocks = n.div_ceil(block);
    let data: Vec<u32> = (0..n as u32).map(|i| (i * 7 + 3) % 11).collect();
    let input = upload(device, &data);
    let out = upload(device, &vec![u32::MAX; n]);
    let sums = upload(device, &vec![u32::MAX; blocks]);
    run(
        device,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[raw(&input), raw(&out), raw(&sums)],
            params: bytes_of(&ScanParams { n: n as u32 }),
            groups: [blocks as u32, 1, 1],
        }],
    );
    let BlockScan {
        scanned: want,
        block_sums: want_sums,
    } = scan_blocks(&data, block);
    assert_eq!(
        download(device, &out),
        want,
        "per-block exclusive scan (block {block})"
    );
    assert_eq!(
        download(device, &sums),
        want_sums,
        "block totals (block {block})"
    );
}

#[test]
fn scan_blocks_matches_rust() {
    let Some(device) = device() else { return };
    scan_case(&*device, 256);
}

#[test]
fn scan_blocks_specialized_to_64_uses_64_element_blocks() {
    let Some(device) = device() else { return };
    // The block size is the workgroup size: if the override were not
    // applied, the blocks (and the totals) would be 256 long and differ.
    scan_case(&*device, 64);
}

#[test]
fn full_scan_in_one_submission() {
    let Some(device) = device() else { return };
    // scan_blocks -> scan of the block totals -> add_block_offsets: each
    // dispatch reads what the previous one wrote, all in one submission.
    let scan = device
        .kernel(&SCAN, "scan_blocks", &Specialization::new())
        .unwrap();
    let add = device
        .kernel(&SCAN, "add_block_offsets", &Specialization::new())
        .unwrap();
    let n: usize = 5 * 256 + 100;
    let blocks = n.div_ceil(256);
    let data: Vec<u32> = (0..n as u32).map(|i| i % 5 + (i >> 7)).collect();
    let input = upload(&*device, &data);
    let out = TypedBuffer::<u32>::zeroed(&*device, n).unwrap();
    let sums = TypedBuffer::<u32>::zeroed(&*device, blocks).unwrap();
    let offsets = TypedBuffer::<u32>::zeroed(&*device, blocks).unwrap();
    let total = TypedBuffer::<u32>::zeroed(&*device, 1).unwrap();
    run(
        &*device,
        &[
            Command::Dispatch {
                kernel: &scan,
                buffers: &[raw(&input), raw(&out), raw(&sums)],
                params: bytes_of(&ScanParams { n: n as u32 }),
                groups: [blocks as u32, 1, 1],
            },
            Command::Dispatch {
                kernel: &scan,
                buffers: &[raw(&sums), raw(&offsets), raw(&total)],
                params: bytes_of(&ScanParams { n: blocks as u32 }),
                groups: [1, 1, 1],
            },
            Command::Dispatch {
                kernel: &add,
                buffers: &[raw(&out), raw(&offsets)],
                params: bytes_of(&OffsetParams { n: n as u32 }),
                groups: [blocks as u32, 1, 1],
            },
        ],
    );
    assert_eq!(download(&*device, &out), exclusive_scan(&data));
    // The total of the whole input, taken as one block.
    assert_eq!(download(&*device, &total), scan_blocks(&data, n).block_sums);
}

#[test]
fn volume_render_forward_matches_rust() {
    let Some(device) = device() else { return };
    let kernel = device
        .kernel(&VOLUME_RENDER, "forward", &Specialization::new())
        .unwrap();
    let counts = [12usize, 0, 5, 30, 8];
    let mut samples = Vec::new();
    let mut rays = Vec::new();
    let noise = uniform_f32(counts.iter().sum::<usize>() * 4, 11);
    let mut q = noise.iter().copied();
    let mut next = || q.next().unwrap();
    for (ray, &count) in counts.iter().enumerate() {
        rays.push(RayRange {
            first: samples.len() as u32,
            count: count as u32,
        });
        let mut t = 0.1f32;
        for k in 0..count {
            let delta = 0.05 + 0.1 * next();
            // Ray 3 hits a wall at its 4th sample: early termination.
            let sigma = if ray == 3 && k == 3 {
                1.0e4
            } else {
                3.0 * next()
            };
            samples.push(Sample {
                sigma,
                r: next(),
                g: next(),
                b: 0.5,
                delta,
                t,
            });
            t += delta;
        }
    }
    let background: Vec<f32> = (0..counts.len() * 3)
        .map(|i| (i % 3) as f32 * 0.5)
        .collect();
    let min_t = 1e-4f32;
    let sb = upload(&*device, &samples);
    let rb = upload(&*device, &rays);
    let bb = upload(&*device, &background);
    let out = TypedBuffer::<RayResult>::zeroed(&*device, counts.len()).unwrap();
    run(
        &*device,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[raw(&sb), raw(&rb), raw(&bb), raw(&out)],
            params: bytes_of(&RenderParams {
                n_rays: counts.len() as u32,
                min_transmittance: min_t,
            }),
            groups: [1, 1, 1],
        }],
    );
    let got = download(&*device, &out);
    // NeRF eq. 3 in f64, with the kernel's early termination rule.
    let reference = forward_rays(&samples, &rays, &background, min_t).unwrap();
    assert_eq!(got.len(), reference.len());
    for (ray, (g, r)) in got.iter().zip(&reference).enumerate() {
        assert_eq!(
            g.samples_used as usize, r.samples_used,
            "ray {ray}: samples used"
        );
        let values = [g.r, g.g, g.b, g.opacity, g.depth, g.transmittance];
        let want = [
            r.color[0],
            r.color[1],
            r.color[2],
            r.opacity,
            r.depth,
            r.transmittance,
        ];
        for (i, (&v, &w)) in values.iter().zip(&want).enumerate() {
            // f32 with ~30 samples: a few ulp per step, far under 1e-5.
            assert!(
                (f64::from(v) - w).abs() <= 1e-5 * w.abs().max(1.0),
                "ray {ray} value {i}: {v} vs {w}"
            );
        }
    }
    assert_eq!(got[3].samples_used, 4, "the wall stops ray 3");
    assert_eq!(got[1].opacity, 0.0, "an empty ray is background only");
}

#[test]
fn kernels_are_cached() {
    let Some(device) = device() else { return };
    let s = spec(&[("WORKGROUP_SIZE", 32.0)]);
    let first = std::time::Instant::now();
    device.kernel(&PRIMITIVES, "fill", &s).unwrap();
    let build = first.elapsed();
    let again = std::time::Instant::now();
    for _ in 0..10 {
        device.kernel(&PRIMITIVES, "fill", &s).unwrap();
    }
    // Ten cache hits (still a kernelgen-free lookup) beat one build.
    assert!(
        again.elapsed() < build,
        "cached {:?} vs build {build:?}",
        again.elapsed()
    );
}

#[test]
fn workgroup_over_the_device_limit_is_a_compile_error() {
    let Some(device) = device() else { return };
    // kernelgen accepts any size; the backend must refuse to build past the
    // device limit (wgpu 30 itself does not check override-sized workgroups).
    let too_big = device.info().caps.max_workgroup_size[0] + 1;
    match device.kernel(
        &PRIMITIVES,
        "axpy",
        &spec(&[("WORKGROUP_SIZE", f64::from(too_big))]),
    ) {
        Err(Error::Compile { log, generated, .. }) => {
            assert!(!log.is_empty());
            assert!(generated.contains("fn axpy"));
        }
        other => panic!("expected a compile error, got {other:?}"),
    }
}

#[test]
fn unknown_entry_is_an_error() {
    let Some(device) = device() else { return };
    assert!(matches!(
        device.kernel(&PRIMITIVES, "no_such_entry", &Specialization::new()),
        Err(Error::Kernelgen(_))
    ));
}

#[test]
fn workgroup_memory_over_the_device_limit_is_a_compile_error() {
    let Some(device) = device() else { return };
    // One invocation, one f32 more workgroup memory than the device has:
    // only the memory limit is broken.
    let words = device.info().caps.shared_memory_bytes / 4 + 1;
    let wgsl = format!(
        "var<workgroup> big: array<f32, {words}>;\n\
         @group(0) @binding(0) var<storage, read_write> out: array<f32>;\n\
         @compute @workgroup_size(1)\n\
         fn hog() {{ big[{last}] = 1.0; workgroupBarrier(); out[0] = big[{last}]; }}\n",
        last = words - 1
    );
    let source = yamata_compute::KernelSource {
        family: "hog",
        wgsl: Box::leak(wgsl.into_boxed_str()),
    };
    match device.kernel(&source, "hog", &Specialization::new()) {
        Err(Error::Compile { log, .. }) => assert!(log.contains("workgroup memory"), "{log}"),
        other => panic!("expected a compile error, got {other:?}"),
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
            run(
                &*device,
                &[Command::Dispatch {
                    kernel: &kernel,
                    buffers: &buffers,
                    params: &[],
                    groups: [1, 1, 1],
                }],
            );
            assert_eq!(download(&*device, &total)[0], (n * (n + 1) / 2) as u32);
        }
    }
}
