//! The cases: one per kernel (or per property of a kernel), each run on one
//! device and compared with the reference.

pub(crate) mod adam;
pub(crate) mod hash_grid;
pub(crate) mod loss;
pub(crate) mod mlp;
pub mod network;
pub(crate) mod occupancy;
pub(crate) mod primitives;
pub(crate) mod ray_march;
pub(crate) mod reduce;
pub(crate) mod scan;
pub(crate) mod spherical_harmonics;
pub(crate) mod volume_render;

use std::sync::Arc;

use yamata::{BackendKind, Device, FloatAtomics, FloatAtomicsPolicy};

use crate::report::{Report, Row, Unavailable};
use crate::Comparison;

/// One checked property of one kernel: its name in the table, and the
/// comparison (plus a note on anything else it checked).
pub struct Outcome {
    pub kernel: String,
    pub comparison: Comparison,
    pub note: String,
}

impl Outcome {
    pub fn new(kernel: impl Into<String>, comparison: Comparison) -> Self {
        Self { kernel: kernel.into(), comparison, note: String::new() }
    }
    pub fn with_note(mut self, note: impl Into<String>) -> Self {
        self.note = note.into();
        self
    }
}

/// A case yields outcomes or a device error (which is a failure too).
pub type CaseResult = Result<Vec<Outcome>, yamata::Error>;

pub struct Case {
    /// Also the prefix of its rows' kernel names.
    pub name: &'static str,
    pub run: fn(&dyn Device) -> CaseResult,
}

pub const CASES: &[Case] = &[
    Case { name: "primitives.fill", run: primitives::fill },
    Case { name: "primitives.axpy", run: primitives::axpy },
    Case { name: "primitives.pack_half", run: primitives::pack_half },
    Case { name: "reduce.sum", run: reduce::sum },
    Case { name: "scan.exclusive", run: scan::exclusive },
    Case { name: "volume_render.forward", run: volume_render::forward },
    Case { name: "volume_render.backward", run: volume_render::backward },
    Case { name: "volume_render.stress", run: volume_render::stress },
    Case { name: "volume_render.non_finite", run: volume_render::non_finite },
    Case { name: "spherical_harmonics.encode", run: spherical_harmonics::encode },
    Case { name: "spherical_harmonics.stress", run: spherical_harmonics::stress },
    Case { name: "loss.l2", run: loss::l2 },
    Case { name: "loss.huber", run: loss::huber },
    Case { name: "loss.gradient_fd", run: loss::gradient_fd },
    Case { name: "loss.stress", run: loss::stress },
    Case { name: "adam.step", run: adam::step },
    Case { name: "adam.step_half", run: adam::step_half },
    Case { name: "adam.multi_step", run: adam::multi_step },
    Case { name: "adam.stress", run: adam::stress },
    Case { name: "hash_grid.levels", run: hash_grid::levels },
    Case { name: "hash_grid.forward", run: hash_grid::forward },
    Case { name: "hash_grid.forward_half", run: hash_grid::forward_half },
    Case { name: "hash_grid.forward_reuse", run: hash_grid::forward_reuse },
    Case { name: "hash_grid.backward", run: hash_grid::backward },
    Case { name: "hash_grid.finite_difference", run: hash_grid::finite_differences },
    Case { name: "hash_grid.stress", run: hash_grid::stress },
    Case { name: "hash_grid.non_finite", run: hash_grid::non_finite },
    Case { name: "mlp.forward", run: mlp::forward },
    Case { name: "mlp.backward", run: mlp::backward },
    Case { name: "mlp.finite_difference", run: mlp::finite_differences },
    Case { name: "mlp.stress", run: mlp::stress },
    Case { name: "mlp.f16_weights", run: mlp::f16_weights },
    Case { name: "network.glue", run: network::glue },
    Case { name: "network.fit_batch", run: network::fit_batch },
    Case { name: "ray_march.generate", run: ray_march::generate },
    Case { name: "ray_march.march", run: ray_march::march },
    Case { name: "ray_march.glue", run: ray_march::glue },
    Case { name: "ray_march.truncate", run: ray_march::truncate },
    Case { name: "ray_march.reuse_sources", run: ray_march::reuse_sources },
    Case { name: "ray_march.march_resume", run: ray_march::resume },
    Case { name: "occupancy.sample", run: occupancy::sample },
    Case { name: "occupancy.update", run: occupancy::update },
    Case { name: "occupancy.bitfield", run: occupancy::bitfield },
    Case { name: "occupancy.pool", run: occupancy::pool },
    Case { name: "occupancy.mip", run: occupancy::mip },
];

/// The cases that build kernels with float atomics (`atomic<f32>` adds):
/// the hash-grid backward, the MLP weight gradients, the loss and the
/// reduction, directly or inside a composite (the forward cases too: a hash
/// grid or MLP builds its backward kernels with it, and on a lowered device
/// its forward entry points come from the lowered module as well, naga's
/// WGSL of it on wgpu). On Vulkan and wgpu they run a
/// second time with the float atomics lowered to compare-exchange loops
/// ([`lowered_variant`]), within the same bounds. Checked against what the
/// cases really build by `float_atomic_cases_are_the_ones_that_build_them`
/// (tests/conformance.rs).
pub const FLOAT_ATOMIC_CASES: &[&str] = &[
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

pub fn case(name: &str) -> Option<&'static Case> {
    CASES.iter().find(|c| c.name == name)
}

/// The backend column of a device's rows: the backend, with `+cas` where a
/// Vulkan or wgpu device runs its float atomics as compare-exchange loops
/// (kernelgen's lowering), so those rows read beside the native ones.
pub fn backend_label(device: &dyn Device) -> String {
    let backend = device.info().backend;
    let lowered = matches!(backend, BackendKind::Vulkan | BackendKind::Wgpu)
        && device.float_atomics() == FloatAtomics::Emulated;
    if lowered {
        format!("{backend}+cas")
    } else {
        backend.to_string()
    }
}

/// The same device opened with its float atomics lowered to compare-exchange
/// loops, where `device` is a Vulkan or wgpu device running them natively:
/// `None` where there is no second variant to check (other backends; a
/// device that already emulates them runs the lowering in its own rows).
pub fn lowered_variant(device: &dyn Device) -> Option<Result<Arc<dyn Device>, yamata::Error>> {
    let info = device.info();
    if !matches!(info.backend, BackendKind::Vulkan | BackendKind::Wgpu) || device.float_atomics() != FloatAtomics::Native {
        return None;
    }
    let opened = yamata::probe_with(info.backend, FloatAtomicsPolicy::Emulated).and_then(|list| {
        list.into_iter().find(|d| d.info().name == info.name).ok_or_else(|| yamata::Error::NoDevice {
            backend: info.backend,
            reason: format!("`{}` is not listed when opened with float atomics emulated", info.name),
        })
    });
    Some(opened)
}

/// Run one case on one device into table rows.
pub fn run_case(case: &Case, device: &dyn Device) -> Vec<Row> {
    let info = device.info();
    let (backend, dev) = (backend_label(device), info.name.clone());
    match (case.run)(device) {
        Ok(outcomes) => outcomes
            .iter()
            .map(|o| Row::from_comparison(&o.kernel, &backend, &dev, &o.comparison, &o.note))
            .collect(),
        Err(e) => vec![Row::failure(case.name, &backend, &dev, e.to_string())],
    }
}

/// Whether every backend is required (CI): a missing backend is then a failure.
pub fn every_backend_required() -> bool {
    yamata::ci::is_ci()
}

/// The first device of `backend` for the test `what`, or `None` after
/// printing why there is none; in CI (every backend required) a missing
/// backend is a failure instead.
pub fn device_or_skip(backend: BackendKind, what: &str) -> Option<Arc<dyn Device>> {
    device_or_skip_with(backend, yamata::FloatAtomicsPolicy::Auto, what)
}

/// [`device_or_skip`] with the devices opened under `policy` (e.g. float
/// atomics forced to the lowered kernels).
pub fn device_or_skip_with(backend: BackendKind, policy: yamata::FloatAtomicsPolicy, what: &str) -> Option<Arc<dyn Device>> {
    match yamata::probe_with(backend, policy) {
        Ok(devices) if !devices.is_empty() => Some(devices[0].clone()),
        other => {
            let why = other.err().map_or("no device".to_string(), |e| e.to_string());
            assert!(!every_backend_required(), "{backend} is required in CI but unavailable: {why}");
            eprintln!("skipping {what} on {backend}: {why}");
            None
        }
    }
}

/// Open the devices of `backends` (all when empty): the first device of each
/// backend, plus the reasons for those that have none.
pub fn open_devices(backends: &[BackendKind]) -> (Vec<Arc<dyn Device>>, Vec<Unavailable>) {
    let wanted: Vec<BackendKind> = if backends.is_empty() { BackendKind::ALL.to_vec() } else { backends.to_vec() };
    let mut devices = Vec::new();
    let mut unavailable = Vec::new();
    for backend in wanted {
        match yamata::probe(backend) {
            Ok(list) if !list.is_empty() => devices.push(list[0].clone()),
            Ok(_) => unavailable.push(Unavailable {
                backend: backend.to_string(),
                reason: "no device".into(),
                required: every_backend_required(),
            }),
            Err(e) => unavailable.push(Unavailable {
                backend: backend.to_string(),
                reason: e.to_string(),
                required: every_backend_required(),
            }),
        }
    }
    (devices, unavailable)
}

/// The whole suite over the given backends (all when empty).
pub fn run_all(backends: &[BackendKind], filter: Option<&str>) -> Report {
    let (devices, unavailable) = open_devices(backends);
    run_on(&devices, unavailable, filter)
}

/// The suite on the given devices, and the [`FLOAT_ATOMIC_CASES`] again on
/// the [`lowered_variant`] of each (rows `vulkan+cas`, `wgpu+cas` after the
/// native ones of the same case). A lowered variant that cannot be opened is
/// a failed row.
pub fn run_on(devices: &[Arc<dyn Device>], unavailable: Vec<Unavailable>, filter: Option<&str>) -> Report {
    let cases: Vec<&Case> = CASES.iter().filter(|c| filter.is_none_or(|f| c.name.contains(f))).collect();
    let mut lowered = Vec::new();
    let mut rows = Vec::new();
    if cases.iter().any(|c| FLOAT_ATOMIC_CASES.contains(&c.name)) {
        for d in devices {
            match lowered_variant(d.as_ref()) {
                None => {}
                Some(Ok(l)) => lowered.push(l),
                Some(Err(e)) => rows.push(Row::failure(
                    "float atomics lowered",
                    &format!("{}+cas", d.info().backend),
                    &d.info().name,
                    e.to_string(),
                )),
            }
        }
    }
    for case in cases {
        for d in devices {
            rows.extend(run_case(case, d.as_ref()));
        }
        if FLOAT_ATOMIC_CASES.contains(&case.name) {
            for d in &lowered {
                rows.extend(run_case(case, d.as_ref()));
            }
        }
    }
    Report { rows, unavailable }
}
