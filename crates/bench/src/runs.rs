//! Training and rendering runs shared by the end-to-end, trade-off and
//! skipping sections: one short `yamata train` each (the same
//! [`yamata_nerf::run::train`]), and a timed render of test views.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use yamata::Device;
use yamata_nerf::dataset::{Dataset, Split};
use yamata_nerf::eval;
use yamata_nerf::field::Field;
use yamata_nerf::march::Views;
use yamata_nerf::model::network::NetworkConfig;
use yamata_nerf::run::{self, Budget, Metrics, TrainJob};
use yamata_nerf::train::{MachineDefaults, TrainSettings};

use crate::BenchError;

/// What a training run measured (the end-to-end and trade-off rows both
/// carry one).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Trained {
    pub steps: u64,
    pub train_seconds: f64,
    pub samples_per_second: f64,
    pub rays_per_second: f64,
    /// Compacted samples per ray that reached the full network.
    pub samples_per_ray: f64,
    /// Seconds at which the test curve first reached 20, 25 and 28 dB.
    pub seconds_to_db: Vec<(f64, Option<f64>)>,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub ssim: f64,
    pub eval_views: usize,
    pub width: u32,
    pub height: u32,
    /// Peak resident memory over this run (host side: on a CPU driver the
    /// "device" buffers are in it).
    pub peak_memory_bytes: Option<u64>,
    pub curve: Vec<yamata_nerf::eval::CurvePoint>,
    /// Wall seconds of the curve's evaluations, beside `train_seconds`
    /// (reports written before it was measured read 0).
    #[serde(default)]
    pub curve_seconds: f64,
}

impl Trained {
    pub fn from_metrics(m: &Metrics) -> Self {
        Self {
            steps: m.steps,
            train_seconds: m.train_seconds,
            samples_per_second: m.samples_per_second,
            rays_per_second: m.rays_per_second,
            samples_per_ray: m.samples_per_ray,
            seconds_to_db: m.crossings.clone(),
            psnr: m.psnr,
            ssim: m.ssim,
            eval_views: m.eval_views,
            width: m.width,
            height: m.height,
            peak_memory_bytes: m.peak_memory_bytes,
            curve: m.curve.clone(),
            curve_seconds: m.curve_seconds,
        }
    }

    /// Seconds to `db` on the test curve, if it got there.
    pub fn seconds_to(&self, db: f64) -> Option<f64> {
        self.seconds_to_db.iter().find(|(d, _)| *d == db).and_then(|(_, s)| *s)
    }
}

/// A training run's inputs: the device's defaults, then `tweak`.
pub struct RunSpec<'a> {
    pub data: &'a Path,
    pub out: PathBuf,
    pub seconds: f64,
    pub eval_views: usize,
    pub curve_points: u32,
    pub curve_rays: u32,
}

/// The settings and network `yamata train` uses on `device` with no flags.
pub fn defaults(device: &dyn Device) -> (TrainSettings, NetworkConfig) {
    let m = MachineDefaults::for_device(device.info());
    (m.settings(), m.network(1.0))
}

/// Train with `settings` and `network` for `spec.seconds`, evaluate, and
/// return the metrics (also written to `spec.out/metrics.json`).
pub fn train(
    device: &Arc<dyn Device>,
    spec: &RunSpec,
    settings: TrainSettings,
    network: NetworkConfig,
) -> Result<Metrics, BenchError> {
    let info = device.info();
    let job = TrainJob {
        eval_views: Some(spec.eval_views),
        curve_points: spec.curve_points,
        curve_rays: spec.curve_rays,
        ..TrainJob::new(spec.data, &spec.out, Budget::Seconds(spec.seconds), settings, Some(network), info)
    };
    run::reset_peak_memory();
    Ok(run::train(device.clone(), &job, &mut |_| {})?)
}

/// How the renderer is set for a timed render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    pub occupancy: bool,
    pub early_stop: bool,
    /// The march's smallest step, relative to the trained one.
    pub step_scale: f32,
}

impl RenderSettings {
    pub const DEFAULT: Self = Self { occupancy: true, early_stop: true, step_scale: 1.0 };
}

/// What rendering the test views gave.
#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct Rendering {
    /// Mean wall-clock milliseconds per frame (the best of the repeats).
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub ms_per_frame: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub psnr: f64,
    #[serde(deserialize_with = "yamata_nerf::io::nan_if_null")]
    pub samples_per_ray: f64,
    pub frames: usize,
}

/// Render the first `views` test views with `settings`, timing each frame
/// (best of `repeats`), PSNR over all their pixels on white.
pub fn render(field: &mut Field, test: &Dataset, views: usize, settings: RenderSettings, repeats: usize) -> Result<Rendering, BenchError> {
    let uploaded = Views::upload(field.device.as_ref(), test)?;
    let grid = if settings.occupancy { None } else { field.grid.take() };
    let march = field.march;
    field.march.min_step *= settings.step_scale;
    field.march.max_step = field.march.max_step.max(field.march.min_step);
    let result = render_views(field, &uploaded, views.min(test.images.len()).max(1), settings.early_stop, repeats);
    field.march = march;
    if let Some(g) = grid {
        field.grid = Some(g);
    }
    result
}

fn render_views(field: &Field, views: &Views, n: usize, early_stop: bool, repeats: usize) -> Result<Rendering, BenchError> {
    let (mut seconds, mut se, mut count, mut rays, mut samples) = (0.0, 0.0, 0usize, 0u64, 0u64);
    // No untimed warm-up: every caller renders after the run's own
    // evaluation, which built the inference pipelines on this device (the
    // device's kernel cache keeps them).
    for i in 0..n {
        let mut best = f64::INFINITY;
        let mut last = None;
        for _ in 0..repeats.max(1) {
            let t0 = Instant::now();
            let r = field.render_image(views, i as u32, [1.0; 3], early_stop)?;
            best = best.min(t0.elapsed().as_secs_f64());
            last = Some(r);
        }
        seconds += best;
        if let Some(r) = last {
            se += eval::mse(&r.rgb, &r.target)? * r.rgb.len() as f64;
            count += r.rgb.len();
            rays += r.rays() as u64;
            samples += r.samples;
        }
    }
    Ok(Rendering {
        ms_per_frame: 1e3 * seconds / n as f64,
        psnr: eval::psnr_from_mse(se / count.max(1) as f64),
        samples_per_ray: samples as f64 / rays.max(1) as f64,
        frames: n,
    })
}

/// The field a run saved, for rendering.
pub fn load(device: &Arc<dyn Device>, out: &Path) -> Result<Field, BenchError> {
    Ok(run::load_field(device.clone(), out)?.0)
}

/// The test split of `data`.
pub fn test_split(data: &Path) -> Result<Dataset, BenchError> {
    Ok(run::load_split(data, Split::Test, 1)?)
}
