//! Hash encoding forward and backward (both scatter modes) with instant-ngp's
//! default grid (L=16, F=2, T=2^19, 16..2048), at 2^16, 2^17 and 2^18
//! points, per backend, in points/s (criterion's element throughput).
//!
//! Two point distributions: `random` (uniform in the cube: no two points of
//! a tile share a cell except at the coarsest levels) and `rays` (runs of
//! 256 consecutive samples 1/512 apart along random rays, as a NeRF
//! training batch orders them: at coarse levels a 64-point tile falls in
//! one or two cells), since the merged backward's gain depends on how often
//! a tile's points share a cell.

use std::time::Instant;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::hash_grid::{BackwardMode, HashGrid, HashGridConfig};

const SIZES: [u32; 3] = [1 << 16, 1 << 17, 1 << 18];
const PER_RAY: usize = 256;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn positions(n: usize, rays: bool) -> Vec<f32> {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    if !rays {
        return (0..3 * n).map(|_| rng.next()).collect();
    }
    let mut p = Vec::with_capacity(3 * n);
    while p.len() < 3 * n {
        let o = [rng.next(), rng.next(), rng.next()];
        let d = [rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
        for k in 0..PER_RAY {
            let t = k as f32 / 512.0;
            p.extend((0..3).map(|a| (o[a] + t * d[a] / len).clamp(0.0, 1.0)));
        }
    }
    p.truncate(3 * n);
    p
}

/// Merged vs atomic backward at the largest size, interleaved (so a busy
/// machine slows both alike): the best of `ROUNDS` wall-clock times each,
/// printed as one line per distribution.
fn merged_vs_atomic(
    d: &dyn Device,
    grid: &mut HashGrid,
    inputs: &[(&str, TypedBuffer<f32>)],
    grad: &TypedBuffer<f32>,
    n: u32,
) -> Result<(), Box<dyn std::error::Error>> {
    const ROUNDS: usize = 5;
    for (dist, pos) in inputs {
        let mut best = [f64::INFINITY; 2];
        for _ in 0..ROUNDS {
            for (i, mode) in [BackwardMode::Merged, BackwardMode::Atomic].into_iter().enumerate() {
                grid.set_backward_mode(mode);
                let mut rec = Recording::new();
                grid.record_backward(&mut rec, d, pos.buffer(), n, grad.buffer())?;
                let start = Instant::now();
                rec.submit(d, SubmitOptions::default())?;
                best[i] = best[i].min(start.elapsed().as_secs_f64());
            }
        }
        println!(
            "hash_grid backward {} {dist} n={n}: merged {:.1} ms ({:.3} Mpoints/s), atomic {:.1} ms ({:.3} Mpoints/s): merged is {:.2}x atomic",
            yamata_benches::label(d),
            best[0] * 1e3,
            f64::from(n) / best[0] / 1e6,
            best[1] * 1e3,
            f64::from(n) / best[1] / 1e6,
            best[1] / best[0]
        );
    }
    grid.set_backward_mode(BackwardMode::for_device(d));
    Ok(())
}

fn bench(c: &mut Criterion) {
    let config = HashGridConfig::default();
    let width = config.output_width() as usize;
    let max = *SIZES.iter().max().unwrap_or(&1) as usize;
    let mut rng = Rng(7);
    let d_out: Vec<f32> = (0..max * width).map(|_| rng.next() - 0.5).collect();
    let inputs = [("random", positions(max, false)), ("rays", positions(max, true))];
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let label = yamata_benches::label(d);
        let setup = || -> Result<_, Box<dyn std::error::Error>> {
            let grid = HashGrid::new(d, config.clone())?;
            grid.init(d, 1)?;
            let pos = inputs
                .iter()
                .map(|(_, p)| TypedBuffer::from_slice(d, p))
                .collect::<yamata::Result<Vec<_>>>()?;
            Ok((grid, pos, TypedBuffer::<f32>::new(d, max * width)?, TypedBuffer::from_slice(d, &d_out)?))
        };
        let (mut grid, pos, out, grad) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {label}: {e}");
                continue;
            }
        };
        let named: Vec<(&str, TypedBuffer<f32>)> = inputs.iter().map(|(n, _)| *n).zip(pos.iter().cloned()).collect();
        if let Err(e) = merged_vs_atomic(d, &mut grid, &named, &grad, max as u32) {
            eprintln!("bench: {label}: {e}");
        }
        for (direction, mode) in [("forward", None), ("backward_merged", Some(BackwardMode::Merged)), ("backward_atomic", Some(BackwardMode::Atomic))] {
            let mut group = c.benchmark_group(format!("hash_grid_{direction}"));
            group.sample_size(10);
            group.warm_up_time(std::time::Duration::from_millis(500));
            group.measurement_time(std::time::Duration::from_secs(2));
            if let Some(m) = mode {
                grid.set_backward_mode(m);
            }
            for (k, (dist, _)) in inputs.iter().enumerate() {
                for &n in &SIZES {
                    let mut rec = Recording::new();
                    let recorded = match mode {
                        None => grid.record_forward(&mut rec, d, pos[k].buffer(), n, out.buffer()),
                        Some(_) => grid.record_backward(&mut rec, d, pos[k].buffer(), n, grad.buffer()),
                    };
                    if let Err(e) = recorded {
                        eprintln!("bench: {label}: {e}");
                        continue;
                    }
                    group.throughput(Throughput::Elements(u64::from(n)));
                    group.bench_function(BenchmarkId::new(format!("{label}/{dist}"), n), |b| {
                        b.iter(|| {
                            if let Err(e) = rec.submit(d, SubmitOptions::default()) {
                                panic!("{label}: {e}");
                            }
                        })
                    });
                }
            }
            group.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
