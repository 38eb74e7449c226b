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
            #[test] fn spherical_harmonics_encode() { run($kind, "spherical_harmonics.encode") }
            #[test] fn spherical_harmonics_stress() { run($kind, "spherical_harmonics.stress") }
            #[test] fn loss_l2() { run($kind, "loss.l2") }
            #[test] fn loss_huber() { run($kind, "loss.huber") }
            #[test] fn loss_gradient_fd() { run($kind, "loss.gradient_fd") }
            #[test] fn loss_stress() { run($kind, "loss.stress") }
            #[test] fn adam_step() { run($kind, "adam.step") }
            #[test] fn adam_multi_step() { run($kind, "adam.multi_step") }
            #[test] fn adam_stress() { run($kind, "adam.stress") }
            #[test] fn hash_grid_levels() { run($kind, "hash_grid.levels") }
            #[test] fn hash_grid_forward() { run($kind, "hash_grid.forward") }
            #[test] fn hash_grid_backward() { run($kind, "hash_grid.backward") }
            #[test] fn hash_grid_finite_difference() { run($kind, "hash_grid.finite_difference") }
            #[test] fn hash_grid_stress() { run($kind, "hash_grid.stress") }
            #[test] fn hash_grid_non_finite() { run($kind, "hash_grid.non_finite") }
            #[test] fn mlp_forward() { run($kind, "mlp.forward") }
            #[test] fn mlp_backward() { run($kind, "mlp.backward") }
            #[test] fn mlp_finite_difference() { run($kind, "mlp.finite_difference") }
            #[test] fn mlp_stress() { run($kind, "mlp.stress") }
            #[test] fn network_glue() { run($kind, "network.glue") }
            #[test] fn network_fit_batch() { run($kind, "network.fit_batch") }
            #[test] fn ray_march_generate() { run($kind, "ray_march.generate") }
            #[test] fn ray_march_march() { run($kind, "ray_march.march") }
            #[test] fn ray_march_glue() { run($kind, "ray_march.glue") }
            #[test] fn ray_march_truncate() { run($kind, "ray_march.truncate") }
            #[test] fn occupancy_sample() { run($kind, "occupancy.sample") }
            #[test] fn occupancy_update() { run($kind, "occupancy.update") }
            #[test] fn occupancy_bitfield() { run($kind, "occupancy.bitfield") }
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
        "spherical_harmonics.encode",
        "spherical_harmonics.stress",
        "loss.l2",
        "loss.huber",
        "loss.gradient_fd",
        "loss.stress",
        "adam.step",
        "adam.multi_step",
        "adam.stress",
        "hash_grid.levels",
        "hash_grid.forward",
        "hash_grid.backward",
        "hash_grid.finite_difference",
        "hash_grid.stress",
        "hash_grid.non_finite",
        "mlp.forward",
        "mlp.backward",
        "mlp.finite_difference",
        "mlp.stress",
        "network.glue",
        "network.fit_batch",
        "ray_march.generate",
        "ray_march.march",
        "ray_march.glue",
        "ray_march.truncate",
        "occupancy.sample",
        "occupancy.update",
        "occupancy.bitfield",
    ];
    let registered: Vec<_> = cases::CASES.iter().map(|c| c.name).collect();
    assert_eq!(registered, tested);
}
