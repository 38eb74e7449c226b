//! The report: `report.json` (every number, for tools and for the CI
//! check), `report.md` (the tables, for people and the README) and the SVG
//! plots beside them. [`Report::missing`] lists what a complete report
//! lacks: a section without a row for some backend, a kernel that did not
//! run or broke its error bound.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use yamata::Device;

use crate::end_to_end::EndToEndRow;
use crate::kernels::KernelRow;
use crate::limits::Limits;
use crate::step_profile::StepProfileRow;
use crate::tradeoffs::{self, RenderRow, TrainingRow};
use crate::{plot, BenchError, BenchOptions, Plan};

/// The report format's version (bump on a breaking change).
pub const FORMAT: u32 = 1;

pub const PSNR_PLOT: &str = "psnr_vs_seconds.svg";
pub const TRAINING_PLOT: &str = "tradeoff_training.svg";
pub const RENDERING_PLOT: &str = "tradeoff_rendering.svg";

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BackendRow {
    pub backend: String,
    pub device: String,
    pub device_type: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Unavailable {
    pub backend: String,
    pub reason: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    pub format: u32,
    /// UTC, `YYYY-MM-DD HH:MM`.
    pub date: String,
    pub command: String,
    pub host_cpu: String,
    pub plan: Plan,
    pub seconds: f64,
    pub limits: Limits,
    pub backends: Vec<BackendRow>,
    pub unavailable: Vec<Unavailable>,
    pub kernels: Vec<KernelRow>,
    pub data: String,
    pub end_to_end: Vec<EndToEndRow>,
    /// A training step kernel by kernel, per backend (absent before the
    /// section existed).
    #[serde(default)]
    pub step_profiles: Vec<StepProfileRow>,
    /// The backend the trade-off and skipping sections ran on.
    pub tradeoff_backend: Option<String>,
    pub training_tradeoffs: Vec<TrainingRow>,
    pub rendering_tradeoffs: Vec<RenderRow>,
}

/// What [`Report::new`] assembles.
pub struct Parts<'a> {
    pub options: &'a BenchOptions,
    pub plan: Plan,
    pub limits: Limits,
    pub devices: &'a [Arc<dyn Device>],
    pub unavailable: Vec<Unavailable>,
    pub kernels: Vec<KernelRow>,
    pub data: String,
    pub end_to_end: Vec<EndToEndRow>,
    pub step_profiles: Vec<StepProfileRow>,
    pub tradeoff_backend: Option<String>,
    pub training: Vec<TrainingRow>,
    pub rendering: Vec<RenderRow>,
    pub seconds: f64,
}

impl Report {
    pub fn new(p: Parts) -> Self {
        Self {
            format: FORMAT,
            date: utc_now(),
            command: p.options.command.clone(),
            host_cpu: host_cpu(),
            plan: p.plan,
            seconds: p.seconds,
            limits: p.limits,
            backends: p
                .devices
                .iter()
                .map(|d| {
                    let i = d.info();
                    BackendRow { backend: i.backend.to_string(), device: i.name.clone(), device_type: format!("{:?}", i.device_type) }
                })
                .collect(),
            unavailable: p.unavailable,
            kernels: p.kernels,
            data: p.data,
            end_to_end: p.end_to_end,
            step_profiles: p.step_profiles,
            tradeoff_backend: p.tradeoff_backend,
            training_tradeoffs: p.training,
            rendering_tradeoffs: p.rendering,
        }
    }

    /// Read a `report.json`; an error names the file and the field.
    pub fn read(path: &Path) -> Result<Self, BenchError> {
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::File { path: path.to_path_buf(), msg: e.to_string() })?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        serde_path_to_error::deserialize(de)
            .map_err(|e| BenchError::File { path: path.to_path_buf(), msg: format!("field `{}`: {}", e.path(), e.inner()) })
    }

    /// Write `report.json`, `report.md` and the plots into `out`.
    pub fn write(&self, out: &Path) -> Result<(), BenchError> {
        let file = |name: &str, e: &dyn std::fmt::Display| BenchError::File { path: out.join(name), msg: e.to_string() };
        yamata_nerf::io::write_json(&out.join("report.json"), self).map_err(|e| file("report.json", &e))?;
        self.plots(out)?;
        yamata_nerf::io::write_atomic(&out.join("report.md"), self.markdown().as_bytes()).map_err(|e| file("report.md", &e))
    }

    fn plots(&self, out: &Path) -> Result<(), BenchError> {
        let series: Vec<_> = self.end_to_end.iter().filter_map(|r| r.run.as_ref().map(|t| (r.backend.clone(), t.curve.clone()))).collect();
        plot::curves(&out.join(PSNR_PLOT), "test PSNR vs training seconds, every backend", &series)?;
        let backend = self.tradeoff_backend.as_deref().unwrap_or("none");
        let series: Vec<_> =
            self.training_tradeoffs.iter().filter_map(|r| r.run.as_ref().map(|t| (r.setting.clone(), t.curve.clone()))).collect();
        plot::curves(&out.join(TRAINING_PLOT), &format!("training settings: test PSNR vs seconds ({backend})"), &series)?;
        let points: Vec<_> = self
            .rendering_tradeoffs
            .iter()
            .filter_map(|r| r.rendering.map(|x| (r.setting.clone(), x.ms_per_frame, x.psnr, r.pareto)))
            .collect();
        plot::scatter(&out.join(RENDERING_PLOT), &format!("render settings: PSNR vs ms per frame ({backend})"), &points)
    }

    /// What a complete report lacks, one line each (empty: complete).
    pub fn missing(&self) -> Vec<String> {
        let mut out = Vec::new();
        let l = &self.limits;
        if !(l.sgemm_gflops > 0.0 && l.copy_gbs > 0.0 && l.update_gbs > 0.0) {
            out.push(format!("limits: not measured (sgemm {} GFLOP/s, copy {} GB/s, update {} GB/s)", l.sgemm_gflops, l.copy_gbs, l.update_gbs));
        }
        let backends: Vec<&str> = self.backends.iter().map(|b| b.backend.as_str()).collect();
        let mut workloads: Vec<(&str, &str)> = self.kernels.iter().map(|r| (r.family.as_str(), r.variant.as_str())).collect();
        workloads.dedup();
        for &(family, variant) in &workloads {
            for &b in &backends {
                match self.kernels.iter().find(|r| r.family == family && r.variant == variant && r.backend == b) {
                    None => out.push(format!("kernels: {family} {variant}: no row for {b}")),
                    Some(r) if r.timing.is_none() || r.max_rel_error.is_none() => {
                        out.push(format!("kernels: {family} {variant} on {b}: {}", r.error.as_deref().unwrap_or("not measured")))
                    }
                    Some(r) if !r.within_bounds => out.push(format!(
                        "kernels: {family} {variant} on {b}: error outside its bound ({})",
                        r.error.as_deref().unwrap_or("worst element over its bound")
                    )),
                    Some(_) => {}
                }
            }
        }
        if self.kernels.is_empty() {
            out.push("kernels: no rows".into());
        }
        for &b in &backends {
            match self.end_to_end.iter().find(|r| r.backend == b) {
                None => out.push(format!("end to end: no row for {b}")),
                Some(r) if r.run.is_none() => out.push(format!("end to end on {b}: {}", r.error.as_deref().unwrap_or("no run"))),
                Some(_) => {}
            }
        }
        // Reports from before the section have none at all: not missing.
        if !self.step_profiles.is_empty() {
            for &b in &backends {
                match self.step_profiles.iter().find(|r| r.backend == b) {
                    None => out.push(format!("step profile: no row for {b}")),
                    Some(r) if r.profile.is_none() => out.push(format!("step profile on {b}: {}", r.error.as_deref().unwrap_or("not measured"))),
                    Some(_) => {}
                }
            }
        }
        if self.tradeoff_backend.is_none() {
            out.push("trade-offs: no backend trained end to end".into());
        }
        for r in &self.training_tradeoffs {
            if r.run.is_none() {
                out.push(format!("trade-offs: training `{}`: {}", r.setting, r.error.as_deref().unwrap_or_default()));
            }
        }
        for r in &self.rendering_tradeoffs {
            if r.rendering.is_none() {
                out.push(format!("trade-offs: rendering `{}`: {}", r.setting, r.error.as_deref().unwrap_or_default()));
            }
        }
        for label in [tradeoffs::DEFAULT, tradeoffs::NO_OCCUPANCY, tradeoffs::NO_EARLY_STOP, tradeoffs::UNIFORM] {
            if !self.training_tradeoffs.iter().any(|r| r.setting == label && r.run.is_some()) {
                out.push(format!("skipping: no training row `{label}`"));
            }
            if !self.rendering_tradeoffs.iter().any(|r| r.setting == label && r.rendering.is_some()) {
                out.push(format!("skipping: no rendering row `{label}`"));
            }
        }
        out
    }

    pub fn markdown(&self) -> String {
        crate::report::markdown::render(self)
    }
}

/// `YYYY-MM-DD HH:MM` UTC from the system clock (civil-from-days,
/// H. Hinnant's algorithm: no calendar crate for one line).
fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02}", rem / 3600, rem % 3600 / 60)
}

/// The host CPU's model name (Linux), else the architecture.
fn host_cpu() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|m| m.trim().to_string()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// Append a line to the markdown (writing to a String cannot fail).
macro_rules! md {
    ($s:expr) => {{
        $s.push('\n');
    }};
    ($s:expr, $($t:tt)*) => {{
        let _ = std::fmt::Write::write_fmt($s, format_args!($($t)*));
        $s.push('\n');
    }};
}

mod markdown;

#[cfg(test)]
mod tests;
