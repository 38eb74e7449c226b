//! A whole run, as `yamata train` / `eval` / `demo` do it: load the data,
//! train within a budget while recording the PSNR-vs-seconds curve, save
//! checkpoints, evaluate a split and write `metrics.json` and the renders.
//! The CLI adds the progress bar; tests call this directly.
//!
//! [`cameras`]: orbits, scaled cameras and rendering a camera path;
//! [`report`]: `metrics.json`, peak memory and the curve's plot.

pub mod cameras;
pub mod report;

pub use cameras::{orbit_cameras, render_path, scaled_camera};
pub use report::{peak_memory_bytes, reset_peak_memory, Metrics, CURVE_MARKS_DB};

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use yamata_compute::Device;

use crate::checkpoint::Checkpoint;
use crate::dataset::{self, Background, Dataset, LoadOptions, Split};
use crate::eval::{self, CurvePoint};
use crate::march::{RaySource, Views};
use crate::model::network::NetworkConfig;
use crate::train::state::{RunInfo, RunMeta};
use crate::field::Field;
use crate::train::{StepStats, TrainSettings, Trainer};

pub use crate::error::{Result, RunError};

/// How an instant-ngp `transforms.json` (one file) is split by default:
/// every 8th frame is held out for val/test (the LLFF / mip-NeRF convention).
pub const DEFAULT_NGP_SPLIT: dataset::NgpSplit = dataset::NgpSplit::EveryNth(8);

/// NeRF-synthetic (`transforms_{train,val,test}.json`) or instant-ngp
/// (`transforms.json`, split by [`DEFAULT_NGP_SPLIT`]).
pub fn load_split(data: &Path, split: Split, downscale: u32) -> Result<Dataset> {
    load_split_with(data, split, downscale, DEFAULT_NGP_SPLIT)
}

/// [`load_split`] with the instant-ngp hold-out chosen (ignored for
/// NeRF-synthetic data, which comes split).
pub fn load_split_with(data: &Path, split: Split, downscale: u32, ngp_split: dataset::NgpSplit) -> Result<Dataset> {
    let opts = LoadOptions { downscale };
    if data.join("transforms_train.json").is_file() {
        return Ok(dataset::load_blender(data, split, opts)?);
    }
    let ngp = if data.is_file() { data.to_path_buf() } else { data.join("transforms.json") };
    if ngp.is_file() {
        return Ok(dataset::load_ngp(&ngp, split, ngp_split, opts)?);
    }
    Err(RunError::File {
        path: data.to_path_buf(),
        msg: "no transforms_train.json (NeRF-synthetic) or transforms.json (instant-ngp) here".into(),
    })
}

/// When training stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Budget {
    Steps(u64),
    /// Wall-clock training seconds (curve evaluations excluded).
    Seconds(f64),
}

impl Budget {
    fn progress(&self, step: u64, seconds: f64) -> f64 {
        match *self {
            Budget::Steps(n) => step as f64 / n.max(1) as f64,
            Budget::Seconds(s) => seconds / s.max(1e-9),
        }
    }
    fn done(&self, step: u64, seconds: f64) -> bool {
        self.progress(step, seconds) >= 1.0
    }
}

#[derive(Clone, Debug)]
pub struct TrainJob {
    pub data: PathBuf,
    pub out: PathBuf,
    pub budget: Budget,
    pub settings: TrainSettings,
    /// `None`: instant-ngp's network for the scene's `aabb_scale`.
    pub network: Option<NetworkConfig>,
    pub downscale: u32,
    /// The instant-ngp hold-out (NeRF-synthetic data comes split).
    pub ngp_split: dataset::NgpSplit,
    pub eval_split: Split,
    pub eval_background: Background,
    /// Test images evaluated at the end (`None`: all).
    pub eval_views: Option<usize>,
    /// Steps between checkpoints (`None`: only at the end).
    pub checkpoint_every: Option<u64>,
    /// Curve points in the budget (about; at least every 10 steps apart).
    pub curve_points: u32,
    /// Test rays per curve point.
    pub curve_rays: u32,
    pub resume: bool,
    pub backend: String,
    pub device: String,
}

/// Progress reported to the caller (the CLI's bar).
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    pub stats: StepStats,
    pub seconds: f64,
    /// Last curve PSNR (test pixels).
    pub psnr: Option<f64>,
    pub rays_per_second: f64,
    pub fraction: f64,
}

/// The curve's fixed test pixels: one seed for the whole run.
const CURVE_SEED: u32 = 0x00c0_ffee;
fn curve_psnr(field: &Field, test: &Views, rays: u32, background: [f32; 3]) -> Result<f64> {
    let r = field.render(test, RaySource::Random { seed: CURVE_SEED }, background, rays, true)?;
    Ok(eval::psnr(&r.rgb, &r.target)?)
}

fn background_color(b: Background) -> Result<[f32; 3]> {
    b.color().ok_or_else(|| RunError::Invalid("evaluation needs a fixed background (white or black), not random".into()))
}

/// Train, then evaluate and write everything into `job.out`.
pub fn train(device: Arc<dyn Device>, job: &TrainJob, progress: &mut dyn FnMut(&Progress)) -> Result<Metrics> {
    let train = load_split_with(&job.data, Split::Train, job.downscale, job.ngp_split)?;
    let test = load_split_with(&job.data, job.eval_split, job.downscale, job.ngp_split)?;
    let eval_bg = background_color(job.eval_background)?;
    std::fs::create_dir_all(&job.out).map_err(|e| RunError::File { path: job.out.clone(), msg: e.to_string() })?;

    let (mut trainer, mut info) = if job.resume {
        let ckpt = Checkpoint::load(&job.out)?;
        let (t, meta) = Trainer::resume(device.clone(), &train, &ckpt)?;
        (t, meta.run)
    } else {
        let config = job.network.clone().unwrap_or_else(|| NetworkConfig::instant_ngp(f64::from(train.aabb_scale)));
        let t = Trainer::new(device.clone(), &train, config, job.settings.clone())?;
        let info = RunInfo {
            data: job.data.display().to_string(),
            backend: job.backend.clone(),
            device: job.device.clone(),
            train_seconds: 0.0,
            curve: Vec::new(),
        };
        (t, info)
    };
    let test_views = Views::upload(device.as_ref(), &test)?;
    let curve_rays = job.curve_rays.max(1);

    // Curve spacing: by time for a time budget, by steps for a step budget.
    let every_seconds = match job.budget {
        Budget::Seconds(s) => s / f64::from(job.curve_points.max(1)),
        Budget::Steps(_) => f64::INFINITY,
    };
    let every_steps = match job.budget {
        Budget::Steps(n) => (n / u64::from(job.curve_points.max(1))).max(1),
        Budget::Seconds(_) => u64::MAX,
    };
    let mut seconds = info.train_seconds;
    let mut last_curve = (seconds, trainer.step());
    let (mut rays, mut samples) = (0u64, 0u64);
    let mut last: Option<StepStats> = None;
    let mut psnr_now = info.curve.last().map(|c| c.psnr);
    if info.curve.is_empty() {
        let p = curve_psnr(&trainer.field, &test_views, curve_rays, eval_bg)?;
        info.curve.push(CurvePoint { seconds, step: trainer.step(), loss: f64::NAN, psnr: p });
    }
    let start_seconds = seconds;
    while !job.budget.done(trainer.step(), seconds) {
        trainer.set_progress(job.budget.progress(trainer.step(), seconds))?;
        let t0 = Instant::now();
        let stats = trainer.train_step()?;
        seconds += t0.elapsed().as_secs_f64();
        rays += u64::from(stats.rays);
        samples += u64::from(stats.samples);
        last = Some(stats);
        let step = trainer.step();
        let due = seconds - last_curve.0 >= every_seconds || step - last_curve.1 >= every_steps || job.budget.done(step, seconds);
        if due && step - last_curve.1 >= 1 {
            // Not timed: the curve's seconds are training seconds only.
            let p = curve_psnr(&trainer.field, &test_views, curve_rays, eval_bg)?;
            info.curve.push(CurvePoint { seconds, step, loss: f64::from(stats.loss), psnr: p });
            psnr_now = Some(p);
            last_curve = (seconds, step);
        }
        if let Some(every) = job.checkpoint_every {
            if step % every.max(1) == 0 {
                info.train_seconds = seconds;
                trainer.save(&job.out, info.clone())?;
            }
        }
        let run = (seconds - start_seconds).max(1e-9);
        progress(&Progress {
            stats,
            seconds,
            psnr: psnr_now,
            rays_per_second: rays as f64 / run,
            fraction: job.budget.progress(step, seconds).min(1.0),
        });
    }
    info.train_seconds = seconds;
    trainer.save(&job.out, info.clone())?;
    let run = (seconds - start_seconds).max(1e-9);
    let occupied = match &trainer.field.grid {
        Some(g) => Some(g.occupied_fraction(device.as_ref())?),
        None => None,
    };
    let eval = evaluate(&trainer.field, &test, job.eval_views, eval_bg, &job.out)?;
    let metrics = Metrics {
        backend: info.backend.clone(),
        device: info.device.clone(),
        data: info.data.clone(),
        split: job.eval_split.name().into(),
        background: job.eval_background.name().into(),
        steps: trainer.step(),
        train_seconds: seconds,
        psnr: eval.psnr,
        ssim: eval.ssim,
        eval_views: eval.per_view.len(),
        width: test.width,
        height: test.height,
        samples_per_ray: samples as f64 / rays.max(1) as f64,
        rays_per_second: rays as f64 / run,
        samples_per_second: samples as f64 / run,
        eval_samples_per_ray: eval.samples_per_ray,
        eval_seconds: eval.seconds,
        occupancy: trainer.settings.occupancy.is_some(),
        occupied_fraction: occupied,
        early_stop: trainer.settings.early_stop,
        batch_samples: trainer.settings.batch_samples,
        final_loss: last.map_or(f32::NAN, |s| s.loss),
        crossings: CURVE_MARKS_DB.iter().map(|&db| (db, eval::crossing_seconds(&info.curve, db))).collect(),
        curve: info.curve.clone(),
        per_view_psnr: eval.per_view,
        peak_memory_bytes: peak_memory_bytes(),
    };
    report::write(&job.out, &metrics)?;
    Ok(metrics)
}

/// What evaluating a split gave.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub psnr: f64,
    pub ssim: f64,
    pub per_view: Vec<f64>,
    pub samples_per_ray: f64,
    pub seconds: f64,
}

/// Render `views` of `split` (all, or the first `limit`), write
/// `OUT/test/NNN.png` (prediction | ground truth), `NNN_depth.png` and
/// `NNN_opacity.png`; PSNR is over all pixels of all views (mean squared
/// error pooled, as nerfstudio), SSIM the mean over views.
pub fn evaluate(field: &Field, split: &Dataset, limit: Option<usize>, background: [f32; 3], out: &Path) -> Result<Evaluation> {
    evaluate_with(field, split, limit, background, out, true)
}

/// [`evaluate`], choosing whether rays stop at T < 1e-4 (`early_stop`;
/// off for the uniform-marching ablation).
pub fn evaluate_with(
    field: &Field,
    split: &Dataset,
    limit: Option<usize>,
    background: [f32; 3],
    out: &Path,
    early_stop: bool,
) -> Result<Evaluation> {
    let t0 = Instant::now();
    let views = Views::upload(field.device.as_ref(), split)?;
    let n = limit.unwrap_or(split.images.len()).min(split.images.len());
    if n == 0 {
        return Err(RunError::Invalid("the evaluation split has no images".into()));
    }
    let dir = out.join("test");
    std::fs::create_dir_all(&dir).map_err(|e| RunError::File { path: dir.clone(), msg: e.to_string() })?;
    let (w, h) = (split.width, split.height);
    let (mut se, mut count, mut ssim_sum, mut rays, mut samples) = (0f64, 0usize, 0f64, 0u64, 0u64);
    let mut per_view = Vec::with_capacity(n);
    for i in 0..n {
        let r = field.render_image(&views, i as u32, background, early_stop)?;
        let mse = eval::mse(&r.rgb, &r.target)?;
        se += mse * r.rgb.len() as f64;
        count += r.rgb.len();
        per_view.push(eval::psnr_from_mse(mse));
        ssim_sum += eval::ssim(&r.rgb, &r.target, w as usize, h as usize)?;
        rays += r.rays() as u64;
        samples += r.samples;
        let (strip, sw) = eval::side_by_side(&r.rgb, &r.target, w, h)?;
        eval::save_png(&dir.join(format!("{i:03}.png")), sw, h, &strip)?;
        let (near, far) = depth_range(&r.depth, &r.opacity);
        eval::save_png(&dir.join(format!("{i:03}_depth.png")), w, h, &eval::depth_image(&r.depth, &r.opacity, near, far)?)?;
        eval::save_png(&dir.join(format!("{i:03}_opacity.png")), w, h, &eval::opacity_image(&r.opacity))?;
    }
    Ok(Evaluation {
        psnr: eval::psnr_from_mse(se / count.max(1) as f64),
        ssim: ssim_sum / n as f64,
        per_view,
        samples_per_ray: samples as f64 / rays.max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The depth range of the opaque pixels (for the colormap).
fn depth_range(depth: &[f32], opacity: &[f32]) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for (&d, &a) in depth.iter().zip(opacity) {
        // Depth is accumulated weighted by opacity: d / a is the surface's.
        if a > 0.5 && d.is_finite() {
            let d = d / a;
            lo = lo.min(d);
            hi = hi.max(d);
        }
    }
    if lo < hi {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// Load a saved run for `eval` / `render`.
pub fn load_field(device: Arc<dyn Device>, out: &Path) -> Result<(Field, RunMeta)> {
    let ckpt = Checkpoint::load(out)?;
    Field::from_checkpoint(device, &ckpt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_transforms_is_one_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let e = load_split(dir.path(), Split::Train, 1).unwrap_err().to_string();
        assert!(e.contains("transforms_train.json") && e.contains("transforms.json") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn budgets_measure_progress_in_their_unit() {
        assert_eq!(Budget::Steps(10).progress(5, 1e9), 0.5);
        assert!(Budget::Seconds(2.0).done(0, 2.0));
        assert!(!Budget::Seconds(2.0).done(1000, 1.0));
    }
}
