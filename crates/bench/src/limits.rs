//! The machine's own limits, measured in the same run as everything they
//! are compared with (absolute speeds on these machines vary by 2x from
//! session to session; a fraction of a limit measured alongside does not).
//!
//! - arithmetic: single-precision GEMM with `matrixmultiply` on all cores,
//!   the best of several 1024^3 (512^3 quick) products, 2 N^3 flops each;
//! - memory: a STREAM "copy" (`b[i] = a[i]`) and an in-place update
//!   (`a[i] = s a[i] + c`) over all cores with rayon, arrays far larger
//!   than the last-level cache, counted as STREAM does: the bytes read plus
//!   the bytes written. The limit is the better of the two. A copy's
//!   stores to lines it has not read cost the hardware a third transfer
//!   (write-allocate) that STREAM's count leaves out, so kernels that
//!   update in place (Adam, the hash-grid gradient) can move more counted
//!   bytes per second than a copy: measured 1.4-1.7x on this project's CI
//!   machines before the update probe existed.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What was measured, with how.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Limits {
    pub sgemm_gflops: f64,
    pub sgemm_n: usize,
    pub copy_gbs: f64,
    /// The in-place update's GB/s (read + write counted).
    #[serde(default)]
    pub update_gbs: f64,
    pub copy_mib: usize,
    /// Threads both used.
    pub threads: usize,
}

impl Limits {
    pub fn measure(quick: bool) -> Self {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        // matrixmultiply's pool reads this once, at its first threaded
        // call; it defaults to the *physical* core count, which undercounts
        // the vCPUs a VM's scheduler gives us.
        if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
            std::env::set_var("MATMUL_NUM_THREADS", threads.to_string());
        }
        let sgemm_n = if quick { 512 } else { 1024 };
        let copy_mib = if quick { 64 } else { 256 };
        Self {
            sgemm_gflops: sgemm_gflops(sgemm_n, if quick { 4 } else { 10 }),
            sgemm_n,
            copy_gbs: copy_gbs(copy_mib << 20, if quick { 4 } else { 10 }),
            update_gbs: update_gbs(copy_mib << 20, if quick { 4 } else { 10 }),
            copy_mib,
            threads,
        }
    }
}

impl Limits {
    /// The memory limit kernel rows are divided by: the better probe.
    pub fn memory_gbs(&self) -> f64 {
        self.copy_gbs.max(self.update_gbs)
    }
}

/// Deterministic values in [-0.5, 0.5).
fn values(n: usize, salt: usize) -> Vec<f32> {
    (0..n).map(|i| ((i.wrapping_mul(7919).wrapping_add(salt)) % 1000) as f32 / 1000.0 - 0.5).collect()
}

/// GFLOP/s of an n^3 sgemm, the best of `rounds` after a warm-up.
pub fn sgemm_gflops(n: usize, rounds: usize) -> f64 {
    let a = values(n * n, 1);
    let b = values(n * n, 104_729);
    let mut c = vec![0.0f32; n * n];
    let mut best = f64::INFINITY;
    for round in 0..=rounds {
        let start = Instant::now();
        // SAFETY: a, b and c are n x n row-major (row stride n, column
        // stride 1), each allocated with n * n elements; c aliases neither.
        unsafe {
            matrixmultiply::sgemm(
                n, n, n, 1.0, a.as_ptr(), n as isize, 1, b.as_ptr(), n as isize, 1, 0.0, c.as_mut_ptr(), n as isize, 1,
            );
        }
        if round > 0 {
            best = best.min(start.elapsed().as_secs_f64());
        }
    }
    std::hint::black_box(&c);
    2.0 * (n * n * n) as f64 / best / 1e9
}

/// GB/s of a parallel copy of `bytes` bytes (read + write counted), the best
/// of `rounds` after a warm-up that also faults every page in.
pub fn copy_gbs(bytes: usize, rounds: usize) -> f64 {
    let n = bytes / 4;
    let a = values(n, 3);
    let mut b = vec![0.0f32; n];
    // Chunks of 1 MiB: large enough to stream, many enough to balance.
    const CHUNK: usize = 1 << 18;
    let mut best = f64::INFINITY;
    for round in 0..=rounds {
        let start = Instant::now();
        b.par_chunks_mut(CHUNK).zip(a.par_chunks(CHUNK)).for_each(|(dst, src)| dst.copy_from_slice(src));
        if round > 0 {
            best = best.min(start.elapsed().as_secs_f64());
        }
    }
    std::hint::black_box(&b);
    2.0 * (4 * n) as f64 / best / 1e9
}

/// GB/s of a parallel in-place update of `bytes` bytes (each element read
/// and written: 2 x `bytes` counted), the best of `rounds` after a warm-up.
pub fn update_gbs(bytes: usize, rounds: usize) -> f64 {
    let n = bytes / 4;
    let mut a = values(n, 5);
    const CHUNK: usize = 1 << 18;
    let mut best = f64::INFINITY;
    for round in 0..=rounds {
        let start = Instant::now();
        // Contracts to a fixed point (|0.5 a + 0.25| stays below 1): no
        // overflow or denormals however many rounds run.
        a.par_chunks_mut(CHUNK).for_each(|chunk| chunk.iter_mut().for_each(|x| *x = 0.5 * *x + 0.25));
        if round > 0 {
            best = best.min(start.elapsed().as_secs_f64());
        }
    }
    std::hint::black_box(&a);
    2.0 * (4 * n) as f64 / best / 1e9
}
