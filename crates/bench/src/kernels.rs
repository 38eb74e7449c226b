//! The kernel section: every workload on every device, its throughput and
//! fraction of the machine limit that binds it, and its error against the
//! f64 oracle on the same inputs with the bound it must meet.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use yamata::{Device, DeviceType};
use yamata_conformance::workloads::{self, Limit, Size, Workload};

use crate::limits::Limits;
use crate::timing::{self, Timing};
use crate::Progress;

/// One workload on one device.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct KernelRow {
    pub family: String,
    pub variant: String,
    pub backend: String,
    pub device: String,
    pub unit: String,
    pub items: u64,
    /// `None` when the workload failed on this device (see `error`).
    pub timing: Option<Timing>,
    pub items_per_s: Option<f64>,
    pub gflops: Option<f64>,
    pub gbs: Option<f64>,
    pub limit: Limit,
    /// Of the measured host limit, for CPU devices (a GPU's own limits are
    /// not measured here).
    pub fraction_of_limit: Option<f64>,
    /// items/s over the fastest backend's for the same workload (1 = it).
    pub vs_fastest: Option<f64>,
    pub max_rel_error: Option<f64>,
    pub max_abs_error: Option<f64>,
    /// The bound at the element whose error is largest relative to its
    /// bound, and that ratio (<= 1 passes).
    pub bound_at_worst: Option<f64>,
    pub worst_error_over_bound: Option<f64>,
    pub elements_checked: usize,
    pub within_bounds: bool,
    /// Seconds spent building the kernels and inputs, and checking against
    /// the oracle (not part of the throughput).
    pub prepare_s: f64,
    pub check_s: f64,
    pub error: Option<String>,
}

/// Per-run seconds budget for the timing loop.
fn budget(size: Size) -> (f64, usize, usize) {
    match size {
        Size::Quick => (0.1, 1, 10),
        Size::Full => (1.5, 3, 200),
    }
}

pub fn run(devices: &[Arc<dyn Device>], size: Size, limits: &Limits, progress: &mut Progress) -> Vec<KernelRow> {
    let all = workloads::all(size);
    let total = (all.len() * devices.len()).max(1);
    let mut rows = Vec::new();
    for (w, workload) in all.iter().enumerate() {
        for (d, device) in devices.iter().enumerate() {
            let info = device.info();
            progress.stage(&format!("kernels: {} on {}", workload.id(), info.backend), (w * devices.len() + d) as f64 / total as f64);
            rows.push(measure(workload, device.as_ref(), size, limits));
        }
    }
    fill_vs_fastest(&mut rows);
    rows
}

fn measure(workload: &Workload, device: &dyn Device, size: Size, limits: &Limits) -> KernelRow {
    let info = device.info();
    let mut row = KernelRow {
        family: workload.family.into(),
        variant: workload.variant.into(),
        backend: info.backend.to_string(),
        device: info.name.clone(),
        unit: String::new(),
        items: 0,
        timing: None,
        items_per_s: None,
        gflops: None,
        gbs: None,
        limit: Limit::Memory,
        fraction_of_limit: None,
        vs_fastest: None,
        max_rel_error: None,
        max_abs_error: None,
        bound_at_worst: None,
        worst_error_over_bound: None,
        elements_checked: 0,
        within_bounds: false,
        prepare_s: 0.0,
        check_s: 0.0,
        error: None,
    };
    let t0 = std::time::Instant::now();
    let prepared = (workload.prepare)(device, size);
    row.prepare_s = t0.elapsed().as_secs_f64();
    let mut instance = match prepared {
        Ok(i) => i,
        Err(e) => {
            row.error = Some(format!("prepare: {e}"));
            return row;
        }
    };
    let work = instance.work();
    row.unit = work.unit.into();
    row.items = work.items;
    row.limit = work.limit;
    let (budget_s, min_runs, max_runs) = budget(size);
    match timing::time(instance.as_mut(), device, budget_s, min_runs, max_runs) {
        Ok(t) => {
            let s = t.median_s.max(1e-12);
            row.items_per_s = Some(work.items as f64 / s);
            row.gflops = work.flops.map(|f| f / s / 1e9);
            row.gbs = Some(work.bytes / s / 1e9);
            row.timing = Some(t);
            if info.device_type == DeviceType::Cpu {
                row.fraction_of_limit = match work.limit {
                    Limit::Compute => row.gflops.map(|g| g / limits.sgemm_gflops),
                    Limit::Memory => row.gbs.map(|g| g / limits.memory_gbs()),
                };
            }
        }
        Err(e) => {
            row.error = Some(format!("run: {e}"));
            return row;
        }
    }
    let t0 = std::time::Instant::now();
    let checked = instance.check(device);
    row.check_s = t0.elapsed().as_secs_f64();
    match checked {
        Ok(c) => {
            row.max_rel_error = Some(c.max_rel);
            row.max_abs_error = Some(c.max_abs);
            row.bound_at_worst = Some(c.bound_at_worst);
            row.worst_error_over_bound = Some(c.worst_ratio);
            row.elements_checked = c.elements;
            row.within_bounds = c.passed();
            if let Some(f) = c.first_failure {
                row.error = Some(format!("{} of {} elements outside their bound; first: {f}", c.failures, c.elements));
            }
        }
        Err(e) => row.error = Some(format!("check: {e}")),
    }
    row
}

fn fill_vs_fastest(rows: &mut [KernelRow]) {
    let best = |family: &str, variant: &str, rows: &[KernelRow]| {
        rows.iter()
            .filter(|r| r.family == family && r.variant == variant)
            .filter_map(|r| r.items_per_s)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))))
    };
    for i in 0..rows.len() {
        let b = best(&rows[i].family, &rows[i].variant, rows);
        rows[i].vs_fastest = match (rows[i].items_per_s, b) {
            (Some(v), Some(b)) if b > 0.0 => Some(v / b),
            _ => None,
        };
    }
}
