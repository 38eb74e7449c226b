//! `yamata bench`: every available backend on the same work, speed beside
//! error, in one report measured in one run on one machine.
//!
//! Sections, in the order they run:
//! 1. [`limits`]: the machine's sgemm GFLOP/s and copy / update GB/s;
//! 2. [`kernels`]: each workload of `yamata_conformance::workloads` on each
//!    backend: throughput, fraction of the binding limit, error against
//!    the f64 oracle on the same inputs with its bound;
//! 3. [`end_to_end`]: the same scene trained on every backend;
//! 4. [`tradeoffs`]: settings that trade run time for error, on the
//!    fastest backend, in training and in rendering;
//! 5. skipping: the occupancy grid and early termination against uniform
//!    marching (rows of section 4);
//! 6. [`step_profile`]: one training step kernel by kernel on every
//!    backend, with its launches, host reads and fixed cost.
//!
//! [`report`] writes `report.json`, `report.md` and the SVG plots.

pub mod end_to_end;
pub mod kernels;
pub mod limits;
pub mod plot;
pub mod report;
pub mod runs;
pub mod step_profile;
pub mod timing;
pub mod tradeoffs;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use yamata::Device;
use yamata_conformance::workloads::Size;

pub use report::Report;

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Run(#[from] yamata_nerf::run::RunError),
    #[error(transparent)]
    Device(#[from] yamata::Error),
    #[error(transparent)]
    Metrics(#[from] yamata_nerf::eval::MetricsError),
    #[error("{path}: {msg}")]
    File { path: PathBuf, msg: String },
}

/// What the user asked for.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Training seconds per backend end to end (the sweep's runs get a fifth).
    pub seconds: f64,
    /// Small sizes everywhere: the whole report in about 3 minutes.
    pub quick: bool,
    /// `None`: the built-in scene, rendered into `out/scene`.
    pub data: Option<PathBuf>,
    pub out: PathBuf,
    /// How the command was invoked, for the report.
    pub command: String,
}

/// The sizes of every section, from the options.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Plan {
    pub quick: bool,
    pub kernel_size: String,
    pub train_seconds: f64,
    pub sweep_seconds: f64,
    pub eval_views: usize,
    pub curve_points: u32,
    pub curve_rays: u32,
    pub render_repeats: usize,
    /// The built-in scene's image side and training views (unused with `--data`).
    pub scene_size: u32,
    pub scene_views: usize,
}

impl Plan {
    pub fn new(o: &BenchOptions) -> Self {
        if o.quick {
            Self {
                quick: true,
                kernel_size: "quick".into(),
                train_seconds: o.seconds,
                sweep_seconds: (o.seconds / 2.0).max(1.0),
                eval_views: 1,
                curve_points: 3,
                // Every pixel of the one 24x24 evaluated view.
                curve_rays: 1024,
                render_repeats: 1,
                scene_size: 24,
                scene_views: 8,
            }
        } else {
            Self {
                quick: false,
                kernel_size: "full".into(),
                train_seconds: o.seconds,
                sweep_seconds: (o.seconds / 5.0).max(10.0),
                // Evaluation is most of a lavapipe run's wall time: a
                // 200x200 test view of a field trained 120 s took over 7
                // minutes there (5.6M samples at ~12k samples/s). The
                // built-in scene at 100x100, two views, 12 curve points.
                // A point renders both views whole (20000 pixels), so the
                // curve ends on the final PSNR (1024 jittered pixels of the
                // whole split ended 4.3 dB under it on opencl:
                // crates/nerf/src/run/curve.rs). Larger --data views get
                // 32768 random pixel centers.
                eval_views: 2,
                curve_points: 12,
                curve_rays: 32768,
                render_repeats: 1,
                scene_size: 100,
                scene_views: 40,
            }
        }
    }

    pub fn size(&self) -> Size {
        if self.quick {
            Size::Quick
        } else {
            Size::Full
        }
    }
}

/// Progress: a stage name and the fraction of the whole run, to a callback
/// (the CLI's bar, or log lines off a terminal).
pub struct Progress<'a> {
    report: &'a mut dyn FnMut(&str, f64),
    /// (start, width) of the current section within [0, 1].
    section: (f64, f64),
}

impl<'a> Progress<'a> {
    pub fn new(report: &'a mut dyn FnMut(&str, f64)) -> Self {
        Self { report, section: (0.0, 1.0) }
    }
    fn section(&mut self, start: f64, width: f64) {
        self.section = (start, width);
    }
    /// `fraction` of the current section is done; now doing `what`.
    pub fn stage(&mut self, what: &str, fraction: f64) {
        let (start, width) = self.section;
        (self.report)(what, (start + width * fraction.clamp(0.0, 1.0)).min(1.0));
    }
}

/// The built-in scene at the bench's size (`quick`: the small one) into `dir`.
pub fn write_scene(dir: &std::path::Path, quick: bool) -> Result<(), BenchError> {
    let plan = Plan::new(&BenchOptions { seconds: 1.0, quick, data: None, out: dir.to_path_buf(), command: String::new() });
    let opts = yamata_nerf::scene::SceneOptions {
        width: plan.scene_size,
        height: plan.scene_size,
        n_train: plan.scene_views,
        ..Default::default()
    };
    yamata_nerf::scene::write_nerf_synthetic(dir, opts).map_err(|e| BenchError::File { path: dir.to_path_buf(), msg: e.to_string() })
}

/// Run every section on `devices` and write the report into `options.out`.
pub fn run(devices: &[Arc<dyn Device>], unavailable: Vec<report::Unavailable>, options: &BenchOptions, progress: &mut dyn FnMut(&str, f64)) -> Result<Report, BenchError> {
    let started = Instant::now();
    let plan = Plan::new(options);
    let mut progress = Progress::new(progress);
    std::fs::create_dir_all(&options.out).map_err(|e| BenchError::File { path: options.out.clone(), msg: e.to_string() })?;

    progress.section(0.0, 0.02);
    progress.stage("machine limits: sgemm and copy bandwidth", 0.0);
    let limits = limits::Limits::measure(plan.quick);

    progress.section(0.02, 0.28);
    let kernel_rows = kernels::run(devices, plan.size(), &limits, &mut progress);

    let data = match &options.data {
        Some(d) => d.clone(),
        None => {
            progress.section(0.30, 0.0);
            progress.stage("rendering the built-in scene", 0.0);
            let dir = options.out.join("scene");
            write_scene(&dir, plan.quick)?;
            dir
        }
    };

    progress.section(0.30, 0.36);
    let e2e = end_to_end::run(devices, &plan, &data, &options.out, &mut progress);

    progress.section(0.66, 0.04);
    let step_plan = if plan.quick { step_profile::StepPlan::QUICK } else { step_profile::StepPlan::FULL };
    let step_profiles = step_profile::run(devices, &data, step_plan, &mut progress);

    // The sweep runs on the backend that trained fastest (samples/s).
    let fastest = e2e
        .iter()
        .filter_map(|r| r.run.as_ref().map(|t| (r, t.samples_per_second)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(r, _)| r)
        .and_then(|r| devices.iter().find(|d| d.info().backend.to_string() == r.backend && d.info().name == r.device).cloned());
    progress.section(0.70, 0.30);
    let (training, rendering) = match &fastest {
        Some(device) => tradeoffs::run(device, &plan, &data, &options.out, &mut progress),
        None => (Vec::new(), Vec::new()),
    };

    let report = Report::new(report::Parts {
        options,
        plan,
        limits,
        devices,
        unavailable,
        kernels: kernel_rows,
        data: data.display().to_string(),
        end_to_end: e2e,
        step_profiles,
        tradeoff_backend: fastest.map(|d| d.info().backend.to_string()),
        training,
        rendering,
        seconds: started.elapsed().as_secs_f64(),
    });
    progress.section(1.0, 0.0);
    progress.stage("writing the report", 1.0);
    report.write(&options.out)?;
    Ok(report)
}
