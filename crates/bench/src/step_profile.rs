//! A training step, kernel by kernel (issue 10, items 3 and 5): the
//! trainer runs on a [`Profiler`] over the device, warms up with the
//! device's defaults until the occupancy grid culls and the ray count has
//! adapted, then a fixed number of steps is measured:
//! - per kernel entry: launches and device milliseconds per step, and its
//!   share of the step's device time;
//! - per step: host wall time, the device time of all its commands, and the
//!   rest (what the host, the driver and the waits add: the fixed cost per
//!   step), submissions, launches and host reads.
//!
//! `yamata profile` prints one of these; `yamata bench` has a section of
//! them, one per backend.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use yamata::profile::{Profile, Profiler};
use yamata::Device;
use yamata_nerf::dataset::Split;
use yamata_nerf::run;
use yamata_nerf::train::Trainer;

use crate::{runs, BenchError, Progress};

/// How long to warm up and how many steps to measure.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct StepPlan {
    /// Warm-up ends after this many seconds or `max_warmup_steps`, the first.
    pub warmup_seconds: f64,
    pub max_warmup_steps: u64,
    pub steps: u64,
}

impl StepPlan {
    pub const FULL: Self = Self { warmup_seconds: 20.0, max_warmup_steps: 400, steps: 32 };
    pub const QUICK: Self = Self { warmup_seconds: 2.0, max_warmup_steps: 40, steps: 4 };
}

/// One kernel entry's share of a step.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct KernelShare {
    /// `family::entry`, `fill` or `copy`.
    pub name: String,
    pub launches_per_step: f64,
    /// `None`: the device has no timestamps.
    pub device_ms_per_step: Option<f64>,
}

/// One backend's measured steps.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepProfile {
    pub backend: String,
    pub device: String,
    pub warmup_steps: u64,
    pub steps: u64,
    pub rays_per_step: f64,
    pub samples_per_step: f64,
    /// Host wall time per step, from the first measured step's call to the
    /// last one's return.
    pub wall_ms_per_step: f64,
    /// Wall time inside submissions, reads and writes (the rest of
    /// `wall_ms_per_step` is the host's own recording and bookkeeping).
    pub device_calls_ms_per_step: f64,
    /// Device time of every command; `None` without timestamps.
    pub device_ms_per_step: Option<f64>,
    pub submissions_per_step: f64,
    pub launches_per_step: f64,
    pub reads_per_step: f64,
    pub kernels: Vec<KernelShare>,
}

impl StepProfile {
    pub fn samples_per_second(&self) -> f64 {
        self.samples_per_step / (self.wall_ms_per_step / 1e3)
    }
    /// Wall time not spent on the device's commands: host, driver, waits.
    pub fn overhead_ms_per_step(&self) -> Option<f64> {
        self.device_ms_per_step.map(|d| (self.wall_ms_per_step - d).max(0.0))
    }
}

/// One backend's row of the bench's section: the profile, or why not.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepProfileRow {
    pub backend: String,
    pub device: String,
    pub profile: Option<StepProfile>,
    pub error: Option<String>,
}

/// [`profile`] on every device, a row each.
pub fn run(devices: &[Arc<dyn Device>], data: &Path, plan: StepPlan, progress: &mut Progress) -> Vec<StepProfileRow> {
    let mut rows = Vec::new();
    for (i, device) in devices.iter().enumerate() {
        let info = device.info();
        progress.stage(&format!("a training step kernel by kernel on {}", info.backend), i as f64 / devices.len().max(1) as f64);
        let (profile, error) = match profile(device, data, plan) {
            Ok(p) => (Some(p), None),
            Err(e) => (None, Some(e.to_string())),
        };
        rows.push(StepProfileRow { backend: info.backend.to_string(), device: info.name.clone(), profile, error });
    }
    rows
}

/// Train on `data`'s training split with `device`'s defaults and profile.
pub fn profile(device: &Arc<dyn Device>, data: &Path, plan: StepPlan) -> Result<StepProfile, BenchError> {
    let info = device.info();
    let profiler = Arc::new(Profiler::new(device.clone()));
    let train = run::load_split(data, Split::Train, 1)?;
    let (settings, network) = runs::defaults(device.as_ref());
    let mut trainer = Trainer::new(profiler.clone(), &train, network, settings)?;
    let start = Instant::now();
    let mut warmup_steps = 0;
    while warmup_steps < plan.max_warmup_steps && start.elapsed().as_secs_f64() < plan.warmup_seconds {
        trainer.train_step()?;
        warmup_steps += 1;
    }
    profiler.take();
    let (mut rays, mut samples) = (0u64, 0u64);
    let start = Instant::now();
    for _ in 0..plan.steps {
        let s = trainer.train_step()?;
        rays += u64::from(s.rays);
        samples += u64::from(s.samples);
    }
    let wall = start.elapsed().as_secs_f64();
    Ok(summarise(info.backend.to_string(), info.name.clone(), warmup_steps, plan.steps, rays, samples, wall, &profiler.take()))
}

/// Per-step figures from the totals of `steps` steps.
fn summarise(
    backend: String,
    device: String,
    warmup_steps: u64,
    steps: u64,
    rays: u64,
    samples: u64,
    wall_s: f64,
    p: &Profile,
) -> StepProfile {
    let per = |x: u64| x as f64 / steps.max(1) as f64;
    let ms = |ns: u64| per(ns) / 1e6;
    let mut kernels: Vec<KernelShare> = p
        .commands
        .iter()
        .map(|(name, c)| KernelShare { name: name.clone(), launches_per_step: per(c.launches), device_ms_per_step: c.device_ns.map(ms) })
        .collect();
    // Most time first; untimed entries by launches.
    kernels.sort_by(|a, b| {
        b.device_ms_per_step.unwrap_or(0.0).total_cmp(&a.device_ms_per_step.unwrap_or(0.0)).then(b.launches_per_step.total_cmp(&a.launches_per_step))
    });
    StepProfile {
        backend,
        device,
        warmup_steps,
        steps,
        rays_per_step: per(rays),
        samples_per_step: per(samples),
        wall_ms_per_step: wall_s * 1e3 / steps.max(1) as f64,
        device_calls_ms_per_step: ms(p.wall_ns()),
        device_ms_per_step: p.device_ns().map(ms),
        submissions_per_step: per(p.submissions),
        launches_per_step: per(p.launches()),
        reads_per_step: per(p.reads),
        kernels,
    }
}

fn opt_ms(x: Option<f64>) -> String {
    x.map_or("-".to_string(), |v| format!("{v:.2}"))
}

/// The summary table (one row per backend) and, per backend, its kernels.
pub fn markdown(profiles: &[StepProfile]) -> String {
    let mut s = String::new();
    s.push_str("| backend | samples/step | rays/step | wall ms/step | device ms/step | host + driver ms/step | samples/s | submissions | launches | host reads |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for p in profiles {
        s.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:.2} | {} | {} | {:.3e} | {:.1} | {:.1} | {:.1} |\n",
            p.backend,
            p.samples_per_step,
            p.rays_per_step,
            p.wall_ms_per_step,
            opt_ms(p.device_ms_per_step),
            opt_ms(p.overhead_ms_per_step()),
            p.samples_per_second(),
            p.submissions_per_step,
            p.launches_per_step,
            p.reads_per_step,
        ));
    }
    for p in profiles {
        s.push_str(&format!(
            "\n**{}** ({}; {} steps measured after {} of warm-up), per step:\n\n",
            p.backend, p.device, p.steps, p.warmup_steps
        ));
        s.push_str("| kernel | launches | device ms | share of device time |\n|---|---|---|---|\n");
        let total = p.device_ms_per_step.unwrap_or(0.0);
        for k in &p.kernels {
            let share = match k.device_ms_per_step {
                Some(ms) if total > 0.0 => format!("{:.1}%", 100.0 * ms / total),
                _ => "-".to_string(),
            };
            s.push_str(&format!("| {} | {:.2} | {} | {} |\n", k.name, k.launches_per_step, opt_ms(k.device_ms_per_step), share));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use yamata::profile::CommandTotals;

    #[test]
    fn per_step_figures_divide_the_totals_and_sort_by_time() {
        let mut p = Profile { submissions: 6, reads: 4, submit_wall_ns: 9_000_000, read_wall_ns: 1_000_000, ..Default::default() };
        p.commands.insert("mlp::forward".into(), CommandTotals { launches: 2, device_ns: Some(2_000_000) });
        p.commands.insert("adam::step".into(), CommandTotals { launches: 4, device_ns: Some(6_000_000) });
        let s = summarise("x".into(), "d".into(), 10, 2, 200, 4000, 0.02, &p);
        assert_eq!(s.kernels[0].name, "adam::step");
        assert_eq!(s.kernels[0].launches_per_step, 2.0);
        assert_eq!(s.kernels[0].device_ms_per_step, Some(3.0));
        assert_eq!(s.device_ms_per_step, Some(4.0));
        assert_eq!(s.wall_ms_per_step, 10.0);
        assert_eq!(s.overhead_ms_per_step(), Some(6.0));
        assert_eq!(s.device_calls_ms_per_step, 5.0);
        assert_eq!((s.submissions_per_step, s.reads_per_step, s.launches_per_step), (3.0, 2.0, 3.0));
        assert_eq!(s.samples_per_second(), 2000.0 / 0.01);
        let md = markdown(&[s]);
        assert!(md.contains("| adam::step | 2.00 | 3.00 | 75.0% |"), "{md}");
    }
}
