//! End to end: the same scene trained on every backend for the same
//! seconds with that device's defaults, evaluated on the test split; one
//! PSNR-vs-seconds curve per backend in one SVG.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use yamata::Device;
use yamata_nerf::run::Metrics;

use crate::runs::{self, RenderSettings, RunSpec, Trained};
use crate::{BenchError, Plan, Progress};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EndToEndRow {
    pub backend: String,
    pub device: String,
    /// `None`: the run failed (`error` says why).
    pub run: Option<Trained>,
    /// Rendering a test view at the dataset's size (grid, early stop).
    pub render_ms_per_frame: Option<f64>,
    pub error: Option<String>,
}

pub fn run(devices: &[Arc<dyn Device>], plan: &Plan, data: &Path, out: &Path, progress: &mut Progress) -> Vec<EndToEndRow> {
    let mut rows = Vec::new();
    for (i, device) in devices.iter().enumerate() {
        let info = device.info();
        progress.stage(&format!("end to end: training on {} for {} s", info.backend, plan.train_seconds), i as f64 / devices.len().max(1) as f64);
        let dir = out.join("end_to_end").join(info.backend.to_string());
        let (run, render_ms_per_frame, error) = match one(device, plan, data, &dir) {
            Ok((m, ms)) => (Some(Trained::from_metrics(&m)), Some(ms), None),
            Err(e) => (None, None, Some(e.to_string())),
        };
        rows.push(EndToEndRow { backend: info.backend.to_string(), device: info.name.clone(), run, render_ms_per_frame, error });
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
