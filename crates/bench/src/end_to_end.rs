//! End to end: the same scene trained on every backend for the same
//! seconds with that device's defaults, evaluated on the test split; one
//! PSNR-vs-seconds curve per backend in one SVG.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use yamata::Device;
use yamata_nerf::eval::CurvePoint;
use yamata_nerf::run::Metrics;

use crate::runs::{self, RenderSettings, RunSpec};
use crate::{BenchError, Plan, Progress};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EndToEndRow {
    pub backend: String,
    pub device: String,
    pub steps: u64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub train_seconds: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub samples_per_second: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub rays_per_second: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub samples_per_ray: f64,
    /// Seconds at which the test curve first reached 20, 25 and 28 dB.
    pub seconds_to_db: Vec<(f64, Option<f64>)>,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub ssim: f64,
    pub eval_views: usize,
    /// Rendering a test view at the dataset's size (grid, early stop).
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub render_ms_per_frame: f64,
    pub width: u32,
    pub height: u32,
    /// Peak resident memory over this backend's run (host side: on a CPU
    /// driver the "device" buffers are in it).
    pub peak_memory_bytes: Option<u64>,
    pub curve: Vec<CurvePoint>,
    pub error: Option<String>,
}

pub fn run(devices: &[Arc<dyn Device>], plan: &Plan, data: &Path, out: &Path, progress: &mut Progress) -> Vec<EndToEndRow> {
    let mut rows = Vec::new();
    for (i, device) in devices.iter().enumerate() {
        let info = device.info();
        progress.stage(&format!("end to end: training on {} for {} s", info.backend, plan.train_seconds), i as f64 / devices.len().max(1) as f64);
        let dir = out.join("end_to_end").join(info.backend.to_string());
        rows.push(match one(device, plan, data, &dir) {
            Ok((m, render_ms)) => row(&m, render_ms),
            Err(e) => EndToEndRow::failed(device.as_ref(), e.to_string()),
        });
    }
    rows
}

fn one(device: &Arc<dyn Device>, plan: &Plan, data: &Path, dir: &Path) -> Result<(Metrics, f64), BenchError> {
    let spec = RunSpec {
        data,
        out: dir.to_path_buf(),
        seconds: plan.train_seconds,
        eval_views: plan.eval_views,
        curve_points: plan.curve_points,
        curve_rays: plan.curve_rays,
    };
    let (settings, network) = runs::defaults(device.as_ref());
    let metrics = runs::train(device, &spec, settings, network)?;
    let mut field = runs::load(device, dir)?;
    let test = runs::test_split(data)?;
    let r = runs::render(&mut field, &test, 1, RenderSettings::DEFAULT, plan.render_repeats)?;
    Ok((metrics, r.ms_per_frame))
}

fn row(m: &Metrics, render_ms: f64) -> EndToEndRow {
    EndToEndRow {
        backend: m.backend.clone(),
        device: m.device.clone(),
        steps: m.steps,
        train_seconds: m.train_seconds,
        samples_per_second: m.samples_per_second,
        rays_per_second: m.rays_per_second,
        samples_per_ray: m.samples_per_ray,
        seconds_to_db: m.crossings.clone(),
        psnr: m.psnr,
        ssim: m.ssim,
        eval_views: m.eval_views,
        render_ms_per_frame: render_ms,
        width: m.width,
        height: m.height,
        peak_memory_bytes: m.peak_memory_bytes,
        curve: m.curve.clone(),
        error: None,
    }
}

impl EndToEndRow {
    fn failed(device: &dyn Device, error: String) -> Self {
        let info = device.info();
        Self {
            backend: info.backend.to_string(),
            device: info.name.clone(),
            steps: 0,
            train_seconds: 0.0,
            samples_per_second: 0.0,
            rays_per_second: 0.0,
            samples_per_ray: 0.0,
            seconds_to_db: Vec::new(),
            psnr: f64::NAN,
            ssim: f64::NAN,
            eval_views: 0,
            render_ms_per_frame: f64::NAN,
            width: 0,
            height: 0,
            peak_memory_bytes: None,
            curve: Vec::new(),
            error: Some(error),
        }
    }
}
