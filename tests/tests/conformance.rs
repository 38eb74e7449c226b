//! The conformance suite under `cargo test`: the same test body for every
//! backend (one test per backend x case), each comparing against the
//! reference. Without a driver a backend's tests print why and pass, except
//! in CI (`CI=true`), where every backend must run.
//!
//! The cases with float atomics run once more on Vulkan and wgpu with them
//! lowered to compare-exchange loops (`vulkan_cas`, `wgpu_cas`), in the same
//! bounds.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use yamata::{BackendKind, Buffer, Command, Device, DeviceInfo, FloatAtomics, Kernel, KernelSource, Specialization};
use yamata::{SubmitOptions, SubmitReport};
use yamata_conformance::cases::{self, every_backend_required};

fn run(backend: BackendKind, case_name: &str) {
    let case = cases::case(case_name).unwrap_or_else(|| panic!("no case {case_name}"));
    let Some(device) = open(backend, case_name) else { return };
    let rows = cases::run_case(case, device.as_ref());
    let report = yamata_conformance::Report { rows, unavailable: Vec::new() };
    print!("{}", report.table());
    assert!(report.passed(), "{case_name} on {backend}:\n{}", report.table());
}

/// `case_name` on `backend` with float atomics lowered (see
/// `cases::lowered_variant`).
fn run_lowered(backend: BackendKind, case_name: &str) {
    assert!(cases::FLOAT_ATOMIC_CASES.contains(&case_name), "{case_name} builds no float atomics");
    let case = cases::case(case_name).unwrap_or_else(|| panic!("no case {case_name}"));
    let Some(native) = open(backend, case_name) else { return };
    let device = match cases::lowered_variant(native.as_ref()) {
        Some(Ok(device)) => device,
        Some(Err(e)) => panic!("{backend} with float atomics emulated: {e}"),
        None => {
            // The device emulates them already: its own rows are the lowered ones.
            eprintln!("{backend}: `{}` uses {} float atomics in every test", native.info().name, native.float_atomics());
            return;
        }
    };
    assert_eq!(device.float_atomics(), FloatAtomics::Emulated);
    let rows = cases::run_case(case, device.as_ref());
    assert!(rows.iter().all(|r| r.backend == format!("{backend}+cas")), "rows are labelled as lowered");
    let report = yamata_conformance::Report { rows, unavailable: Vec::new() };
    print!("{}", report.table());
    assert!(report.passed(), "{case_name} on {backend}+cas:\n{}", report.table());
}

/// The first device of `backend`, or `None` (after saying why) where it has
/// none outside CI.
fn open(backend: BackendKind, case_name: &str) -> Option<Arc<dyn Device>> {
    match yamata::probe(backend) {
        Ok(devices) if !devices.is_empty() => Some(devices[0].clone()),
        other => {
            let why = match other {
                Err(e) => e.to_string(),
                Ok(_) => "no device".to_string(),
            };
            if every_backend_required() {
                panic!("{backend} is required in CI but unavailable: {why}");
            }
            eprintln!("skipping {case_name} on {backend}: {why}");
            None
        }
    }
}

macro_rules! conformance {
    ($($backend:ident => $kind:expr),* $(,)?) => {$(
        mod $backend {
            use super::*;
            #[test] fn primitives_fill() { run($kind, "primitives.fill") }
            #[test] fn primitives_axpy() { run($kind, "primitives.axpy") }
            #[test] fn primitives_pack_half() { run($kind, "primitives.pack_half") }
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
            #[test] fn adam_step_half() { run($kind, "adam.step_half") }
            #[test] fn adam_multi_step() { run($kind, "adam.multi_step") }
            #[test] fn adam_stress() { run($kind, "adam.stress") }
            #[test] fn hash_grid_levels() { run($kind, "hash_grid.levels") }
            #[test] fn hash_grid_forward() { run($kind, "hash_grid.forward") }
            #[test] fn hash_grid_forward_half() { run($kind, "hash_grid.forward_half") }
            #[test] fn hash_grid_forward_reuse() { run($kind, "hash_grid.forward_reuse") }
            #[test] fn hash_grid_backward() { run($kind, "hash_grid.backward") }
            #[test] fn hash_grid_finite_difference() { run($kind, "hash_grid.finite_difference") }
            #[test] fn hash_grid_stress() { run($kind, "hash_grid.stress") }
            #[test] fn hash_grid_non_finite() { run($kind, "hash_grid.non_finite") }
            #[test] fn mlp_forward() { run($kind, "mlp.forward") }
            #[test] fn mlp_backward() { run($kind, "mlp.backward") }
            #[test] fn mlp_finite_difference() { run($kind, "mlp.finite_difference") }
            #[test] fn mlp_stress() { run($kind, "mlp.stress") }
            #[test] fn mlp_f16_weights() { run($kind, "mlp.f16_weights") }
            #[test] fn network_glue() { run($kind, "network.glue") }
            #[test] fn network_fit_batch() { run($kind, "network.fit_batch") }
            #[test] fn ray_march_generate() { run($kind, "ray_march.generate") }
            #[test] fn ray_march_march() { run($kind, "ray_march.march") }
            #[test] fn ray_march_glue() { run($kind, "ray_march.glue") }
            #[test] fn ray_march_truncate() { run($kind, "ray_march.truncate") }
            #[test] fn ray_march_reuse_sources() { run($kind, "ray_march.reuse_sources") }
            #[test] fn ray_march_march_resume() { run($kind, "ray_march.march_resume") }
            #[test] fn occupancy_sample() { run($kind, "occupancy.sample") }
            #[test] fn occupancy_update() { run($kind, "occupancy.update") }
            #[test] fn occupancy_bitfield() { run($kind, "occupancy.bitfield") }
            #[test] fn occupancy_pool() { run($kind, "occupancy.pool") }
            #[test] fn occupancy_mip() { run($kind, "occupancy.mip") }
        }
    )*};
}

conformance! {
    vulkan => BackendKind::Vulkan,
    wgpu => BackendKind::Wgpu,
    opencl => BackendKind::OpenCl,
    cpu => BackendKind::Cpu,
}

macro_rules! lowered {
    ($($backend:ident => $kind:expr),* $(,)?) => {$(
        mod $backend {
            use super::*;
            #[test] fn reduce_sum() { run_lowered($kind, "reduce.sum") }
            #[test] fn loss_l2() { run_lowered($kind, "loss.l2") }
            #[test] fn loss_huber() { run_lowered($kind, "loss.huber") }
            #[test] fn loss_gradient_fd() { run_lowered($kind, "loss.gradient_fd") }
            #[test] fn loss_stress() { run_lowered($kind, "loss.stress") }
            #[test] fn hash_grid_forward() { run_lowered($kind, "hash_grid.forward") }
            #[test] fn hash_grid_forward_half() { run_lowered($kind, "hash_grid.forward_half") }
            #[test] fn hash_grid_forward_reuse() { run_lowered($kind, "hash_grid.forward_reuse") }
            #[test] fn hash_grid_backward() { run_lowered($kind, "hash_grid.backward") }
            #[test] fn hash_grid_finite_difference() { run_lowered($kind, "hash_grid.finite_difference") }
            #[test] fn hash_grid_stress() { run_lowered($kind, "hash_grid.stress") }
            #[test] fn hash_grid_non_finite() { run_lowered($kind, "hash_grid.non_finite") }
            #[test] fn mlp_forward() { run_lowered($kind, "mlp.forward") }
            #[test] fn mlp_backward() { run_lowered($kind, "mlp.backward") }
            #[test] fn mlp_finite_difference() { run_lowered($kind, "mlp.finite_difference") }
            #[test] fn mlp_stress() { run_lowered($kind, "mlp.stress") }
            #[test] fn mlp_f16_weights() { run_lowered($kind, "mlp.f16_weights") }
            #[test] fn network_fit_batch() { run_lowered($kind, "network.fit_batch") }
        }
    )*};
}

lowered! {
    vulkan_cas => BackendKind::Vulkan,
    wgpu_cas => BackendKind::Wgpu,
}

/// A device that notes whether any kernel it built does float atomic adds
/// (everything else is the wrapped device's).
struct Watch {
    inner: Arc<dyn Device>,
    built_float_atomics: AtomicBool,
}

impl Device for Watch {
    fn info(&self) -> &DeviceInfo {
        self.inner.info()
    }
    fn float_atomics(&self) -> FloatAtomics {
        self.inner.float_atomics()
    }
    fn alloc(&self, bytes: u64) -> yamata::Result<Buffer> {
        self.inner.alloc(bytes)
    }
    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> yamata::Result<()> {
        self.inner.write(buffer, offset, data)
    }
    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> yamata::Result<()> {
        self.inner.read(buffer, offset, out)
    }
    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> yamata::Result<Kernel> {
        let kernel = self.inner.kernel(source, entry, spec)?;
        if kernel.interface().uses_float_atomics {
            self.built_float_atomics.store(true, Ordering::Relaxed);
        }
        Ok(kernel)
    }
    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> yamata::Result<SubmitReport> {
        self.inner.submit(commands, options)
    }
}

/// `FLOAT_ATOMIC_CASES`, which get the lowered rows, is exactly the cases
/// that build a float-atomic kernel (run on the cpu reference, which is
/// always there and fast): a new case with float atomics cannot miss them.
#[test]
fn float_atomic_cases_are_the_ones_that_build_them() {
    let Some(cpu) = open(BackendKind::Cpu, "every case") else { return };
    let mut building = BTreeSet::new();
    for case in cases::CASES {
        let watch = Watch { inner: Arc::clone(&cpu), built_float_atomics: AtomicBool::new(false) };
        let rows = cases::run_case(case, &watch);
        assert!(rows.iter().all(|r| r.pass), "{} fails on cpu", case.name);
        if watch.built_float_atomics.load(Ordering::Relaxed) {
            building.insert(case.name);
        }
    }
    let listed: BTreeSet<_> = cases::FLOAT_ATOMIC_CASES.iter().copied().collect();
    assert_eq!(building, listed);
}

/// Every case with float atomics has a lowered test above.
#[test]
fn every_float_atomic_case_is_tested_lowered() {
    let tested = [
        "reduce.sum",
        "loss.l2",
        "loss.huber",
        "loss.gradient_fd",
        "loss.stress",
        "hash_grid.forward",
        "hash_grid.forward_half",
        "hash_grid.forward_reuse",
        "hash_grid.backward",
        "hash_grid.finite_difference",
        "hash_grid.stress",
        "hash_grid.non_finite",
        "mlp.forward",
        "mlp.backward",
        "mlp.finite_difference",
        "mlp.stress",
        "mlp.f16_weights",
        "network.fit_batch",
    ];
    assert_eq!(cases::FLOAT_ATOMIC_CASES, tested);
}

/// Every case in the registry has a test above (so none is silently left out).
#[test]
fn every_case_is_tested_per_backend() {
    let tested = [
        "primitives.fill",
        "primitives.axpy",
        "primitives.pack_half",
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
        "adam.step_half",
        "adam.multi_step",
        "adam.stress",
        "hash_grid.levels",
        "hash_grid.forward",
        "hash_grid.forward_half",
        "hash_grid.forward_reuse",
        "hash_grid.backward",
        "hash_grid.finite_difference",
        "hash_grid.stress",
        "hash_grid.non_finite",
        "mlp.forward",
        "mlp.backward",
        "mlp.finite_difference",
        "mlp.stress",
        "mlp.f16_weights",
        "network.glue",
        "network.fit_batch",
        "ray_march.generate",
        "ray_march.march",
        "ray_march.glue",
        "ray_march.truncate",
        "ray_march.reuse_sources",
        "ray_march.march_resume",
        "occupancy.sample",
        "occupancy.update",
        "occupancy.bitfield",
        "occupancy.pool",
        "occupancy.mip",
    ];
    let registered: Vec<_> = cases::CASES.iter().map(|c| c.name).collect();
    assert_eq!(registered, tested);
}
