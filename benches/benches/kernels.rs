//! Every kernel workload (`yamata_conformance::workloads`, the same ones
//! `yamata bench` times) on every available backend, at the full size, in
//! items/s (criterion's element throughput); after each, its error against
//! the f64 oracle on the same inputs. Filter as usual:
//! `cargo bench -p yamata-benches --bench kernels -- mlp`; choose backends
//! with `YAMATA_BENCH_BACKENDS=opencl,cpu`.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, SamplingMode, Throughput};
use yamata_conformance::workloads::{self, Size};

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let devices = yamata_benches::devices();
    for workload in workloads::all(Size::Full) {
        let mut group = c.benchmark_group(format!("{}_{}", workload.family, workload.variant.replace(' ', "_")));
        group.sample_size(10);
        group.sampling_mode(SamplingMode::Flat);
        group.warm_up_time(Duration::from_millis(300));
        group.measurement_time(Duration::from_secs(2));
        for device in &devices {
            let d = device.as_ref();
            let label = yamata_benches::label(d);
            let mut instance = match (workload.prepare)(d, Size::Full) {
                Ok(i) => i,
                Err(e) => {
                    eprintln!("bench: {} on {label}: {e}", workload.id());
                    continue;
                }
            };
            let work = instance.work();
            group.throughput(Throughput::Elements(work.items));
            let mut failed = None;
            group.bench_function(BenchmarkId::new(&label, work.unit), |b| {
                b.iter(|| {
                    if let Err(e) = instance.run(d) {
                        failed.get_or_insert(e.to_string());
                    }
                })
            });
            if let Some(e) = failed {
                eprintln!("bench: {} on {label}: {e}", workload.id());
                continue;
            }
            match instance.check(d) {
                Ok(cmp) => eprintln!(
                    "{} on {label}: max rel error {:.2e}, worst error / bound {:.3} ({} elements{})",
                    workload.id(),
                    cmp.max_rel,
                    cmp.worst_ratio,
                    cmp.elements,
                    if cmp.passed() { "" } else { ", OUTSIDE THE BOUND" }
                ),
                Err(e) => eprintln!("bench: {} on {label}: check: {e}", workload.id()),
            }
        }
        group.finish();
    }
    c.final_summary();
}
