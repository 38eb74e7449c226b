//! Wall-clock timing of one workload run: what a caller waits for (record,
//! submit, the device's work, the wait), after a warm-up run.

use std::time::Instant;

use serde::{Deserialize, Serialize};
use yamata::Device;
use yamata_conformance::workloads::Instance;

/// Per-run seconds over the measured runs.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Timing {
    pub runs: usize,
    pub median_s: f64,
    pub best_s: f64,
}

/// Run `instance` once to warm up, then until `budget_s` seconds have
/// passed and at least `min_runs` runs were measured (at most `max_runs`).
/// A warm-up run longer than the budget is measured once more, not
/// `min_runs` times (a naive MLP backward on lavapipe takes minutes).
pub fn time(instance: &mut dyn Instance, device: &dyn Device, budget_s: f64, min_runs: usize, max_runs: usize) -> yamata::Result<Timing> {
    let t0 = Instant::now();
    instance.run(device)?;
    let min_runs = if t0.elapsed().as_secs_f64() > budget_s { 1 } else { min_runs };
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < max_runs.max(1) && (times.len() < min_runs.max(1) || start.elapsed().as_secs_f64() < budget_s) {
        let t0 = Instant::now();
        instance.run(device)?;
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok(Timing { runs: times.len(), median_s: times[times.len() / 2], best_s: times[0] })
}
