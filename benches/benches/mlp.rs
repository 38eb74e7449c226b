//! The fully fused MLP (`kernels/mlp.wgsl`) per backend: forward (inference)
//! and a training step (training forward + backward with dL/dx) at a batch
//! of 2^16 rows, widths 32 / 64 / 128 (32 inputs, 2 hidden layers, 16
//! outputs), tiled vs the naive one-row-per-invocation kernel, and the two
//! weight-gradient reductions (per-tile atomics vs slices + a second pass)
//! at width 64. Criterion reports rows/s; a summary on stderr at the end adds
//! GFLOP/s, the tiled/naive speed-up and the fraction of the host's sgemm
//! peak, measured in the same run with `matrixmultiply` (1024^3, all cores).
//!
//! Flops: 2 in out per layer per row forward; the backward adds 2x that
//! (dL/dW and dL/dx of every layer), so a training step counts 3x the
//! forward's.
//!
//! Batches: the naive training step runs 2^12 rows (its backward does one
//! float atomic per weight per row: 10^9 of them at 2^16 rows and width
//! 128, minutes per step on the CPU backends); the cpu reference device
//! (an f64 oracle, not a fast path) runs 2^10. Rows/s is what compares.
//! Set `YAMATA_BENCH_BACKENDS` to choose backends.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput};
use yamata::{BackendKind, Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::mlp::{Mlp, MlpConfig, MlpKind, OutputActivation, WeightGradReduction};

const BATCH: u32 = 1 << 16;
const NAIVE_TRAIN_BATCH: u32 = 1 << 12;
const CPU_BATCH: u32 = 1 << 10;
const INPUT: u32 = 32;
const HIDDEN_LAYERS: u32 = 2;
const OUTPUT: u32 = 16;
const WIDTHS: [u32; 3] = [32, 64, 128];
/// Slices of the second-pass reduction.
const SLICES: u32 = 64;

/// One measured configuration, for the summary.
struct Stat {
    device: String,
    width: u32,
    kernel: &'static str,
    pass: &'static str,
    batch: u32,
    flops_per_row: f64,
    secs: f64,
}

static STATS: Mutex<Vec<Stat>> = Mutex::new(Vec::new());

/// GFLOP/s of a 1024^3 sgemm with matrixmultiply (best of 10 after a warm-up).
fn sgemm_peak() -> f64 {
    const N: usize = 1024;
    let a: Vec<f32> = (0..N * N).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let b: Vec<f32> = (0..N * N).map(|i| ((i * 104_729) % 1000) as f32 / 1000.0 - 0.5).collect();
    let mut c = vec![0.0f32; N * N];
    let mut best = f64::INFINITY;
    // Best of 10: the machine may be shared.
    for _ in 0..11 {
        let start = Instant::now();
        // SAFETY: a, b and c are N x N row-major (row stride N, column
        // stride 1), all of them allocated with N * N elements; c does not
        // alias a or b.
        unsafe {
            matrixmultiply::sgemm(
                N, N, N, 1.0, a.as_ptr(), N as isize, 1, b.as_ptr(), N as isize, 1, 0.0, c.as_mut_ptr(), N as isize, 1,
            );
        }
        best = best.min(start.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    2.0 * (N * N * N) as f64 / best / 1e9
}

/// Deterministic values in [-1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed | 1;
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

struct Buffers {
    x: TypedBuffer<f32>,
    y: TypedBuffer<f32>,
    dy: TypedBuffer<f32>,
    dx: TypedBuffer<f32>,
}

fn buffers(d: &dyn Device, batch: u32) -> yamata::Result<Buffers> {
    let n = batch as usize;
    Ok(Buffers {
        x: TypedBuffer::from_slice(d, &values(n * INPUT as usize, 1))?,
        y: TypedBuffer::new(d, n * OUTPUT as usize)?,
        dy: TypedBuffer::from_slice(d, &values(n * OUTPUT as usize, 2))?,
        dx: TypedBuffer::new(d, n * INPUT as usize)?,
    })
}

/// Bench one recording; its mean time per submission goes to the summary.
#[allow(clippy::too_many_arguments)]
fn measure(
    c: &mut Criterion,
    d: &dyn Device,
    rec: &Recording,
    width: u32,
    kernel: &'static str,
    pass: &'static str,
    batch: u32,
    flops_per_row: f64,
) {
    let label = yamata_benches::label(d);
    let mut group = c.benchmark_group(format!("mlp_{pass}_w{width}"));
    group.sample_size(10);
    group.sampling_mode(SamplingMode::Flat);
    group.warm_up_time(Duration::from_millis(300));
    group.measurement_time(Duration::from_secs(2));
    group.throughput(Throughput::Elements(u64::from(batch)));
    // (iterations, time) of every call; the last `sample_size` are the samples.
    let mut calls: Vec<(u64, Duration)> = Vec::new();
    group.bench_function(format!("{label}/{kernel}"), |b| {
        b.iter_custom(|iters| {
            let start = Instant::now();
            for _ in 0..iters {
                if let Err(e) = rec.submit(d, SubmitOptions::default()) {
                    panic!("{label}: {e}");
                }
            }
            let el = start.elapsed();
            calls.push((iters, el));
            el
        })
    });
    group.finish();
    let samples = &calls[calls.len().saturating_sub(10)..];
    let (iters, time) = samples.iter().fold((0u64, Duration::ZERO), |(i, t), &(n, d)| (i + n, t + d));
    if iters > 0 {
        let secs = time.as_secs_f64() / iters as f64;
        if let Ok(mut stats) = STATS.lock() {
            stats.push(Stat { device: label, width, kernel, pass, batch, flops_per_row, secs });
        }
    }
}

fn bench_device(c: &mut Criterion, d: &dyn Device) -> Result<(), String> {
    let cpu = d.info().backend == BackendKind::Cpu;
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", yamata_benches::label(d));
    for width in WIDTHS {
        for (otype, kernel) in [(MlpKind::FullyFusedMLP, "tiled"), (MlpKind::NaiveMLP, "naive")] {
            let config = MlpConfig {
                otype,
                ..MlpConfig::new(INPUT, OUTPUT, width, HIDDEN_LAYERS, OutputActivation::None)
            };
            let fwd_flops = config.forward_flops_per_row() as f64;
            let batch = if cpu { CPU_BATCH } else { BATCH };
            let train_batch = if otype == MlpKind::NaiveMLP { batch.min(NAIVE_TRAIN_BATCH) } else { batch };
            let mut mlp = Mlp::new(d, &config, batch).map_err(|e| err(&e))?;
            mlp.init(d, 1).map_err(|e| err(&e))?;
            let b = buffers(d, batch).map_err(|e| err(&e))?;

            let mut rec = Recording::new();
            mlp.record_inference(&mut rec, d, b.x.buffer(), batch, b.y.buffer()).map_err(|e| err(&e))?;
            measure(c, d, &rec, width, kernel, "fwd", batch, fwd_flops);

            let reductions: &[(WeightGradReduction, &'static str)] = if otype == MlpKind::FullyFusedMLP && width == 64 {
                &[(WeightGradReduction::Atomic, "tiled"), (WeightGradReduction::Slices(SLICES), "tiled+slices")]
            } else {
                &[(WeightGradReduction::Atomic, "")]
            };
            for &(reduction, name) in reductions {
                mlp.set_weight_grad_reduction(d, reduction).map_err(|e| err(&e))?;
                let mut rec = Recording::new();
                mlp.record_zero_grads(&mut rec);
                mlp.record_forward(&mut rec, d, b.x.buffer(), train_batch, b.y.buffer()).map_err(|e| err(&e))?;
                mlp.record_backward(&mut rec, d, b.x.buffer(), train_batch, b.dy.buffer(), Some(b.dx.buffer()))
                    .map_err(|e| err(&e))?;
                let name = if name.is_empty() { kernel } else { name };
                measure(c, d, &rec, width, name, "fwd+bwd", train_batch, 3.0 * fwd_flops);
            }
        }
    }
    Ok(())
}

fn summary(peak: f64) {
    let Ok(stats) = STATS.lock() else { return };
    eprintln!("\nMLP summary (I={INPUT}, H={HIDDEN_LAYERS}, O={OUTPUT}); host sgemm peak (matrixmultiply 1024^3, all cores): {peak:.1} GFLOP/s");
    eprintln!(
        "{:<44} {:>5} {:<13} {:<8} {:>7} {:>12} {:>9} {:>8} {:>9}",
        "device", "W", "kernel", "pass", "batch", "rows/s", "GFLOP/s", "of peak", "vs naive"
    );
    for s in stats.iter() {
        let rows = f64::from(s.batch) / s.secs;
        let gflops = rows * s.flops_per_row / 1e9;
        let naive = stats
            .iter()
            .find(|n| n.device == s.device && n.width == s.width && n.pass == s.pass && n.kernel == "naive")
            .map(|n| f64::from(n.batch) / n.secs);
        let speedup = match naive {
            Some(n) if s.kernel != "naive" => format!("{:.2}x", rows / n),
            _ => String::new(),
        };
        eprintln!(
            "{:<44} {:>5} {:<13} {:<8} {:>7} {:>12.3e} {:>9.2} {:>7.1}% {:>9}",
            s.device,
            s.width,
            s.kernel,
            s.pass,
            s.batch,
            rows,
            gflops,
            100.0 * gflops / peak,
            speedup
        );
    }
}

fn main() {
    let peak = sgemm_peak();
    eprintln!("bench: host sgemm peak {peak:.1} GFLOP/s (matrixmultiply, 1024^3)");
    let mut c = Criterion::default().configure_from_args();
    for device in yamata_benches::devices() {
        if let Err(e) = bench_device(&mut c, device.as_ref()) {
            eprintln!("bench: {e}");
        }
    }
    c.final_summary();
    summary(peak);
}
