//! Each kernel workload's *process CPU time* per run (user + system, every
//! thread of this process: PoCL's and lavapipe's workers included), beside
//! its wall time. On a machine shared with builds and other benches, wall
//! time measures the neighbours; CPU time stays near what the kernel costs
//! (cache sharing aside), so A/B comparisons of CPU-driver kernels use this.
//! Not for GPU devices, whose work is not this process's CPU time.
//!
//! `cargo bench --workspace --bench cpu_time -- FILTER [RUNS]`: every
//! workload whose id (`family variant`) contains FILTER, RUNS runs each
//! (default 30), on the backends of `YAMATA_BENCH_BACKENDS`.

use std::time::Instant;

use yamata_conformance::workloads::{self, Size};

/// utime + stime of this process in seconds (`/proc/self/stat`, fields 14
/// and 15, in clock ticks of 1/100 s on Linux).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) may hold spaces; fields restart after ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let filter = args.first().cloned().unwrap_or_default();
    let runs: usize = args.get(1).and_then(|r| r.parse().ok()).unwrap_or(30).max(1);
    let devices = yamata_benches::devices();
    for workload in workloads::all(Size::Full).into_iter().filter(|w| w.id().contains(&filter)) {
        for device in &devices {
            let d = device.as_ref();
            let label = yamata_benches::label(d);
            let mut instance = match (workload.prepare)(d, Size::Full) {
                Ok(i) => i,
                Err(e) => {
                    eprintln!("{} on {label}: {e}", workload.id());
                    continue;
                }
            };
            let items = instance.work().items as f64;
            // One run builds and warms everything.
            if let Err(e) = instance.run(d) {
                eprintln!("{} on {label}: {e}", workload.id());
                continue;
            }
            let (Some(cpu0), wall0) = (cpu_seconds(), Instant::now()) else {
                eprintln!("no /proc/self/stat: CPU time cannot be measured here");
                return;
            };
            let mut failed = None;
            for _ in 0..runs {
                if let Err(e) = instance.run(d) {
                    failed = Some(e.to_string());
                    break;
                }
            }
            if let Some(e) = failed {
                eprintln!("{} on {label}: {e}", workload.id());
                continue;
            }
            let cpu = cpu_seconds().unwrap_or(cpu0) - cpu0;
            let wall = wall0.elapsed().as_secs_f64();
            println!(
                "{:<40} {:<44} cpu {:>9.3} ms/run ({:.3e} items per cpu-s)   wall {:>9.3} ms/run",
                workload.id(),
                label,
                1e3 * cpu / runs as f64,
                items * runs as f64 / cpu.max(1e-9),
                1e3 * wall / runs as f64
            );
        }
    }
}
