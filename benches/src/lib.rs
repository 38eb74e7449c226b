//! Shared setup for the benches: which devices to measure.

use std::sync::Arc;

use yamata::{BackendKind, Device};

/// The first device of every backend that has one (or of those named in
/// `YAMATA_BENCH_BACKENDS`, comma-separated), printing why the others are
/// skipped.
pub fn devices() -> Vec<Arc<dyn Device>> {
    let wanted: Vec<BackendKind> = match std::env::var("YAMATA_BENCH_BACKENDS") {
        Ok(list) => list.split(',').filter_map(|s| s.trim().parse().ok()).collect(),
        Err(_) => BackendKind::ALL.to_vec(),
    };
    let mut out = Vec::new();
    for b in wanted {
        match yamata::probe(b) {
            Ok(ds) if !ds.is_empty() => out.push(ds[0].clone()),
            Ok(_) => eprintln!("bench: {b}: no device"),
            Err(e) => eprintln!("bench: {b}: {e}"),
        }
    }
    out
}

/// Bench id for a device: `backend/device name`.
pub fn label(d: &dyn Device) -> String {
    let i = d.info();
    format!("{}/{}", i.backend, i.name.replace(['/', ' '], "_"))
}
