//! A whole run, as `yamata train` / `eval` / `demo` do it: load the data,
//! train within a budget while recording the PSNR-vs-seconds curve, save
//! checkpoints, evaluate a split and write `metrics.json` and the renders.
//! The CLI adds the progress bar; tests call this directly.
//!
//! [`cameras`]: orbits, scaled cameras and rendering a camera path;
//! `curve`: the test pixels a curve point renders;
//! [`report`]: `metrics.json`, peak memory and the curve's plot.

pub mod cameras;
pub mod curve;
pub mod report;
pub mod video;

pub use cameras::{orbit_cameras, render_path, scaled_camera};
pub use report::{peak_memory_bytes, reset_peak_memory, Metrics, CURVE_MARKS_DB};

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use yamata_compute::Device;

use crate::checkpoint::{self, Checkpoint};
use crate::dataset::{self, Background, Dataset, LoadOptions, Split};
use crate::eval::{self, CurvePoint};
use crate::march::Views;
use crate::model::network::NetworkConfig;
use crate::train::state::{RunInfo, RunMeta};
use crate::field::Field;
use crate::train::{StepStats, TrainSettings, Trainer};

pub use crate::error::{Result, RunError};

/// How an instant-ngp `transforms.json` (one file) is split by default:
/// every 8th frame is held out for val/test (the LLFF / mip-NeRF convention).
pub const DEFAULT_NGP_SPLIT: dataset::NgpSplit = dataset::NgpSplit::EveryNth(8);

/// NeRF-synthetic (`transforms_{train,val,test}.json`), instant-ngp
/// (`transforms.json`, split by [`DEFAULT_NGP_SPLIT`]) or a COLMAP model
/// (`sparse/0`, every 8th image held out: [`dataset::colmap`]).
pub fn load_split(data: &Path, split: Split, downscale: u32) -> Result<Dataset> {
    load_split_with(data, split, downscale, DEFAULT_NGP_SPLIT)
}

/// [`load_split`] with the instant-ngp hold-out chosen (ignored for
/// NeRF-synthetic data, which comes split).
pub fn load_split_with(data: &Path, split: Split, downscale: u32, ngp_split: dataset::NgpSplit) -> Result<Dataset> {
    load_split_opts(data, split, LoadOptions { downscale, ..LoadOptions::default() }, ngp_split)
}

/// [`load_split_with`] with every loader option.
pub fn load_split_opts(data: &Path, split: Split, opts: LoadOptions, ngp_split: dataset::NgpSplit) -> Result<Dataset> {
    if data.join("transforms_train.json").is_file() {
        return Ok(dataset::load_blender(data, split, opts)?);
    }
    let ngp = if data.is_file() { data.to_path_buf() } else { data.join("transforms.json") };
    if ngp.is_file() {
        return Ok(dataset::load_ngp(&ngp, split, ngp_split, opts)?);
    }
    if dataset::colmap::find_model(data).is_some() {
        return Ok(dataset::load_colmap(data, split, opts)?);
    }
    Err(RunError::File {
        path: data.to_path_buf(),
        msg: "no transforms_train.json (NeRF-synthetic), transforms.json (instant-ngp) or COLMAP model (sparse/0/cameras.bin|txt) here".into(),
    })
}

/// The similarity the loader applied to the data's world coordinates, for
/// exports to undo: COLMAP models and nerfstudio `transforms.json` files
/// are centred, levelled and scaled ([`dataset::colmap::Normalisation`];
/// a nerfstudio file's from its own world, where its poses and
/// `sparse_pc.ply` are: [`dataset::nerfstudio`]); NeRF-synthetic and
/// instant-ngp poses are used as written (`None`).
pub fn source_frame(data: &Path) -> Result<Option<dataset::colmap::Normalisation>> {
    Ok(normalisation(data)?.map(|(n, _)| n))
}

/// For nerfstudio data (a nerfstudio `transforms.json`,
/// [`dataset::nerfstudio`]): the normalisation from the file's world to
/// the trainer's, which a camera path in that world (a nerfstudio
/// `camera_path.json` after its `dataparser_transforms.json`) goes
/// through too. `None` for other data, whose camera paths are taken to be
/// in the trainer's world.
pub fn nerfstudio_frame(data: &Path) -> Result<Option<dataset::colmap::Normalisation>> {
    let ngp = if data.is_file() { data.to_path_buf() } else { data.join("transforms.json") };
    if data.join("transforms_train.json").is_file() || !ngp.is_file() {
        return Ok(None);
    }
    Ok(dataset::nerfstudio::normalisation(&ngp)?.map(|f| f.normalisation))
}

/// [`source_frame`] and the line saying what it is (`yamata train`
/// prints it).
pub fn normalisation(data: &Path) -> Result<Option<(dataset::colmap::Normalisation, String)>> {
    if data.join("transforms_train.json").is_file() {
        return Ok(None);
    }
    let ngp = if data.is_file() { data.to_path_buf() } else { data.join("transforms.json") };
    if ngp.is_file() {
        return Ok(dataset::nerfstudio::normalisation(&ngp)?.map(|f| (f.normalisation, f.describe())));
    }
    if dataset::colmap::find_model(data).is_none() {
        return Ok(None);
    }
    let n = dataset::colmap::normalisation(data)?;
    let line = format!("COLMAP normalisation (colmap2nerf's): {}; {}", n.describe(), dataset::colmap::SplitRule::of(data).describe());
    Ok(Some((n, line)))
}

/// When training stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Budget {
    Steps(u64),
    /// Wall-clock training seconds (curve evaluations excluded).
    Seconds(f64),
}

/// The most test rays a curve point may trace (a 4096 x 4096 view).
pub const MAX_CURVE_RAYS: u32 = 1 << 24;

impl Budget {
    /// A budget that ends, and not before the first step.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Budget::Steps(0) => Err(RunError::Settings("--steps 0: a run needs at least one step".into())),
            Budget::Seconds(s) if !(s.is_finite() && s > 0.0) => {
                Err(RunError::Settings(format!("--max-seconds {s}: expected a positive, finite number of seconds")))
            }
            _ => Ok(()),
        }
    }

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
    /// Read image paths that leave the dataset folder.
    pub allow_outside_paths: bool,
    /// The instant-ngp hold-out (NeRF-synthetic data comes split).
    pub ngp_split: dataset::NgpSplit,
    pub eval_split: Split,
    pub eval_background: Background,
    /// Test images evaluated at the end (`None`: all).
    pub eval_views: Option<usize>,
    /// Steps between checkpoints (`None`: by time only).
    pub checkpoint_every: Option<u64>,
    /// Wall-clock seconds between checkpoints (`None`: by steps only).
    /// A run is always saved before its first step and at its end.
    pub checkpoint_seconds: Option<f64>,
    /// Set from outside (the CLI's SIGINT / SIGTERM handler): finish the
    /// step, save, and stop with [`RunError::Interrupted`].
    pub stop: Option<Arc<AtomicBool>>,
    /// Curve points in the budget (about; at least every 10 steps apart).
    pub curve_points: u32,
    /// Test rays per curve point, from the views the run evaluates: every
    /// pixel of them when they have no more, else this many random pixel
    /// centers (see `curve`).
    pub curve_rays: u32,
    pub resume: bool,
    pub backend: String,
    pub device: String,
}

impl TrainJob {
    /// A job on `device` with the plain choices a library caller or a test
    /// wants (change any with struct-update syntax): full resolution, the
    /// default instant-ngp hold-out, the test split evaluated whole on
    /// white, checkpoints only before the first step and at the end, the
    /// CLI's curve (30 points of 16384 rays), not resuming.
    pub fn new(
        data: &Path,
        out: &Path,
        budget: Budget,
        settings: TrainSettings,
        network: Option<NetworkConfig>,
        device: &yamata_compute::DeviceInfo,
    ) -> Self {
        Self {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            budget,
            settings,
            network,
            downscale: 1,
            allow_outside_paths: false,
            ngp_split: DEFAULT_NGP_SPLIT,
            eval_split: Split::Test,
            eval_background: Background::White,
            eval_views: None,
            checkpoint_every: None,
            checkpoint_seconds: None,
            stop: None,
            curve_points: 30,
            curve_rays: 16384,
            resume: false,
            backend: device.backend.to_string(),
            device: device.name.clone(),
        }
    }

    /// Everything that can be checked before the data is read: the
    /// budget, the evaluation and curve sizes and the checkpoint cadence.
    pub fn validate(&self) -> Result<()> {
        self.budget.validate()?;
        self.settings.validate()?;
        let bad = |m: String| Err(RunError::Settings(m));
        if self.eval_views == Some(0) {
            return bad("--eval-views 0: evaluate at least one view (or leave it out for all)".into());
        }
        if self.curve_points == 0 {
            return bad("--curve-points 0: the curve needs at least one point".into());
        }
        if self.curve_rays == 0 || self.curve_rays > MAX_CURVE_RAYS {
            return bad(format!("--curve-rays {}: expected 1 to {MAX_CURVE_RAYS}", self.curve_rays));
        }
        if self.checkpoint_every == Some(0) {
            return bad("--checkpoint-every 0: expected at least 1 step".into());
        }
        if let Some(s) = self.checkpoint_seconds {
            if !(s.is_finite() && s > 0.0) {
                return bad(format!("--checkpoint-seconds {s}: expected a positive number of seconds"));
            }
        }
        if self.downscale == 0 {
            return bad("--downscale 0: expected a factor of at least 1".into());
        }
        Ok(())
    }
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
    /// After training: test views evaluated so far and in all (the other
    /// fields keep the last step's values).
    pub evaluated: Option<(usize, usize)>,
}

/// The most the PSNR curve's evaluations may cost, as a share of the
/// training seconds so far. Their time is not training time, but it is
/// wall time: on lavapipe a 120 s run of the bench scene spent 105 s on
/// its step-0 point alone (the untrained field marches ~140 samples a ray
/// through a grid that culls nothing yet), and a 120 s run once took over
/// 600 s of wall clock (issue 10). A scheduled point is left out when its
/// expected cost would take the curve's seconds over the share, and the
/// report says how many: the last point's cost scaled by the samples per
/// ray since, or before any point the last training step's seconds per
/// sample, halved (a point runs the forward alone), times the point's rays
/// and samples per ray. So there is no point before the first step, and
/// the first one comes once the training seconds can pay for it. The last
/// point is always taken; when the curve renders the evaluated views
/// whole it is the final evaluation's PSNR (the same pixels, rays and
/// pooled error) and costs nothing more.
pub const CURVE_MAX_SHARE: f64 = 0.25;

fn background_color(b: Background) -> Result<[f32; 3]> {
    b.color().ok_or_else(|| RunError::Invalid("evaluation needs a fixed background (white or black), not random".into()))
}

/// Train, then evaluate and write everything into `job.out`.
pub fn train(device: Arc<dyn Device>, job: &TrainJob, progress: &mut dyn FnMut(&Progress)) -> Result<Metrics> {
    job.validate()?;
    let opts = LoadOptions { downscale: job.downscale, allow_outside_paths: job.allow_outside_paths };
    let train = load_split_opts(&job.data, Split::Train, opts, job.ngp_split)?;
    let test = load_split_opts(&job.data, job.eval_split, opts, job.ngp_split)?;
    let eval_bg = background_color(job.eval_background)?;
    std::fs::create_dir_all(&job.out).map_err(|e| RunError::File { path: job.out.clone(), msg: e.to_string() })?;
    check_outputs(&job.out)?;

    let (mut trainer, mut info) = if job.resume {
        let (ckpt, weights, _) = Checkpoint::load_generation(&job.out)?;
        // What a killed save left beside the checkpoint goes now.
        checkpoint::clean(&job.out, &weights);
        let (t, meta) = Trainer::resume(device.clone(), &train, &ckpt)?;
        let here = train.fingerprint();
        if let Some(saved) = meta.run.dataset_fingerprint.as_deref().filter(|saved| *saved != here) {
            return Err(RunError::File {
                path: checkpoint::json_path(&job.out),
                msg: format!(
                    "field `meta.run.dataset_fingerprint`: the run trained on other data ({saved}; {} gives {here}); resume with the run's own --data ({}) or train a new run",
                    job.data.display(),
                    meta.run.data
                ),
            });
        }
        (t, meta.run)
    } else {
        let config = job.network.clone().unwrap_or_else(|| NetworkConfig::instant_ngp(f64::from(train.aabb_scale)));
        let t = Trainer::new(device.clone(), &train, config, job.settings.clone())?;
        // Absolute, so `eval` and `render` find the data from any folder.
        let data = std::fs::canonicalize(&job.data).unwrap_or_else(|_| job.data.clone());
        let info = RunInfo {
            data: data.display().to_string(),
            backend: job.backend.clone(),
            device: job.device.clone(),
            train_seconds: 0.0,
            curve: Vec::new(),
            rollbacks: 0,
            dataset_fingerprint: Some(train.fingerprint()),
            curve_pixels: None,
        };
        // A fresh run: nothing of an earlier run in this folder may be
        // resumed or fallen back to.
        checkpoint::remove(&job.out)?;
        (t, info)
    };
    let curve_pixels = curve::CurvePixels::new(device.as_ref(), &test, job.eval_views, job.curve_rays)?;
    let measured = curve_pixels.describe();
    tracing::info!("PSNR curve: {measured}");
    if !info.curve.is_empty() && info.curve_pixels.as_deref() != Some(measured.as_str()) {
        let before = info.curve_pixels.as_deref().unwrap_or("random jittered pixels of the whole test split (before 2026-12-24)");
        tracing::warn!("the resumed run's curve so far was measured on {before}; its new points on {measured}");
    }
    info.curve_pixels = Some(measured);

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
    let (mut rays, mut samples) = (0u64, 0u64);
    let mut last: Option<StepStats> = None;
    let mut psnr_now = info.curve.last().map(|c| c.psnr);
    let (mut curve_seconds, mut curve_skipped) = (0.0f64, 0u32);
    // The last rendered point's cost and the training samples per ray then.
    let mut last_cost: Option<(f64, f64)> = None;
    // The last point, when the final evaluation is it: (seconds, step, loss).
    let mut point_from_evaluation: Option<(f64, u64, f64)> = None;
    // The state before the first step is a checkpoint too: it proves the
    // output folder writable before any work, and a divergence has a good
    // state to go back to.
    if !job.resume {
        info.train_seconds = seconds;
        trainer.save(&job.out, info.clone())?;
    }
    let mut last_curve = (seconds, trainer.step());
    let mut saved_at = Instant::now();
    let start_seconds = seconds;
    let mut last_progress: Option<Progress> = None;
    // The device work of the training steps alone (not the curve or saves).
    let mut step_traffic = yamata_compute::Traffic::default();
    let mut steps_run = 0u64;
    while !job.budget.done(trainer.step(), seconds) {
        trainer.set_progress(job.budget.progress(trainer.step(), seconds))?;
        let t0 = Instant::now();
        let before = device.traffic();
        let stepped = trainer.train_step();
        let step_seconds = t0.elapsed().as_secs_f64();
        seconds += step_seconds;
        step_traffic = step_traffic.plus(&device.traffic().since(&before));
        steps_run += 1;
        let stats = match stepped {
            Ok(stats) => stats,
            Err(e @ RunError::Diverged { .. }) => {
                (trainer, info) = roll_back(&device, &train, job, &trainer, info, &e)?;
                last_curve.1 = trainer.step();
                continue;
            }
            Err(e) => return Err(e),
        };
        rays += u64::from(stats.rays);
        samples += u64::from(stats.samples);
        last = Some(stats);
        let step = trainer.step();
        let due = seconds - last_curve.0 >= every_seconds || step - last_curve.1 >= every_steps || job.budget.done(step, seconds);
        let last_point = job.budget.done(step, seconds);
        let expected = match last_cost {
            Some((cost, per_ray)) => cost * stats.samples_per_ray() / per_ray.max(1e-9),
            None => 0.5 * step_seconds / f64::from(stats.samples.max(1)) * curve_pixels.rays() as f64 * stats.samples_per_ray(),
        };
        let over = curve_seconds + expected > CURVE_MAX_SHARE * (seconds - start_seconds);
        if due && step - last_curve.1 >= 1 && last_point && curve_pixels.is_final_measure() {
            point_from_evaluation = Some((seconds, step, f64::from(stats.loss)));
            last_curve = (seconds, step);
        } else if due && step - last_curve.1 >= 1 && over && !last_point {
            curve_skipped += 1;
            last_curve = (seconds, step);
        } else if due && step - last_curve.1 >= 1 {
            // Not in `seconds`: the curve's seconds are training seconds only.
            let t0 = Instant::now();
            let p = curve_pixels.psnr(&trainer.field, &test, eval_bg)?;
            let cost = t0.elapsed().as_secs_f64();
            curve_seconds += cost;
            last_cost = Some((cost, stats.samples_per_ray()));
            info.curve.push(CurvePoint { seconds, step, loss: f64::from(stats.loss), psnr: p });
            psnr_now = Some(p);
            last_curve = (seconds, step);
        }
        let stop = job.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed));
        let by_steps = job.checkpoint_every.is_some_and(|every| step % every.max(1) == 0);
        let by_time = job.checkpoint_seconds.is_some_and(|every| saved_at.elapsed().as_secs_f64() >= every);
        if stop || by_steps || by_time {
            info.train_seconds = seconds;
            match trainer.save(&job.out, info.clone()) {
                Ok(()) => {
                    saved_at = Instant::now();
                    tracing::info!(step, out = %job.out.display(), "checkpoint saved at step {step}");
                }
                Err(e @ RunError::NonFinite { .. }) => {
                    (trainer, info) = roll_back(&device, &train, job, &trainer, info, &e)?;
                    last_curve.1 = trainer.step();
                    continue;
                }
                Err(e) => return Err(e),
            }
        }
        if stop {
            return Err(RunError::Interrupted { step, data: job.data.clone(), out: job.out.clone() });
        }
        let run = (seconds - start_seconds).max(1e-9);
        let now = Progress {
            stats,
            seconds,
            psnr: psnr_now,
            rays_per_second: rays as f64 / run,
            fraction: job.budget.progress(step, seconds).min(1.0),
            evaluated: None,
        };
        progress(&now);
        last_progress = Some(now);
    }
    info.train_seconds = seconds;
    match trainer.save(&job.out, info.clone()) {
        // The last state went bad after the last check: evaluate (and keep)
        // the last good one.
        Err(e @ RunError::NonFinite { .. }) => (trainer, info) = roll_back(&device, &train, job, &trainer, info, &e)?,
        other => other?,
    }
    let run = (seconds - start_seconds).max(1e-9);
    let occupied = match &trainer.field.grid {
        Some(g) => Some(g.occupied_fraction(device.as_ref())?),
        None => None,
    };
    let mut on_view = |done: usize, total: usize| {
        if let Some(p) = last_progress {
            progress(&Progress { evaluated: Some((done, total)), ..p });
        }
    };
    // The curve's views leave the device before the evaluation uploads its own.
    drop(curve_pixels);
    let eval = evaluate_with(&trainer.field, &test, job.eval_views, eval_bg, &job.out, true, &mut on_view)?;
    // Not in the checkpoint saved above (a resumed run's curve goes on from
    // its last rendered point), but in the metrics. A rollback of the last
    // state (above) put the trainer at an earlier step: the point is then
    // that step's.
    if let Some((at, step, loss)) = point_from_evaluation {
        let (at, loss) = if step == trainer.step() { (at, loss) } else { (info.train_seconds, f64::NAN) };
        info.curve.push(CurvePoint { seconds: at, step: trainer.step(), loss, psnr: eval.psnr });
    }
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
        masked_views: eval.masked_views,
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
        rollbacks: info.rollbacks,
        step_traffic,
        steps_run,
        curve_seconds,
        curve_skipped,
    };
    report::write(&job.out, &metrics)?;
    Ok(metrics)
}

/// What a run writes into its folder, checked before the first step: a
/// folder where a file goes (or the reverse) would otherwise fail the run
/// only after all its steps.
fn check_outputs(out: &Path) -> Result<()> {
    for file in [checkpoint::JSON_FILE, "metrics.json", "psnr.svg"] {
        let p = out.join(file);
        if p.is_dir() {
            return Err(RunError::File { path: p, msg: "is a folder, but the run writes a file there".into() });
        }
    }
    let test = out.join("test");
    if test.exists() && !test.is_dir() {
        return Err(RunError::File { path: test, msg: "is a file, but the run writes its test renders into a folder there".into() });
    }
    Ok(())
}

/// Divergences a run survives before it stops with [`RunError::GaveUp`].
pub const MAX_ROLLBACKS: u32 = 3;
/// Each rollback multiplies the learning rate by this.
pub const ROLLBACK_LR_FACTOR: f64 = 0.1;

/// A step diverged (non-finite loss) or a state about to be saved held a
/// non-finite value (`cause`): go back to the last good checkpoint in
/// `job.out` with the learning rate lowered by [`ROLLBACK_LR_FACTOR`] and
/// continue, or, after [`MAX_ROLLBACKS`], stop with the checkpoint kept.
/// Training seconds spent since that checkpoint stay spent (a time budget
/// is wall time).
fn roll_back(device: &Arc<dyn Device>, train: &Dataset, job: &TrainJob, bad: &Trainer, info: RunInfo, cause: &RunError) -> Result<(Trainer, RunInfo)> {
    let ckpt = Checkpoint::load(&job.out)?;
    let (mut trainer, meta) = Trainer::resume(device.clone(), train, &ckpt)?;
    let rollbacks = info.rollbacks + 1;
    let scale = bad.lr_scale() * ROLLBACK_LR_FACTOR;
    let learning_rate = f64::from(trainer.settings.adam.learning_rate) * scale;
    if rollbacks > MAX_ROLLBACKS {
        return Err(RunError::GaveUp {
            rollbacks: rollbacks - 1,
            step: bad.step(),
            cause: cause.to_string(),
            learning_rate: f64::from(trainer.settings.adam.learning_rate) * bad.lr_scale(),
            good_step: trainer.step(),
            out: job.out.clone(),
        });
    }
    trainer.set_lr_scale(scale);
    tracing::warn!(
        "{cause}: rolled back to the checkpoint of step {}, learning rate x{ROLLBACK_LR_FACTOR} (now {learning_rate:e}; rollback {rollbacks} of at most {MAX_ROLLBACKS})",
        trainer.step()
    );
    // The curve and counters as saved, with the time and the rollback
    // since then kept.
    let info = RunInfo { rollbacks, train_seconds: info.train_seconds, ..meta.run };
    Ok((trainer, info))
}

/// What evaluating a split gave.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub psnr: f64,
    pub ssim: f64,
    pub per_view: Vec<f64>,
    pub samples_per_ray: f64,
    pub seconds: f64,
    /// Views scored through their masks (`mask_path`).
    pub masked_views: usize,
}

/// Render `views` of `split` (all, or the first `limit`), write
/// `OUT/test/NNN.png` (prediction | ground truth), `NNN_depth.png` and
/// `NNN_opacity.png`; PSNR is over all pixels of all views (mean squared
/// error pooled, as nerfstudio), SSIM the mean over views. A view with a
/// mask counts only its kept pixels in the PSNR (a view masked entirely
/// adds nothing to the pool and its own PSNR is NaN); its SSIM is still
/// over the whole image (a windowed SSIM over a mask would need each
/// window's kept pixels reweighted: not done).
pub fn evaluate(field: &Field, split: &Dataset, limit: Option<usize>, background: [f32; 3], out: &Path) -> Result<Evaluation> {
    evaluate_with(field, split, limit, background, out, true, &mut |_, _| {})
}

/// [`evaluate`], choosing whether rays stop at T < 1e-4 (`early_stop`;
/// off for the uniform-marching ablation), with `on_view(done, total)`
/// called before the first view and after each.
pub fn evaluate_with(
    field: &Field,
    split: &Dataset,
    limit: Option<usize>,
    background: [f32; 3],
    out: &Path,
    early_stop: bool,
    on_view: &mut dyn FnMut(usize, usize),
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
    let mut masked_views = 0;
    on_view(0, n);
    for i in 0..n {
        let r = field.render_image(&views, i as u32, background, early_stop)?;
        masked_views += usize::from(split.images[i].mask.is_some());
        let (view_se, view_count) = curve::view_squared_error(&split.images[i], &r)?;
        se += view_se;
        count += view_count;
        per_view.push(eval::psnr_from_mse(view_se / view_count as f64));
        ssim_sum += eval::ssim(&r.rgb, &r.target, w as usize, h as usize)?;
        rays += r.rays() as u64;
        samples += r.samples;
        let (strip, sw) = eval::side_by_side(&r.rgb, &r.target, w, h)?;
        eval::save_png(&dir.join(format!("{i:03}.png")), sw, h, &strip)?;
        let (near, far) = depth_range(&r.depth, &r.opacity);
        eval::save_png(&dir.join(format!("{i:03}_depth.png")), w, h, &eval::depth_image(&r.depth, &r.opacity, near, far)?)?;
        eval::save_png(&dir.join(format!("{i:03}_opacity.png")), w, h, &eval::opacity_image(&r.opacity))?;
        on_view(i + 1, n);
    }
    Ok(Evaluation {
        psnr: eval::psnr_from_mse(se / count.max(1) as f64),
        ssim: ssim_sum / n as f64,
        per_view,
        samples_per_ray: samples as f64 / rays.max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
        masked_views,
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
