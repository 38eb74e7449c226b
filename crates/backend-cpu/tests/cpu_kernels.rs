//! The real kernels of `kernels/*.wgsl`, run through `kernelgen` and the cpu
//! device's `Device` API, against the oracle functions and values computed
//! here in plain Rust.

mod common;

use common::{device, dispatch, kernel, kernel_with, upload, Rng};
use yamata_compute::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_kernels::primitives::{Axpy, AxpyParams, Fill, FillParams};
use yamata_kernels::reduce::{Sum, SumParams};
use yamata_kernels::scan::{AddBlockOffsets, OffsetParams, ScanBlocks, ScanParams};
use yamata_kernels::volume_render::{
    Backward, Forward, RayRange, RayResult, RenderParams, ResultGrad, Sample, SampleGrad,
};
use yamata_kernels::{ArrayView, FAMILIES};
use yamata_reference::volume_render::{self, ForwardState, OutputGradient};
use yamata_reference::{primitives, reduce, scan};

/// Every declared entry point builds on the cpu device: its implementation
/// exists and matches the kernel's reflected interface. (The kernels
/// crate's reflection test checks that every WGSL entry point is declared.)
#[test]
fn every_entry_point_has_an_implementation() {
    let d = device();
    let mut count = 0;
    for decl in FAMILIES.iter().flat_map(|f| f.entries) {
        if let Err(e) = d.kernel(&decl.source, decl.name, &Default::default()) {
            panic!("{}::{}: {e}", decl.family(), decl.name);
        }
        count += 1;
    }
    assert_eq!(count, 49);
}

#[test]
fn fill_writes_n_elements() {
    let d = device();
    let k = kernel::<Fill>(&d);
    let out = upload(&d, &[7.0f32; 10]);
    let p = FillParams { n: 6, value: -1.5 };
    dispatch(&d, &k, &Fill { fill_out: &out }, &p, [1, 1, 1]).unwrap();
    let got = out.read(&d).unwrap();
    assert_eq!(
        got,
        [-1.5, -1.5, -1.5, -1.5, -1.5, -1.5, 7.0, 7.0, 7.0, 7.0]
    );
}

#[test]
fn axpy_matches_the_oracle_and_fma() {
    let d = device();
    let k = kernel::<Axpy>(&d);
    let mut rng = Rng(0x1234_5678);
    let n = 1000;
    let x: Vec<f32> = (0..n).map(|_| rng.f32(-10.0, 10.0)).collect();
    let y: Vec<f32> = (0..n + 3).map(|_| rng.f32(-10.0, 10.0)).collect();
    let a = -0.375f32 + 1e-3;
    let xb = upload(&d, &x);
    let yb = upload(&d, &y);
    let p = AxpyParams { n: n as u32, a };
    dispatch(&d, &k, &Axpy { axpy_x: &xb, axpy_y: &yb }, &p, [2, 1, 1]).unwrap();
    let got = yb.read(&d).unwrap();
    let want = primitives::axpy(a, &x, &y);
    for i in 0..n {
        assert_eq!(got[i], want[i] as f32, "element {i}");
        // Within one f32 ulp of the correctly rounded fused result.
        let fma = a.mul_add(x[i], y[i]);
        assert!(
            (got[i] - fma).abs() <= f32::EPSILON * fma.abs(),
            "element {i}: {} vs fma {fma}",
            got[i]
        );
    }
    // Past n: untouched.
    assert_eq!(&got[n..], &y[n..]);
}

#[test]
fn sum_adds_into_the_result() {
    let d = device();
    let k = kernel::<Sum>(&d);
    let mut rng = Rng(99);
    let values: Vec<f32> = (0..5000).map(|_| rng.f32(-1.0, 1.0)).collect();
    let input = upload(&d, &values);
    let out = TypedBuffer::<f32>::zeroed(&d, 1).unwrap();
    let n = 4321;
    let p = SumParams { n };
    let bindings = Sum { sum_in: &input, sum_out: &out };
    dispatch(&d, &k, &bindings, &p, [3, 1, 1]).unwrap();
    let first = out.read(&d).unwrap()[0];
    let want = reduce::sum(&values[..n as usize]);
    assert_eq!(first, want as f32);
    let plain: f64 = values[..n as usize].iter().map(|&v| f64::from(v)).sum();
    assert!((f64::from(first) - plain).abs() <= 1e-6 * reduce::summation(&values).abs_sum);
    // A second dispatch adds again, as the kernel's atomic add does.
    dispatch(&d, &k, &bindings, &p, [1, 1, 1]).unwrap();
    assert_eq!(out.read(&d).unwrap()[0], (f64::from(first) + want) as f32);
}

#[test]
fn scan_blocks_follows_the_block_contract() {
    let d = device();
    let k = kernel_with::<ScanBlocks>(&d, 4);
    assert_eq!(k.workgroup_size(), [4, 1, 1]);
    let input: Vec<u32> = (1..=10).collect();
    let inb = upload(&d, &input);
    // 2 x 2 = 4 blocks of 4 cover 16 elements; n = 10 fills two and a half.
    for groups in [[2, 2, 1], [4, 1, 1], [1, 4, 1]] {
        let out = upload(&d, &[0xdead_beefu32; 12]);
        let sums = upload(&d, &[0xdead_beefu32; 5]);
        let p = ScanParams { n: 10 };
        let bindings = ScanBlocks { scan_in: &inb, scan_out: &out, block_sums: &sums };
        dispatch(&d, &k, &bindings, &p, groups).unwrap();
        let got = out.read(&d).unwrap();
        assert_eq!(
            &got[..10],
            &[0, 1, 3, 6, 0, 5, 11, 18, 0, 9],
            "groups {groups:?}"
        );
        assert_eq!(&got[10..], &[0xdead_beef; 2], "past n is untouched");
        // Every block holding elements below n writes its total; spare
        // workgroups of the grid and the fifth entry write nothing.
        assert_eq!(
            sums.read(&d).unwrap(),
            [10, 26, 19, 0xdead_beef, 0xdead_beef],
            "groups {groups:?}"
        );
    }
}

#[test]
fn three_phase_scan_in_one_submission() {
    // scan_blocks over each level, then add_block_offsets back down: each
    // command reads what an earlier one in the same submission wrote.
    let d = device();
    let w = 8u32;
    let scan_k = kernel_with::<ScanBlocks>(&d, w);
    let add_k = kernel_with::<AddBlockOffsets>(&d, w);
    let mut rng = Rng(5);
    let n = 1000u32;
    let input: Vec<u32> = (0..n)
        .map(|i| if i % 97 == 0 { u32::MAX } else { rng.below(50) })
        .collect();
    // Level sizes: 1000 -> 125 -> 16 -> 2 -> 1.
    let mut sizes = vec![n];
    while *sizes.last().unwrap() > 1 {
        sizes.push(sizes.last().unwrap().div_ceil(w));
    }
    let inb = upload(&d, &input);
    // Level l scans `sizes[l]` elements (the input, or level l-1's block
    // sums) into outs[l], writing its block sums to sums[l].
    let outs: Vec<TypedBuffer<u32>> = sizes
        .iter()
        .map(|&s| TypedBuffer::zeroed(&d, s as usize).unwrap())
        .collect();
    let sums: Vec<TypedBuffer<u32>> = sizes[1..]
        .iter()
        .map(|&s| TypedBuffer::zeroed(&d, s as usize).unwrap())
        .collect();
    let scan_params: Vec<ScanParams> = sizes.iter().map(|&n| ScanParams { n }).collect();
    let offset_params: Vec<OffsetParams> = sizes.iter().map(|&n| OffsetParams { n }).collect();
    let levels = sizes.len() - 1;
    let scan_bindings: Vec<ScanBlocks> = (0..levels)
        .map(|l| {
            let src = if l == 0 { &inb } else { &sums[l - 1] };
            ScanBlocks { scan_in: src, scan_out: &outs[l], block_sums: &sums[l] }
        })
        .collect();
    // Then from the top down: outs[l] += outs[l + 1] (the scanned block sums).
    let add_levels: Vec<usize> = (0..levels - 1).rev().collect();
    let add_bindings: Vec<AddBlockOffsets> = add_levels
        .iter()
        .map(|&l| AddBlockOffsets { offset_data: &outs[l], block_offsets: &outs[l + 1] })
        .collect();
    let groups = |l: usize| [sizes[l].div_ceil(w), 1, 1];
    let mut rec = Recording::new();
    for (l, b) in scan_bindings.iter().enumerate() {
        scan_k.dispatch(&mut rec, b, &scan_params[l], groups(l));
    }
    for (&l, b) in add_levels.iter().zip(&add_bindings) {
        add_k.dispatch(&mut rec, b, &offset_params[l], groups(l));
    }
    assert_eq!(rec.len(), 7);
    rec.submit(&d, SubmitOptions::default()).unwrap();
    assert_eq!(outs[0].read(&d).unwrap(), scan::exclusive_scan(&input));
    assert_eq!(
        scan::exclusive_scan_by_blocks(&input, w as usize),
        scan::exclusive_scan(&input)
    );
}

fn random_rays(
    rng: &mut Rng,
    n_rays: usize,
    dense: bool,
) -> (Vec<Sample>, Vec<RayRange>, Vec<f32>) {
    let mut samples = Vec::new();
    let mut rays = Vec::new();
    for r in 0..n_rays {
        // Some rays have no samples; leave a gap of unused samples between rays.
        let count = if r % 7 == 3 { 0 } else { 1 + rng.below(12) };
        samples.push(Sample::default());
        rays.push(RayRange {
            first: samples.len() as u32,
            count,
        });
        let mut t = 0.5;
        for _ in 0..count {
            let delta = rng.f32(0.01, 0.3);
            t += delta;
            let sigma = if dense {
                rng.f32(0.0, 40.0)
            } else {
                rng.f32(0.0, 3.0)
            };
            samples.push(Sample {
                sigma,
                r: rng.f32(0.0, 1.0),
                g: rng.f32(0.0, 1.0),
                b: rng.f32(0.0, 1.0),
                delta,
                t,
            });
        }
    }
    let background = (0..3 * n_rays).map(|_| rng.f32(0.0, 1.0)).collect();
    (samples, rays, background)
}

#[test]
fn volume_render_forward_and_backward() {
    let d = device();
    let fw = kernel::<Forward>(&d);
    let bw = kernel::<Backward>(&d);
    let mut rng = Rng(2024);
    for (dense, min_t) in [(false, 0.0f32), (true, 1e-2), (true, 1e-4)] {
        let n_rays = 40;
        let (samples, rays, background) = random_rays(&mut rng, n_rays, dense);
        let sb = upload(&d, &samples);
        let rb = upload(&d, &rays);
        let bgb = upload(&d, &background);
        let results = TypedBuffer::<RayResult>::zeroed(&d, n_rays).unwrap();
        let p = RenderParams {
            n_rays: n_rays as u32,
            min_transmittance: min_t,
        };
        let bindings = Forward { fw_samples: &sb, fw_rays: &rb, fw_background: &bgb, fw_results: &results };
        dispatch(&d, &fw, &bindings, &p, [1, 1, 1]).unwrap();
        let got = results.read(&d).unwrap();
        let want = volume_render::forward_rays(&samples, &rays, &background, min_t).unwrap();
        let mut terminated = 0;
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(*g, w.to_result(), "ray {i}");
            // Independent plain-Rust check of the compositing identity
            // C = sum w c + T bg, opacity = 1 - T.
            assert!((f64::from(g.opacity) - (1.0 - f64::from(g.transmittance))).abs() < 1e-6);
            if (g.samples_used as usize) < rays[i].count as usize {
                terminated += 1;
                assert!(f64::from(g.transmittance) < f64::from(min_t));
            }
        }
        if dense {
            assert!(
                terminated > 0,
                "the dense case must exercise early termination"
            );
        }

        let grads: Vec<ResultGrad> = (0..n_rays)
            .map(|_| ResultGrad {
                r: rng.f32(-1.0, 1.0),
                g: rng.f32(-1.0, 1.0),
                b: rng.f32(-1.0, 1.0),
                opacity: rng.f32(-1.0, 1.0),
            })
            .collect();
        let sentinel = SampleGrad {
            sigma: 9.0,
            r: 9.0,
            g: 9.0,
            b: 9.0,
        };
        let gb = upload(&d, &grads);
        let grad_samples = upload(&d, &vec![sentinel; samples.len()]);
        let grad_bg = TypedBuffer::<f32>::zeroed(&d, 3 * n_rays).unwrap();
        let bindings = Backward {
            bw_samples: &sb,
            bw_rays: &rb,
            bw_results: &results,
            bw_grad_results: &gb,
            bw_grad_samples: &grad_samples,
            bw_grad_background: &grad_bg,
        };
        dispatch(&d, &bw, &bindings, &p, [1, 1, 1]).unwrap();
        let got_samples = grad_samples.read(&d).unwrap();
        let got_bg = grad_bg.read(&d).unwrap();
        // The kernel differentiates what the results buffer says (f32 C, T, samples_used).
        let states: Vec<ForwardState> = got.iter().map(|&r| r.into()).collect();
        let g64: Vec<OutputGradient> = grads.iter().map(|&g| g.into()).collect();
        let want = volume_render::backward_rays(&samples, &rays, &states, &g64).unwrap();
        let mut owned = vec![false; samples.len()];
        for (i, (ray, w)) in rays.iter().zip(&want).enumerate() {
            for (k, s) in w.samples.iter().enumerate() {
                let at = ray.first as usize + k;
                owned[at] = true;
                assert_eq!(got_samples[at], s.to_grad(), "ray {i} sample {k}");
                if k >= got[i].samples_used as usize {
                    assert_eq!(got_samples[at], SampleGrad::default(), "past samples_used");
                }
            }
            for ch in 0..3 {
                assert_eq!(got_bg[3 * i + ch], w.background[ch] as f32);
                let t = f64::from(got[i].transmittance);
                assert_eq!(got_bg[3 * i + ch], (t * g64[i].color[ch]) as f32);
            }
        }
        for (at, g) in got_samples.iter().enumerate() {
            if !owned[at] {
                assert_eq!(
                    *g, sentinel,
                    "sample {at} belongs to no ray and must be untouched"
                );
            }
        }
    }
}

#[test]
fn backward_with_one_buffer_bound_twice_read_only() {
    // Two read-only bindings of one buffer are a legal launch (and must not
    // deadlock on the buffer's lock). One 96-byte buffer serves as `bw_samples`
    // (4 x 24 bytes) and `bw_results` (3 x 32 bytes).
    let d = device();
    let bw = kernel::<Backward>(&d);
    let samples = [
        Sample {
            sigma: 0.5,
            r: 0.9,
            g: 0.2,
            b: 0.4,
            delta: 0.3,
            t: 0.7,
        },
        Sample {
            sigma: f32::from_bits(2),
            r: 0.1,
            g: 0.8,
            b: 0.3,
            delta: 0.2,
            t: 0.9,
        },
        Sample {
            sigma: 2.0,
            r: 0.5,
            g: 0.5,
            b: 0.5,
            delta: 0.4,
            t: 1.3,
        },
        Sample::default(),
    ];
    let shared = upload(&d, &samples);
    let rays = upload(&d, &[RayRange { first: 0, count: 3 }]);
    let grads = [ResultGrad {
        r: 1.0,
        g: -0.5,
        b: 0.25,
        opacity: 2.0,
    }];
    let gb = upload(&d, &grads);
    let sentinel = SampleGrad {
        sigma: 9.0,
        r: 9.0,
        g: 9.0,
        b: 9.0,
    };
    let grad_samples = upload(&d, &[sentinel; 4]);
    let grad_bg = TypedBuffer::<f32>::zeroed(&d, 3).unwrap();
    let p = RenderParams {
        n_rays: 1,
        min_transmittance: 0.0,
    };
    let bindings = Backward {
        bw_samples: &shared,
        bw_rays: &rays,
        bw_results: ArrayView::reinterpret(&shared).unwrap(),
        bw_grad_results: &gb,
        bw_grad_samples: &grad_samples,
        bw_grad_background: &grad_bg,
    };
    dispatch(&d, &bw, &bindings, &p, [1, 1, 1]).unwrap();
    // The results view of those bytes: sample 0's six floats, then sample 1's
    // sigma as samples_used (= 2) and r as padding.
    let as_results: &[RayResult] =
        bytemuck::cast_slice(&bytemuck::cast_slice::<Sample, u32>(&samples)[..24]);
    assert_eq!(as_results[0].samples_used, 2);
    let want = volume_render::backward(&samples[..3], &as_results[0].into(), &grads[0].into());
    let got = grad_samples.read(&d).unwrap();
    for (k, (g, w)) in got.iter().zip(&want.samples).enumerate() {
        assert_eq!(*g, w.to_grad(), "sample {k}");
    }
    assert_eq!(
        got[2],
        SampleGrad::default(),
        "samples_used = 2 zeroes the third"
    );
    assert_eq!(got[3], sentinel, "no ray's sample");
    assert_ne!(got[0], SampleGrad::default());
    let bg = grad_bg.read(&d).unwrap();
    assert_eq!(
        bg,
        [1.0, -0.5, 0.25].map(|g: f32| (f64::from(g) * f64::from(0.7f32)) as f32)
    );
}

/// Adam's two shapes on the cpu device: the guarded entry steps the
/// elements from `first` on (those before it untouched), and the
/// straight-line entry, which has no guard, is refused a grid reaching
/// past the group.
#[test]
fn adam_steps_from_first_and_refuses_straight_line_grids_past_the_group() {
    use yamata_kernels::adam::{AdamParams, Update, UpdateBlocks};
    let d = device();
    let n = 600usize;
    let param = upload(&d, &vec![1.0f32; n]);
    let grad = upload(&d, &vec![0.5f32; n]);
    let (m, r) = (upload(&d, &vec![0.0f32; n]), upload(&d, &vec![0.0f32; n]));
    let p = AdamParams { n: n as u32, sparse: 0, lr_t: 0.1, beta1: 0.9, beta2: 0.99, epsilon: 1e-15, weight_decay: 0.0, first: 512 };
    let guarded = kernel::<Update>(&d);
    let b = Update { adam_param: &param, adam_grad: &grad, adam_m: &m, adam_r: &r };
    dispatch(&d, &guarded, &b, &p, [1, 1, 1]).unwrap();
    let (got, g) = (param.read(&d).unwrap(), grad.read(&d).unwrap());
    assert!(got[..512].iter().all(|&v| v == 1.0) && g[..512].iter().all(|&v| v == 0.5), "before first: untouched");
    // The first step moves a parameter by lr_t against its gradient's sign.
    assert!(got[512..].iter().all(|&v| (v - 0.9).abs() < 1e-6) && g[512..].iter().all(|&v| v == 0.0), "from first on: stepped");
    let straight = kernel::<UpdateBlocks>(&d);
    let b = UpdateBlocks { adam_param: &param, adam_grad: &grad, adam_m: &m, adam_r: &r };
    let whole = AdamParams { first: 0, ..p };
    let err = dispatch(&d, &straight, &b, &whole, [3, 1, 1]).unwrap_err().to_string();
    assert!(err.contains("whole workgroups inside the group"), "{err}");
    // Two whole workgroups fit (512 of 600).
    dispatch(&d, &straight, &b, &whole, [2, 1, 1]).unwrap();
    let got = param.read(&d).unwrap();
    assert!(got[..512].iter().all(|&v| (v - 0.9).abs() < 1e-6), "whole blocks stepped");
}

/// Adam's quads entry on the cpu device: whole quads only (the group's
/// last n % 4 elements are the guarded entry's), from a `first` that is a
/// multiple of 4 (another is refused).
#[test]
fn adam_quads_step_whole_quads_only() {
    use yamata_kernels::adam::{AdamParams, ElementQuad, UpdateQuads};
    let d = device();
    let n = 603usize;
    // Whole quads of floats, as the kernel's vec4 view binds them.
    let buf = |v: f32| upload(&d, &vec![v; 604]);
    let (param, grad, m, r) = (buf(1.0), buf(0.5), buf(0.0), buf(0.0));
    let view = |b| ArrayView::<ElementQuad>::assume(b);
    let k = kernel::<UpdateQuads>(&d);
    let b = UpdateQuads { aq_param: view(param.buffer()), aq_grad: view(grad.buffer()), aq_m: view(m.buffer()), aq_r: view(r.buffer()) };
    let p = AdamParams { n: n as u32, sparse: 0, lr_t: 0.1, beta1: 0.9, beta2: 0.99, epsilon: 1e-15, weight_decay: 0.0, first: 2 };
    let err = dispatch(&d, &k, &b, &p, [1, 1, 1]).unwrap_err().to_string();
    assert!(err.contains("multiple of 4"), "{err}");
    // One workgroup of 256 covers the 150 whole quads.
    dispatch(&d, &k, &b, &AdamParams { first: 0, ..p }, [1, 1, 1]).unwrap();
    let (got, g) = (param.read(&d).unwrap(), grad.read(&d).unwrap());
    assert!(got[..600].iter().all(|&v| (v - 0.9).abs() < 1e-6) && g[..600].iter().all(|&v| v == 0.0), "whole quads stepped");
    assert!(got[600..].iter().all(|&v| v == 1.0) && g[600..].iter().all(|&v| v == 0.5), "the last n % 4 untouched");
}
