//! A run's report: `metrics.json` (the numbers, the PSNR-vs-seconds curve
//! and the process's peak memory) and the curve's SVG plot.

use std::path::Path;

use serde::Serialize;

use super::Result;
use crate::eval::{self, CurvePoint};

/// The marks the curve reports crossings of.
pub const CURVE_MARKS_DB: [f64; 3] = [20.0, 25.0, 28.0];

/// `metrics.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Metrics {
    pub backend: String,
    pub device: String,
    pub data: String,
    pub split: String,
    pub background: String,
    pub steps: u64,
    pub train_seconds: f64,
    pub psnr: f64,
    pub ssim: f64,
    pub eval_views: usize,
    /// Of the `eval_views`, those scored through their masks (PSNR over
    /// kept pixels only).
    pub masked_views: usize,
    pub width: u32,
    pub height: u32,
    /// Mean compacted samples per ray over training.
    pub samples_per_ray: f64,
    /// Training rays per second (the budget's wall clock).
    pub rays_per_second: f64,
    pub samples_per_second: f64,
    /// Samples per ray when rendering the evaluation views.
    pub eval_samples_per_ray: f64,
    pub eval_seconds: f64,
    pub occupancy: bool,
    pub occupied_fraction: Option<f64>,
    pub early_stop: bool,
    pub batch_samples: u32,
    pub final_loss: f32,
    /// Seconds at which the curve first reached 20, 25 and 28 dB.
    pub crossings: Vec<(f64, Option<f64>)>,
    pub curve: Vec<CurvePoint>,
    pub per_view_psnr: Vec<f64>,
    /// The process's peak resident memory (Linux `VmHWM`), host side: on
    /// the CPU drivers here it includes the "device" buffers.
    pub peak_memory_bytes: Option<u64>,
    /// Divergences rolled back (each lowered the learning rate).
    pub rollbacks: u32,
    /// What the training steps of this run (this process) asked of the
    /// device: submissions (host waits), dispatches, host reads.
    pub step_traffic: yamata_compute::Traffic,
    /// Training steps this process ran (`steps` counts a resumed run's
    /// earlier ones too), the divisor of `step_traffic`.
    pub steps_run: u64,
    /// Wall seconds the PSNR curve's evaluations took (not in
    /// `train_seconds`), and the scheduled points left out to keep them
    /// under [`super::CURVE_MAX_SHARE`] of the training seconds.
    pub curve_seconds: f64,
    pub curve_skipped: u32,
}

/// Start [`peak_memory_bytes`] over from the current resident size (Linux:
/// writing 5 to `/proc/self/clear_refs` resets `VmHWM`), so that a run
/// measured after another reports its own peak. Without it (another OS, an
/// old kernel) the peak stays the process's, which the caller's report says.
pub fn reset_peak_memory() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Peak resident set size of this process, where the OS reports it.
pub fn peak_memory_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Write `metrics.json` and `psnr.svg` into `out`.
pub fn write(out: &Path, metrics: &Metrics) -> Result<()> {
    crate::io::write_json(&out.join("metrics.json"), metrics)?;
    eval::plot_psnr_curve(
        &out.join("psnr.svg"),
        &format!("test PSNR vs training time ({}, {})", metrics.backend, metrics.background),
        &[(metrics.backend.clone(), metrics.curve.clone())],
        &CURVE_MARKS_DB,
    )?;
    Ok(())
}
