//! The conformance suite under `cargo test`: the same test body for every
//! backend (one test per backend x case), each comparing against the
//! reference. Without a driver a backend's tests print why and pass, except
//! in CI (`CI=true`), where every backend must run.

use yamata::BackendKind;
use yamata_conformance::cases::{self, every_backend_required};

fn run(backend: BackendKind, case_name: &str) {
    let case = cases::case(case_name).unwrap_or_else(|| panic!("no case {case_name}"));
    let device = match yamata::probe(backend) {
        Ok(devices) if !devices.is_empty() => devices[0].clone(),
        other => {
            let why = match other {
                Err(e) => e.to_string(),
                Ok(_) => "no device".to_string(),
            };
            if every_backend_required() {
                panic!("{backend} is required in CI but unavailable: {why}");
            }
            eprintln!("skipping {case_name} on {backend}: {why}");
            return;
        }
    };
    let rows = cases::run_case(case, device.as_ref());
    let report = yamata_conformance::Report { rows, unavailable: Vec::new() };
    print!("{}", report.table());
    assert!(report.passed(), "{case_name} on {backend}:\n{}", report.table());
}

macro_rules! conformance {
    ($($backend:ident => $kind:expr),* $(,)?) => {$(
        mod $backend {
            use super::*;
            #[test] fn primitives_fill() { run($kind, "primitives.fill") }
            #[test] fn primitives_axpy() { run($kind, "primitives.axpy") }
            #[test] fn reduce_sum() { run($kind, "reduce.sum") }
            #[test] fn scan_exclusive() { run($kind, "scan.exclusive") }
            #[test] fn volume_render_forward() { run($kind, "volume_render.forward") }
            #[test] fn volume_render_backward() { run($kind, "volume_render.backward") }
            #[test] fn volume_render_stress() { run($kind, "volume_render.stress") }
            #[test] fn volume_render_non_finite() { run($kind, "volume_render.non_finite") }
        }
    )*};
}

conformance! {
    vulkan => BackendKind::Vulkan,
    wgpu => BackendKind::Wgpu,
    opencl => BackendKind::OpenCl,
    cpu => BackendKind::Cpu,
}

/// Every case in the registry has a test above (so none is silently left out).
#[test]
fn every_case_is_tested_per_backend() {
    let tested = [
        "primitives.fill",
        "primitives.axpy",
        "reduce.sum",
        "scan.exclusive",
        "volume_render.forward",
        "volume_render.backward",
        "volume_render.stress",
        "volume_render.non_finite",
    ];
    let registered: Vec<_> = cases::CASES.iter().map(|c| c.name).collect();
    assert_eq!(registered, tested);
}
