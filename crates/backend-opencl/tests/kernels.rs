//! The real kernels (kernels/*.wgsl) through kernelgen's OpenCL C writer,
//! checked against the `yamata-reference` oracles.

mod common;

use bytemuck::bytes_of;
use common::{device, download, upload, values};
use yamata_compute::ops::primitives::{AxpyParams, FillParams};
use yamata_compute::ops::reduce::SumParams;
use yamata_compute::ops::scan::ScanParams;
use yamata_compute::ops::volume_render::{RayResult, RenderParams, Sample};
use yamata_compute::{Command, Device, SubmitOptions};
use yamata_kernelgen::families::{PRIMITIVES, REDUCE, SCAN, VOLUME_RENDER};
use yamata_kernelgen::Specialization;
use yamata_reference::scan::{exclusive_scan, scan_blocks, OffsetParams};
use yamata_reference::volume_render::{
    backward_rays, forward_rays, ForwardState, OutputGradient, RayForward, RayRange, ResultGrad,
    SampleGrad,
};
use yamata_reference::{primitives, reduce};

fn spec(workgroup: u32) -> Specialization {
    [("WORKGROUP_SIZE".to_string(), f64::from(workgroup))]
        .into_iter()
        .collect()
}

fn run(d: &dyn Device, commands: &[Command<'_>]) {
    d.submit(commands, SubmitOptions::default()).unwrap();
}

#[test]
fn fill_writes_n_elements_and_no_more() {
    let Some(d) = device() else { return };
    let kernel = d
        .kernel(&PRIMITIVES, "fill", &Specialization::new())
        .unwrap();
    assert_eq!(kernel.workgroup_size(), [256, 1, 1]);
    let out = d.alloc(4 * 1200).unwrap();
    let p = FillParams {
        n: 1000,
        value: 3.5,
    };
    run(
        &*d,
        &[
            Command::Fill {
                buffer: &out,
                offset: 0,
                size: 4 * 1200,
                value: (-1.0f32).to_bits(),
            },
            // 2 groups of 256 < 1000: the grid-stride loop covers the rest.
            Command::Dispatch {
                kernel: &kernel,
                buffers: &[&out],
                params: bytes_of(&p),
                groups: [2, 1, 1],
            },
        ],
    );
    let got: Vec<f32> = download(&*d, &out);
    let mut want = vec![-1.0f32; 1200];
    primitives::fill(&mut want[..1000], 3.5);
    assert_eq!(got, want);
}

#[test]
fn axpy_matches_mul_add_exactly() {
    let Some(d) = device() else { return };
    let kernel = d.kernel(&PRIMITIVES, "axpy", &spec(64)).unwrap();
    assert_eq!(kernel.workgroup_size(), [64, 1, 1]);
    let n = 5000;
    let (x, y) = (values(n, 10), values(n, 11));
    let (bx, by) = (upload(&*d, &x), upload(&*d, &y));
    let a = -1.25f32;
    let p = AxpyParams { n: n as u32, a };
    run(
        &*d,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[&bx, &by],
            params: bytes_of(&p),
            groups: [7, 1, 1],
        }],
    );
    let got: Vec<f32> = download(&*d, &by);
    let want: Vec<f32> = x.iter().zip(&y).map(|(x, y)| a.mul_add(*x, *y)).collect();
    assert_eq!(got, want);
}

#[test]
fn unknown_entry_is_a_kernelgen_error() {
    let Some(d) = device() else { return };
    let err = d
        .kernel(&PRIMITIVES, "no_such_entry", &Specialization::new())
        .unwrap_err();
    assert!(matches!(err, yamata_compute::Error::Kernelgen(_)), "{err}");
}

#[test]
fn wrong_buffer_count_through_a_real_kernel() {
    let Some(d) = device() else { return };
    let kernel = d
        .kernel(&PRIMITIVES, "axpy", &Specialization::new())
        .unwrap();
    let x = d.alloc(64).unwrap();
    let p = AxpyParams { n: 16, a: 1.0 };
    let err = d
        .submit(
            &[Command::Dispatch {
                kernel: &kernel,
                buffers: &[&x],
                params: bytes_of(&p),
                groups: [1, 1, 1],
            }],
            SubmitOptions::default(),
        )
        .unwrap_err();
    assert!(
        matches!(err, yamata_compute::Error::InvalidLaunch { .. }),
        "{err}"
    );
}

#[test]
fn specializations_are_cached_apart() {
    let Some(d) = device() else { return };
    let small = d.kernel(&PRIMITIVES, "fill", &spec(32)).unwrap();
    let large = d.kernel(&PRIMITIVES, "fill", &spec(128)).unwrap();
    let again = d.kernel(&PRIMITIVES, "fill", &spec(32)).unwrap();
    assert_eq!(small.workgroup_size(), [32, 1, 1]);
    assert_eq!(large.workgroup_size(), [128, 1, 1]);
    assert_eq!(again.workgroup_size(), [32, 1, 1]);
    let out = d.alloc(4 * 300).unwrap();
    for (kernel, value) in [(&small, 1.0f32), (&large, 2.0), (&again, 3.0)] {
        let p = FillParams { n: 300, value };
        run(
            &*d,
            &[Command::Dispatch {
                kernel,
                buffers: &[&out],
                params: bytes_of(&p),
                groups: [1, 1, 1],
            }],
        );
        assert_eq!(
            download::<f32>(&*d, &out),
            vec![value; 300],
            "{}",
            kernel.name()
        );
    }
}

#[test]
fn sum_with_emulated_float_atomics() {
    let Some(d) = device() else { return };
    assert!(!d.info().caps.float_atomics);
    let kernel = d.kernel(&REDUCE, "sum", &Specialization::new()).unwrap();
    assert!(kernel.interface().uses_float_atomics);
    let n = 100_000usize;
    let x = values(n, 12);
    let input = upload(&*d, &x);
    let out = d.alloc(4).unwrap();
    let groups = 16u32;
    let p = SumParams { n: n as u32 };
    run(
        &*d,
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
                params: bytes_of(&p),
                groups: [groups, 1, 1],
            },
        ],
    );
    let got = f64::from(download::<f32>(&*d, &out)[0]);
    let reduce::Summation {
        sum: want, abs_sum, ..
    } = reduce::summation(&x);
    // Recursive summation bound |err| <= k eps sum|x|, with k the longest
    // chain of f32 additions: the per-invocation serial sum (n / invocations),
    // the tree (log2 256 = 8) and the per-group atomics (groups).
    let invocations = groups as usize * 256;
    let k = n.div_ceil(invocations) + 8 + groups as usize;
    let bound = k as f64 * f64::from(f32::EPSILON) * abs_sum;
    assert!(
        (got - want).abs() <= bound,
        "got {got}, want {want}, bound {bound}"
    );
}

#[test]
fn three_phase_exclusive_scan_is_exact() {
    let Some(d) = device() else { return };
    let wg = 256u32;
    let blocks_kernel = d
        .kernel(&SCAN, "scan_blocks", &Specialization::new())
        .unwrap();
    let offsets_kernel = d
        .kernel(&SCAN, "add_block_offsets", &Specialization::new())
        .unwrap();
    let n = 2900usize; // 12 blocks, the last one partial
    let input: Vec<u32> = (0..n as u32).map(|i| (i * 2654435761u32) >> 28).collect();
    // 12 blocks as a 4 x 3 grid: block = x + y * groups.x.
    let groups = [4u32, 3, 1];
    let blocks = 12usize;
    assert!(blocks * wg as usize >= n);
    let bin = upload(&*d, &input);
    let bout = d.alloc(4 * n as u64).unwrap();
    let bsums = d.alloc(4 * blocks as u64).unwrap();
    let p = ScanParams { n: n as u32 };
    run(
        &*d,
        &[Command::Dispatch {
            kernel: &blocks_kernel,
            buffers: &[&bin, &bout, &bsums],
            params: bytes_of(&p),
            groups,
        }],
    );

    let sums: Vec<u32> = download(&*d, &bsums);
    assert_eq!(sums, scan_blocks(&input, wg as usize).block_sums);
    // Phase 2 on the host (one level suffices for 12 blocks).
    let boffsets = upload(&*d, &exclusive_scan(&sums));
    let p = OffsetParams { n: n as u32 };
    run(
        &*d,
        &[Command::Dispatch {
            kernel: &offsets_kernel,
            buffers: &[&bout, &boffsets],
            params: bytes_of(&p),
            groups,
        }],
    );

    let got: Vec<u32> = download(&*d, &bout);
    assert_eq!(got, exclusive_scan(&input));
}

struct Scene {
    samples: Vec<Sample>,
    rays: Vec<RayRange>,
    background: Vec<f32>,
}

fn scene() -> Scene {
    let mut samples = Vec::new();
    let mut rays = Vec::new();
    let noise = values(4096, 13);
    let mut k = 0;
    let mut next = || {
        k += 1;
        (noise[k % noise.len()] + 1.0) / 2.0 // [0, 1)
    };
    // (count, sigma scale): empty, thin, moderate, an opaque wall, long and dense.
    for (count, scale) in [
        (0, 0.0),
        (6, 1e-3),
        (8, 2.0),
        (20, 5.0),
        (32, 1.0),
        (12, 0.2),
        (16, 3.0),
    ] {
        let first = samples.len() as u32;
        let mut t = 1.0;
        for i in 0..count {
            let delta = 0.05 + 0.1 * next();
            let mut sigma = scale * next();
            if count == 20 && i == 5 {
                sigma = 400.0; // sigma * delta >= 20: T drops ~1e-9, far past any threshold
            }
            samples.push(Sample {
                sigma,
                r: next(),
                g: next(),
                b: next(),
                delta,
                t,
            });
            t += delta;
        }
        rays.push(RayRange { first, count });
    }
    let background = (0..rays.len() * 3).map(|_| next()).collect();
    Scene {
        samples,
        rays,
        background,
    }
}

/// Volume rendering in f64 (NeRF eq. 3, with early termination).
fn render_reference(s: &Scene, min_transmittance: f32) -> Vec<RayForward> {
    let rays = forward_rays(&s.samples, &s.rays, &s.background, min_transmittance).unwrap();
    for (ray, f) in rays.iter().enumerate() {
        // The f32 kernel must take the same branch: every transmittance
        // compared with the threshold stays clear of it.
        assert!(
            f.termination_margin > 0.5,
            "ray {ray} is too close to the threshold"
        );
    }
    rays
}

#[test]
fn volume_render_forward_matches_f64() {
    let Some(d) = device() else { return };
    let kernel = d
        .kernel(&VOLUME_RENDER, "forward", &Specialization::new())
        .unwrap();
    let s = scene();
    let min_transmittance = 1e-4f32;
    let want = render_reference(&s, min_transmittance);
    let bs = upload(&*d, &s.samples);
    let br = upload(&*d, &s.rays);
    let bb = upload(&*d, &s.background);
    let bout = d
        .alloc((std::mem::size_of::<RayResult>() * s.rays.len()) as u64)
        .unwrap();
    let p = RenderParams {
        n_rays: s.rays.len() as u32,
        min_transmittance,
    };
    run(
        &*d,
        &[Command::Dispatch {
            kernel: &kernel,
            buffers: &[&bs, &br, &bb, &bout],
            params: bytes_of(&p),
            groups: [1, 1, 1],
        }],
    );
    let got: Vec<RayResult> = download(&*d, &bout);
    assert_eq!(got.len(), want.len());
    for (ray, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g.samples_used as usize, w.samples_used, "ray {ray}");
        let used = w.samples_used as u32;
        let g6 = [g.r, g.g, g.b, g.opacity, g.depth, g.transmittance];
        let w6 = [
            w.color[0],
            w.color[1],
            w.color[2],
            w.opacity,
            w.depth,
            w.transmittance,
        ];
        // Error model: each sample adds a few f32 roundings (exp, products,
        // sums) to values of order 1 (depth: of order t <= 6), so allow
        // 4 ulp per sample used, plus the background term. (Measured here:
        // under 2 ulp.)
        for (i, (gv, wv)) in g6.iter().zip(&w6).enumerate() {
            let scale = if i == 4 { 8.0 } else { 1.0 };
            let bound = 4.0 * f64::from(used + 1) * f64::from(f32::EPSILON) * scale;
            assert!(
                (f64::from(*gv) - wv).abs() <= bound,
                "ray {ray} field {i}: got {gv}, want {wv}"
            );
        }
    }
    // The opaque wall stops the march right after it.
    assert_eq!(got[3].samples_used, 6);
    // The empty ray is its background.
    assert_eq!(
        [got[0].r, got[0].g, got[0].b],
        [s.background[0], s.background[1], s.background[2]]
    );
}

#[test]
fn volume_render_backward_matches_f64() {
    let Some(d) = device() else { return };
    let forward = d
        .kernel(&VOLUME_RENDER, "forward", &Specialization::new())
        .unwrap();
    let backward = d
        .kernel(&VOLUME_RENDER, "backward", &Specialization::new())
        .unwrap();
    let s = scene();
    let min_transmittance = 1e-4f32;
    let n_rays = s.rays.len();
    let grad_results: Vec<ResultGrad> = (0..n_rays)
        .map(|i| ResultGrad {
            r: 0.3 + 0.1 * i as f32,
            g: -0.5,
            b: 0.25,
            opacity: 0.7,
        })
        .collect();
    let bs = upload(&*d, &s.samples);
    let br = upload(&*d, &s.rays);
    let bb = upload(&*d, &s.background);
    let bres = d
        .alloc((std::mem::size_of::<RayResult>() * n_rays) as u64)
        .unwrap();
    let bgr = upload(&*d, &grad_results);
    let bgs = d.alloc((16 * s.samples.len()) as u64).unwrap();
    let bgb = d.alloc((12 * n_rays) as u64).unwrap();
    let p = RenderParams {
        n_rays: n_rays as u32,
        min_transmittance,
    };
    // Forward then backward in one submission: backward reads forward's results.
    run(
        &*d,
        &[
            Command::Dispatch {
                kernel: &forward,
                buffers: &[&bs, &br, &bb, &bres],
                params: bytes_of(&p),
                groups: [1, 1, 1],
            },
            Command::Dispatch {
                kernel: &backward,
                buffers: &[&bs, &br, &bres, &bgr, &bgs, &bgb],
                params: bytes_of(&p),
                groups: [1, 1, 1],
            },
        ],
    );
    let got_samples: Vec<SampleGrad> = download(&*d, &bgs);
    let got_bg: Vec<f32> = download(&*d, &bgb);

    // Reference: dL/dc_i = T_i alpha_i dL/dC;
    // dL/dsigma_i = delta_i ((T_{i+1} c_i - S_i) . dL/dC + T_final dL/dopacity),
    // from the f64 forward.
    let fw = render_reference(&s, min_transmittance);
    let states: Vec<ForwardState> = fw.iter().map(RayForward::state).collect();
    let grads: Vec<OutputGradient> = grad_results.iter().map(|&g| g.into()).collect();
    let bw = backward_rays(&s.samples, &s.rays, &states, &grads).unwrap();
    for (ray, (&RayRange { first, count }, want_ray)) in s.rays.iter().zip(&bw).enumerate() {
        let used = fw[ray].samples_used as u32;
        assert_eq!(want_ray.samples.len(), count as usize);
        for (k, want) in want_ray.samples.iter().enumerate() {
            let k = k as u32;
            let got = got_samples[(first + k) as usize];
            if k >= used {
                assert_eq!(
                    got,
                    SampleGrad::default(),
                    "ray {ray} sample {k} is past termination"
                );
                continue;
            }
            let got = [got.sigma, got.r, got.g, got.b];
            let want = [want.sigma, want.color[0], want.color[1], want.color[2]];
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                // The suffix C - accumulated carries the forward's error in C
                // and the backward's in the running sum (each ~4 ulp per
                // sample, values of order 1), scaled by delta <= 0.15 and
                // |dL/dC| <= 1: 8 ulp per sample used. (Measured: under 1 ulp.)
                let bound = 8.0 * f64::from(used + 1) * f64::from(f32::EPSILON);
                assert!(
                    (f64::from(*g) - w).abs() <= bound,
                    "ray {ray} sample {k} field {i}: got {g}, want {w}"
                );
            }
        }
        for (ch, &want) in want_ray.background.iter().enumerate() {
            let g = f64::from(got_bg[3 * ray + ch]);
            assert!(
                (g - want).abs() <= 64.0 * f64::from(f32::EPSILON),
                "ray {ray} bg {ch}: got {g}, want {want}"
            );
        }
    }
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
