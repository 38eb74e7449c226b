//! The families whose SPIR-V is the most involved (float atomics, workgroup
//! barriers and shared memory, a three-dispatch scan, compositing) run under
//! the Khronos validation layer, which must report nothing. Conformance
//! checks their numbers on every backend but not the layer; the numeric
//! checks here stay so a clean run is also a correct one.

mod common;

use common::{assert_no_validation_errors, device, Rng};
use yamata_compute::{groups_for, Recording, Specialization, SubmitOptions, TypedBuffer};
use yamata_kernels::reduce::{Sum, SumParams};
use yamata_kernels::scan::{AddBlockOffsets, OffsetParams, ScanBlocks, ScanParams};
use yamata_kernels::volume_render::{Forward, RayRange, RayResult, RenderParams, Sample};
use yamata_kernels::EntryPoint;
use yamata_reference::scan::{exclusive_scan, scan_blocks, BlockScan};
use yamata_reference::volume_render::forward_rays;
use yamata_reference::reduce;

#[test]
fn reduce_sum_is_validation_clean() {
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
    let k = Sum::kernel(&*dev, &Specialization::new()).unwrap();
    assert!(k.kernel().interface().uses_float_atomics);
    let wg = k.workgroup_size()[0];
    let groups = groups_for(n as u64, wg, 64);
    let params = SumParams { n: n as u32 };
    // Zero the result, then sum into it, in one submission: the dispatch
    // must see the fill (the buffer held 12345 before).
    let mut rec = Recording::new();
    rec.fill(out.buffer(), 0);
    k.dispatch(&mut rec, &Sum { sum_in: &input, sum_out: &out }, &params, [groups, 1, 1]);
    let report = rec.submit(&*dev, SubmitOptions { timestamps: true }).unwrap();
    let got = f64::from(out.read(&*dev).unwrap()[0]);
    let reduce::Summation {
        sum: want, abs_sum, ..
    } = reduce::summation(&x);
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

#[test]
fn scan_blocks_and_full_scan_are_validation_clean() {
    let Some(dev) = device() else { return };
    // A non-default workgroup size exercises specialization.
    let spec: Specialization = [("WORKGROUP_SIZE".to_string(), 64.0)].into();
    let scan = ScanBlocks::kernel(&*dev, &spec).unwrap();
    let add = AddBlockOffsets::kernel(&*dev, &spec).unwrap();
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
    let scan_input = ScanBlocks { scan_in: &input, scan_out: &out, block_sums: &block_sums };
    let mut rec = Recording::new();
    scan.dispatch(&mut rec, &scan_input, &ScanParams { n: n as u32 }, [blocks as u32, 1, 1]);
    rec.submit(&*dev, SubmitOptions::default()).unwrap();
    let BlockScan {
        scanned,
        block_sums: want_totals,
    } = scan_blocks(&x, block);
    assert_eq!(out.read(&*dev).unwrap(), scanned);
    assert_eq!(block_sums.read(&*dev).unwrap(), want_totals);

    // All three phases in one submission, each reading the one before:
    // scan the blocks, scan the block totals (one block), add the offsets.
    let scan_totals = ScanBlocks { scan_in: &block_sums, scan_out: &block_offsets, block_sums: &grand_total };
    let add_offsets = AddBlockOffsets { offset_data: &out, block_offsets: &block_offsets };
    let mut rec = Recording::new();
    rec.fill(out.buffer(), u32::MAX);
    scan.dispatch(&mut rec, &scan_input, &ScanParams { n: n as u32 }, [blocks as u32, 1, 1]);
    scan.dispatch(&mut rec, &scan_totals, &ScanParams { n: blocks as u32 }, [1, 1, 1]);
    add.dispatch(&mut rec, &add_offsets, &OffsetParams { n: n as u32 }, [blocks as u32, 1, 1]);
    rec.submit(&*dev, SubmitOptions::default()).unwrap();
    assert_eq!(out.read(&*dev).unwrap(), exclusive_scan(&x));
    // The total of the whole input, taken as one block.
    assert_eq!(
        grand_total.read(&*dev).unwrap(),
        scan_blocks(&x, n).block_sums
    );
    assert_no_validation_errors();
}

#[test]
fn volume_render_forward_is_validation_clean() {
    let Some(dev) = device() else { return };
    let mut rng = Rng::new(4);
    // Rays of 0, 1, 7 and 24 random samples, and one of 40 dense samples
    // (sigma * delta = 1.25 each) that terminates early: T = e^-8.75 > 1e-4
    // after 7 samples, e^-10 < 1e-4 after 8, far from the threshold in f32.
    let counts = [0usize, 1, 7, 24, 40];
    let mut samples = Vec::new();
    let mut rays = Vec::new();
    for (ray, &count) in counts.iter().enumerate() {
        rays.push(RayRange {
            first: samples.len() as u32,
            count: count as u32,
        });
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

    let k = Forward::kernel(&*dev, &Specialization::new()).unwrap();
    let sb = TypedBuffer::from_slice(&*dev, &samples).unwrap();
    let rb = TypedBuffer::from_slice(&*dev, &rays).unwrap();
    let bb = TypedBuffer::from_slice(&*dev, &background).unwrap();
    let out = TypedBuffer::<RayResult>::new(&*dev, counts.len()).unwrap();
    let params = RenderParams {
        n_rays: counts.len() as u32,
        min_transmittance: min_t,
    };
    let bindings = Forward { fw_samples: &sb, fw_rays: &rb, fw_background: &bb, fw_results: &out };
    let mut rec = Recording::new();
    k.dispatch(&mut rec, &bindings, &params, [1, 1, 1]);
    rec.submit(&*dev, SubmitOptions::default()).unwrap();
    let got = out.read(&*dev).unwrap();
    // NeRF eq. 3 in f64, with the kernel's early termination.
    let want = forward_rays(&samples, &rays, &background, min_t).unwrap();
    assert_eq!(got.len(), want.len());
    for (ray, (res, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(res.samples_used as usize, w.samples_used, "ray {ray}");
        // f32 accumulation over <= 40 samples of values <= ~2.5.
        let close = |g: f32, w: f64, what: &str| {
            assert!(
                (f64::from(g) - w).abs() <= 2e-5 * w.abs().max(1.0),
                "ray {ray} {what}: {g} vs {w}"
            );
        };
        close(res.r, w.color[0], "r");
        close(res.g, w.color[1], "g");
        close(res.b, w.color[2], "b");
        close(res.opacity, w.opacity, "opacity");
        close(res.depth, w.depth, "depth");
        close(res.transmittance, w.transmittance, "transmittance");
    }
    assert_eq!(got[0].samples_used, 0);
    assert_eq!(
        got[4].samples_used, 8,
        "early termination after the 8th dense sample"
    );
    assert_no_validation_errors();
}

