//! The optimizer and the loss, per backend:
//! - one fused Adam step over the default model's parameter count,
//!   2^20 (dense, weight decay) + 2^19 * 16 (sparse) = 9,437,184 params, with
//!   every gradient non-zero (the sparse group's worst case), in params/s;
//! - the Huber loss over 2^18 rows x 3 channels in the renderer's layout
//!   (pred stride 8, grad stride 4), gradient and device-reduced loss, in rows/s.
//!
//! The Adam step clears the gradients, so each iteration first copies them
//! back in from a stash; where the device has timestamps only the Adam
//! dispatches' device time is counted (criterion's `iter_custom`), else the
//! whole submission's wall time (copies included) is.

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use yamata::{Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::adam::{Adam, AdamConfig, ParamGroup};
use yamata_nerf::model::loss::{Loss, LossBatch, LossConfig};

const DENSE: usize = 1 << 20;
const SPARSE: usize = (1 << 19) * 16;
const ROWS: usize = 1 << 18;

/// Deterministic values in [-0.5, 0.5), never exactly 0.
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed | 1;
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 + 0.5) / (1u64 << 24) as f32 - 0.5
        })
        .collect()
}

fn adam(c: &mut Criterion) {
    let mut group = c.benchmark_group("adam_step_9.4M_params");
    group.sample_size(10);
    group.throughput(Throughput::Elements((DENSE + SPARSE) as u64));
    let host = [(values(DENSE, 1), values(DENSE, 2)), (values(SPARSE, 3), values(SPARSE, 4))];
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let setup = || -> Result<_, String> {
            let e = |e: yamata::Error| e.to_string();
            let mut bufs = Vec::new();
            for (p, g) in &host {
                bufs.push((
                    TypedBuffer::from_slice(d, p).map_err(e)?,
                    TypedBuffer::from_slice(d, g).map_err(e)?,
                    TypedBuffer::from_slice(d, g).map_err(e)?,
                ));
            }
            let groups = vec![
                ParamGroup::mlp("mlp", bufs[0].0.buffer().clone(), bufs[0].1.buffer().clone(), DENSE as u32),
                ParamGroup::hash_table("hash", bufs[1].0.buffer().clone(), bufs[1].1.buffer().clone(), SPARSE as u32),
            ];
            let adam = Adam::new(d, AdamConfig::default(), groups).map_err(|e| e.to_string())?;
            Ok((bufs, adam))
        };
        let (bufs, adam) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {}: {e}", yamata_benches::label(d));
                continue;
            }
        };
        let mut rec = Recording::new();
        for (_, grad, stash) in &bufs {
            rec.copy(stash.buffer(), grad.buffer(), grad.buffer().size());
        }
        adam.record_step(&mut rec, d);
        let copies = bufs.len();
        let timestamps = d.info().caps.timestamps;
        group.bench_function(yamata_benches::label(d), |bencher| {
            bencher.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let start = Instant::now();
                    let report = rec
                        .submit(d, SubmitOptions { timestamps })
                        .unwrap_or_else(|e| panic!("{}: {e}", yamata_benches::label(d)));
                    let wall = start.elapsed();
                    let device_ns: Option<u64> = report.command_ns.get(copies..).and_then(|adam| adam.iter().copied().sum());
                    total += device_ns.map_or(wall, Duration::from_nanos);
                }
                total
            })
        });
    }
    group.finish();
}

fn loss(c: &mut Criterion) {
    let mut group = c.benchmark_group("huber_loss_256k_rows_x3");
    group.sample_size(10);
    group.throughput(Throughput::Elements(ROWS as u64));
    let pred = values(ROWS * 8, 5);
    let target: Vec<f32> = values(ROWS * 3, 6).iter().map(|v| v + 0.5).collect();
    for device in yamata_benches::devices() {
        let d = device.as_ref();
        let setup = || -> yamata::Result<_> {
            Ok((
                Loss::new(d, LossConfig::Huber { delta: 0.1 })?,
                TypedBuffer::from_slice(d, &pred)?,
                TypedBuffer::from_slice(d, &target)?,
                TypedBuffer::<f32>::zeroed(d, ROWS * 4)?,
                TypedBuffer::<f32>::new(d, 1)?,
            ))
        };
        let (loss, p, t, g, out) = match setup() {
            Ok(v) => v,
            Err(e) => {
                eprintln!("bench: {}: {e}", yamata_benches::label(d));
                continue;
            }
        };
        let batch = LossBatch {
            pred: p.buffer(),
            pred_stride: 8,
            target: t.buffer(),
            weight: None,
            grad: g.buffer(),
            grad_stride: 4,
            n_rows: ROWS as u32,
            channels: 3,
        };
        let mut rec = Recording::new();
        if let Err(e) = loss.record(&mut rec, &batch, out.buffer()) {
            eprintln!("bench: {}: {e}", yamata_benches::label(d));
            continue;
        }
        group.bench_function(yamata_benches::label(d), |bencher| {
            bencher.iter(|| {
                if let Err(e) = rec.submit(d, SubmitOptions::default()) {
                    panic!("{}: {e}", yamata_benches::label(d));
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, adam, loss);
criterion_main!(benches);
