//! Real kernels from `kernels/*.wgsl`, through kernelgen's SPIR-V, on the
//! first Vulkan device, checked against plain Rust.

mod common;

use bytemuck::{Pod, Zeroable};
use common::{assert_no_validation_errors, bytes, device, Rng};
use yamata_compute::kernelgen::families::{PRIMITIVES, REDUCE, SCAN, VOLUME_RENDER};
use yamata_compute::{groups_for, Command, Specialization, SubmitOptions, TypedBuffer};

#[test]
fn axpy_matches_rust() {
    let Some(dev) = device() else { return };
    let n = 1000usize;
    let mut rng = Rng::new(1);
    let x: Vec<f32> = (0..n).map(|_| rng.range(-2.0, 2.0)).collect();
    let y: Vec<f32> = (0..n).map(|_| rng.range(-2.0, 2.0)).collect();
    let a = 0.75f32;
    let xb = TypedBuffer::from_slice(&*dev, &x).unwrap();
    let yb = TypedBuffer::from_slice(&*dev, &y).unwrap();
    let k = dev
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    #[repr(C)]
    #[derive(Clone, Copy, Pod, Zeroable)]
    struct Params {
        n: u32,
        a: f32,
    }
    let params = Params { n: n as u32, a };
    // Two workgroups of 256 for 1000 items: the grid-stride loop must cover the rest.
    let groups = [groups_for(n as u64, k.workgroup_size()[0], 2), 1, 1];
    assert_eq!(groups[0], 2);
    dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[xb.buffer(), yb.buffer()],
            params: bytemuck::bytes_of(&params),
            groups,
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let got = yb.read(&*dev).unwrap();
    for i in 0..n {
        let want = a.mul_add(x[i], y[i]);
        // fma or a separate multiply and add: at most one rounding apart.
        let tol = 2.0 * f32::EPSILON * (a * x[i]).abs().max(want.abs());
        assert!(
            (got[i] - want).abs() <= tol,
            "y[{i}] = {} want {want}",
            got[i]
        );
    }
    assert_no_validation_errors();
}

#[test]
fn fill_kernel_after_fill_command() {
    let Some(dev) = device() else { return };
    let out = TypedBuffer::<f32>::new(&*dev, 400).unwrap();
    let k = dev
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    #[repr(C)]
    #[derive(Clone, Copy, Pod, Zeroable)]
    struct Params {
        n: u32,
        value: f32,
    }
    let params = Params { n: 300, value: 2.5 };
    // The command fills all 400 with -1.0, the kernel then overwrites 300:
    // the kernel must see (and win over) the command's writes.
    dev.submit(
        &[
            Command::Fill {
                buffer: out.buffer(),
                offset: 0,
                size: 1600,
                value: (-1.0f32).to_bits(),
            },
            Command::Dispatch {
                kernel: &k,
                buffers: &[out.buffer()],
                params: bytemuck::bytes_of(&params),
                groups: [1, 1, 1],
            },
        ],
        SubmitOptions::default(),
    )
    .unwrap();
    let got = out.read(&*dev).unwrap();
    assert!(got[..300].iter().all(|&v| v == 2.5), "{:?}", &got[..8]);
    assert!(
        got[300..].iter().all(|&v| v == -1.0),
        "{:?}",
        &got[300..308]
    );
    assert_no_validation_errors();
}

#[test]
fn reduce_sum_matches_f64() {
    let Some(dev) = device() else { return };
    assert!(
        dev.info().caps.float_atomics,
        "reduce::sum needs float atomics; lavapipe has them"
    );
    let n = 100_000usize;
    let mut rng = Rng::new(2);
    let x: Vec<f32> = (0..n).map(|_| rng.f32()).collect();
    let input = TypedBuffer::from_slice(&*dev, &x).unwrap();
    let out = TypedBuffer::<f32>::from_slice(&*dev, &[12345.0]).unwrap();
    let k = dev.kernel(&REDUCE, "sum", &Specialization::new()).unwrap();
    assert!(k.interface().uses_float_atomics);
    let wg = k.workgroup_size()[0];
    let groups = groups_for(n as u64, wg, 64);
    let params = [n as u32];
    // Zero the result, then sum into it, in one submission: the dispatch
    // must see the fill (the buffer held 12345 before).
    let report = dev
        .submit(
            &[
                Command::Fill {
                    buffer: out.buffer(),
                    offset: 0,
                    size: 4,
                    value: 0,
                },
                Command::Dispatch {
                    kernel: &k,
                    buffers: &[input.buffer(), out.buffer()],
                    params: bytes(&params),
                    groups: [groups, 1, 1],
                },
            ],
            SubmitOptions { timestamps: true },
        )
        .unwrap();
    let got = f64::from(out.read(&*dev).unwrap()[0]);
    let want: f64 = x.iter().map(|&v| f64::from(v)).sum();
    let abs_sum: f64 = x.iter().map(|&v| f64::from(v).abs()).sum();
    // Recursive summation error bound (Higham): gamma_k * sum |x|, with k the
    // longest chain of f32 additions: the strided loop, the log2(W) tree
    // levels, and one atomic add per workgroup.
    let per_thread = (n as u64).div_ceil(u64::from(groups * wg));
    let k_adds = per_thread + u64::from(wg.ilog2()) + u64::from(groups);
    let u = f64::from(f32::EPSILON) / 2.0;
    let bound = (k_adds as f64 * u) / (1.0 - k_adds as f64 * u) * abs_sum;
    assert!(
        (got - want).abs() <= bound,
        "sum {got} want {want}: error {} over bound {bound}",
        (got - want).abs()
    );
    assert_eq!(report.command_ns.len(), 2);
    if dev.info().caps.timestamps {
        let sum_ns = report.command_ns[1].expect("timestamps supported but not measured");
        assert!(sum_ns > 0, "a 100k-element reduction took 0 ns");
        assert!(report.command_ns[0].is_some());
    }
    assert_no_validation_errors();
}

/// Exclusive prefix sum within each block of `block` elements, and the block totals.
fn scan_reference(x: &[u32], block: usize) -> (Vec<u32>, Vec<u32>) {
    let mut out = Vec::with_capacity(x.len());
    let mut totals = Vec::new();
    for chunk in x.chunks(block) {
        let mut acc = 0u32;
        for &v in chunk {
            out.push(acc);
            acc = acc.wrapping_add(v);
        }
        totals.push(acc);
    }
    (out, totals)
}

#[test]
fn scan_blocks_and_full_scan() {
    let Some(dev) = device() else { return };
    // A non-default workgroup size exercises specialization.
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), 64.0)].into();
    let scan = dev.kernel(&SCAN, "scan_blocks", &spec).unwrap();
    let add = dev.kernel(&SCAN, "add_block_offsets", &spec).unwrap();
    assert_eq!(scan.workgroup_size(), [64, 1, 1]);
    let block = 64usize;
    let n = 3 * block + 17; // four blocks, the last one partial
    let blocks = n.div_ceil(block);
    let mut rng = Rng::new(3);
    let x: Vec<u32> = (0..n).map(|_| (rng.next_u64() % 1000) as u32).collect();

    let input = TypedBuffer::from_slice(&*dev, &x).unwrap();
    let out = TypedBuffer::<u32>::new(&*dev, n).unwrap();
    let block_sums = TypedBuffer::<u32>::new(&*dev, blocks).unwrap();
    let block_offsets = TypedBuffer::<u32>::new(&*dev, blocks).unwrap();
    let grand_total = TypedBuffer::<u32>::new(&*dev, 1).unwrap();

    // Phase 1 alone: per-block scans and totals.
    dev.submit(
        &[Command::Dispatch {
            kernel: &scan,
            buffers: &[input.buffer(), out.buffer(), block_sums.buffer()],
            params: bytes(&[n as u32]),
            groups: [blocks as u32, 1, 1],
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let (want_blocks, want_totals) = scan_reference(&x, block);
    assert_eq!(out.read(&*dev).unwrap(), want_blocks);
    assert_eq!(block_sums.read(&*dev).unwrap(), want_totals);

    // All three phases in one submission, each reading the one before:
    // scan the blocks, scan the block totals (one block), add the offsets.
    dev.submit(
        &[
            Command::Fill {
                buffer: out.buffer(),
                offset: 0,
                size: out.buffer().size(),
                value: u32::MAX,
            },
            Command::Dispatch {
                kernel: &scan,
                buffers: &[input.buffer(), out.buffer(), block_sums.buffer()],
                params: bytes(&[n as u32]),
                groups: [blocks as u32, 1, 1],
            },
            Command::Dispatch {
                kernel: &scan,
                buffers: &[
                    block_sums.buffer(),
                    block_offsets.buffer(),
                    grand_total.buffer(),
                ],
                params: bytes(&[blocks as u32]),
                groups: [1, 1, 1],
            },
            Command::Dispatch {
                kernel: &add,
                buffers: &[out.buffer(), block_offsets.buffer()],
                params: bytes(&[n as u32]),
                groups: [blocks as u32, 1, 1],
            },
        ],
        SubmitOptions::default(),
    )
    .unwrap();
    let (want_full, want_total) = scan_reference(&x, n);
    assert_eq!(out.read(&*dev).unwrap(), want_full);
    assert_eq!(grand_total.read(&*dev).unwrap(), want_total);
    assert_no_validation_errors();
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct Sample {
    sigma: f32,
    r: f32,
    g: f32,
    b: f32,
    delta: f32,
    t: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct RayResult {
    r: f32,
    g: f32,
    b: f32,
    opacity: f32,
    depth: f32,
    transmittance: f32,
    samples_used: u32,
    pad: u32,
}

/// NeRF eq. 3 in f64, with the kernel's early termination.
fn render_reference(
    samples: &[Sample],
    bg: [f32; 3],
    min_t: f64,
) -> ([f64; 3], f64, f64, f64, u32) {
    let mut t_ray = 1.0f64;
    let mut c = [0.0f64; 3];
    let mut depth = 0.0;
    let mut used = 0;
    for (k, s) in samples.iter().enumerate() {
        let x = f64::from(s.sigma) * f64::from(s.delta);
        let w = t_ray * (1.0 - (-x).exp());
        for (ch, v) in c.iter_mut().zip([s.r, s.g, s.b]) {
            *ch += w * f64::from(v);
        }
        depth += w * f64::from(s.t);
        t_ray *= (-x).exp();
        used = k as u32 + 1;
        if t_ray < min_t {
            break;
        }
    }
    for (ch, b) in c.iter_mut().zip(bg) {
        *ch += t_ray * f64::from(b);
    }
    (c, 1.0 - t_ray, depth, t_ray, used)
}

#[test]
fn volume_render_forward_matches_rust() {
    let Some(dev) = device() else { return };
    let mut rng = Rng::new(4);
    // Rays of 0, 1, 7 and 24 random samples, and one of 40 dense samples
    // (sigma * delta = 1.25 each) that terminates early: T = e^-8.75 > 1e-4
    // after 7 samples, e^-10 < 1e-4 after 8, far from the threshold in f32.
    let counts = [0usize, 1, 7, 24, 40];
    let mut samples = Vec::new();
    let mut rays = Vec::new();
    for (ray, &count) in counts.iter().enumerate() {
        rays.push([samples.len() as u32, count as u32]);
        for k in 0..count {
            let dense = ray == 4;
            samples.push(Sample {
                sigma: if dense { 25.0 } else { rng.range(0.0, 8.0) },
                r: rng.f32(),
                g: rng.f32(),
                b: rng.f32(),
                delta: if dense { 0.05 } else { rng.range(0.001, 0.1) },
                t: 0.5 + 0.05 * k as f32,
            });
        }
    }
    let background: Vec<f32> = (0..3 * counts.len()).map(|_| rng.f32()).collect();
    let min_t = 1e-4f32;

    let k = dev
        .kernel(&VOLUME_RENDER, "forward", &Specialization::new())
        .unwrap();
    let sb = TypedBuffer::from_slice(&*dev, &samples).unwrap();
    let rb = TypedBuffer::from_slice(&*dev, &rays).unwrap();
    let bb = TypedBuffer::from_slice(&*dev, &background).unwrap();
    let out = TypedBuffer::<RayResult>::new(&*dev, counts.len()).unwrap();
    let params: [u32; 2] = [counts.len() as u32, min_t.to_bits()];
    dev.submit(
        &[Command::Dispatch {
            kernel: &k,
            buffers: &[sb.buffer(), rb.buffer(), bb.buffer(), out.buffer()],
            params: bytes(&params),
            groups: [1, 1, 1],
        }],
        SubmitOptions::default(),
    )
    .unwrap();
    let got = out.read(&*dev).unwrap();
    for (ray, res) in got.iter().enumerate() {
        let [first, count] = rays[ray];
        let s = &samples[first as usize..(first + count) as usize];
        let bg = [
            background[3 * ray],
            background[3 * ray + 1],
            background[3 * ray + 2],
        ];
        let (c, opacity, depth, t_final, used) = render_reference(s, bg, f64::from(min_t));
        assert_eq!(res.samples_used, used, "ray {ray}");
        // f32 accumulation over <= 40 samples of values <= ~2.5.
        let close = |g: f32, w: f64, what: &str| {
            assert!(
                (f64::from(g) - w).abs() <= 2e-5 * w.abs().max(1.0),
                "ray {ray} {what}: {g} vs {w}"
            );
        };
        close(res.r, c[0], "r");
        close(res.g, c[1], "g");
        close(res.b, c[2], "b");
        close(res.opacity, opacity, "opacity");
        close(res.depth, depth, "depth");
        close(res.transmittance, t_final, "transmittance");
    }
    assert_eq!(got[0].samples_used, 0);
    assert_eq!(
        got[4].samples_used, 8,
        "early termination after the 8th dense sample"
    );
    assert_no_validation_errors();
}

#[test]
fn kernels_are_cached_by_family_entry_and_spec() {
    let Some(dev) = device() else { return };
    let none = Specialization::new();
    let a = dev.kernel(&PRIMITIVES, "axpy", &none).unwrap();
    let b = dev.kernel(&PRIMITIVES, "axpy", &none).unwrap();
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), 128.0)].into();
    let c = dev.kernel(&PRIMITIVES, "axpy", &spec).unwrap();
    let d = dev.kernel(&PRIMITIVES, "fill", &none).unwrap();
    let ptr = |k: &yamata_compute::Kernel| {
        k.backend::<yamata_backend_vulkan::VulkanKernel>().unwrap() as *const _
    };
    assert_eq!(ptr(&a), ptr(&b));
    assert_ne!(ptr(&a), ptr(&c));
    assert_ne!(ptr(&a), ptr(&d));
    assert_eq!(c.workgroup_size(), [128, 1, 1]);
    assert!(dev.kernel(&PRIMITIVES, "no_such_entry", &none).is_err());
    assert_no_validation_errors();
}
