//! Run-time backend selection: `--backend auto|vulkan|wgpu|opencl|cpu`, or
//! the `YAMATA_BACKEND` environment variable.
//!
//! Drivers are loaded at run time, so a machine without one gets a clear
//! one-line reason per backend (naming the missing library and the package to
//! install), never a crash, and `auto` falls through to the next backend.
//! A backend this build leaves out (its cargo feature off) is named as "not
//! built in (cargo feature X)": `--backend X` is that one-line error, `auto`
//! skips it.

use std::sync::Arc;

use yamata_compute::{BackendKind, Device, DeviceType, Error, FloatAtomicsPolicy, Result};

/// What the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// The best device of any backend (see [`select`]).
    Auto,
    Only(BackendKind),
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            Ok(BackendChoice::Auto)
        } else {
            s.parse::<BackendKind>()
                .map(BackendChoice::Only)
                .map_err(|_| format!("unknown backend `{s}` (expected auto, vulkan, wgpu, opencl or cpu)"))
        }
    }
}

impl std::fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BackendChoice::Auto => f.write_str("auto"),
            BackendChoice::Only(b) => write!(f, "{b}"),
        }
    }
}

/// One backend's devices, or why it has none.
pub struct BackendStatus {
    pub backend: BackendKind,
    /// Whether this build includes the backend (its cargo feature).
    pub compiled_in: bool,
    pub devices: Result<Vec<Arc<dyn Device>>>,
}

/// The cargo feature that builds `backend` into the facade (and the CLI),
/// or `None` for the cpu backend, which is always built.
pub fn cargo_feature(backend: BackendKind) -> Option<&'static str> {
    match backend {
        BackendKind::Vulkan => Some("vulkan"),
        BackendKind::Wgpu => Some("wgpu"),
        BackendKind::OpenCl => Some("opencl"),
        BackendKind::Cpu => None,
    }
}

/// Why a backend this build leaves out has no devices, naming the feature
/// to build it with.
pub fn not_built_in_reason(backend: BackendKind) -> String {
    let feature = cargo_feature(backend).unwrap_or_else(|| backend.name());
    format!("not built in (cargo feature `{feature}`); rebuild with `cargo build --release --features {feature}`")
}

fn not_built_in(backend: BackendKind) -> Error {
    Error::NoDevice { backend, reason: not_built_in_reason(backend) }
}

/// Open every device of one backend (the float-atomics policy from
/// `YAMATA_FLOAT_ATOMICS`, see [`yamata_compute::FloatAtomicsPolicy`]).
pub fn probe(backend: BackendKind) -> Result<Vec<Arc<dyn Device>>> {
    match backend {
        BackendKind::Vulkan | BackendKind::Wgpu => probe_with(backend, FloatAtomicsPolicy::from_env()?),
        other => probe_with(other, FloatAtomicsPolicy::Auto),
    }
}

/// [`probe`] with an explicit float-atomics policy: `Emulated` opens Vulkan
/// and wgpu devices that run the compare-exchange lowering even where they
/// have float atomics (conformance rows and tests of that path). OpenCL
/// always emulates and the cpu reference never does, whatever the policy.
pub fn probe_with(backend: BackendKind, float_atomics: FloatAtomicsPolicy) -> Result<Vec<Arc<dyn Device>>> {
    let _ = float_atomics; // unused when neither Vulkan nor wgpu is built in
    match backend {
        #[cfg(feature = "vulkan")]
        BackendKind::Vulkan => yamata_backend_vulkan::devices_with(&yamata_backend_vulkan::InstanceOptions {
            float_atomics,
            ..yamata_backend_vulkan::InstanceOptions::from_env()?
        }),
        #[cfg(feature = "wgpu")]
        BackendKind::Wgpu => yamata_backend_wgpu::devices_with(float_atomics),
        #[cfg(feature = "opencl")]
        BackendKind::OpenCl => yamata_backend_opencl::devices(),
        BackendKind::Cpu => yamata_backend_cpu::devices(),
        #[allow(unreachable_patterns)]
        other => Err(not_built_in(other)),
    }
}

/// Whether a backend is compiled into this build.
pub fn compiled_in(backend: BackendKind) -> bool {
    match backend {
        BackendKind::Vulkan => cfg!(feature = "vulkan"),
        BackendKind::Wgpu => cfg!(feature = "wgpu"),
        BackendKind::OpenCl => cfg!(feature = "opencl"),
        BackendKind::Cpu => true,
    }
}

/// Every backend, in [`BackendKind::ALL`] order.
pub fn probe_all() -> Vec<BackendStatus> {
    BackendKind::ALL
        .into_iter()
        .map(|backend| BackendStatus { backend, compiled_in: compiled_in(backend), devices: probe(backend) })
        .collect()
}

/// How much `auto` prefers a device: real GPUs first (discrete, then
/// integrated), and on them Vulkan, then wgpu, then OpenCL; among devices
/// that run on the CPU (lavapipe, PoCL), OpenCL first: it was measured ~16x
/// faster than lavapipe on the same machine (docs/design.md, "Drivers and crates"). The
/// plain-Rust reference is the last resort.
fn preference(device: &dyn Device) -> u32 {
    let info = device.info();
    let kind = match info.device_type {
        DeviceType::DiscreteGpu => 400,
        DeviceType::IntegratedGpu => 300,
        DeviceType::VirtualGpu | DeviceType::Other => 200,
        DeviceType::Cpu => 100,
    };
    let api = match (info.backend, info.device_type == DeviceType::Cpu) {
        (BackendKind::Cpu, _) => return 0,
        (BackendKind::OpenCl, true) | (BackendKind::Vulkan, false) => 30,
        (BackendKind::Wgpu, _) => 20,
        (BackendKind::Vulkan, true) | (BackendKind::OpenCl, false) => 10,
    };
    kind + api
}

/// Pick a device. `Only(b)` gives b's first device or b's reason;
/// `Auto` gives the most preferred device over all backends, logging (at
/// info level) why each unavailable backend was skipped.
pub fn select(choice: BackendChoice) -> Result<Arc<dyn Device>> {
    match choice {
        BackendChoice::Only(backend) => {
            let devices = probe(backend)?;
            devices
                .into_iter()
                .next()
                .ok_or(Error::NoDevice { backend, reason: "the driver lists no device".into() })
        }
        BackendChoice::Auto => {
            let mut best: Option<Arc<dyn Device>> = None;
            for status in probe_all() {
                match status.devices {
                    Ok(devices) => {
                        for d in devices {
                            if best.as_ref().is_none_or(|b| preference(d.as_ref()) > preference(b.as_ref())) {
                                best = Some(d);
                            }
                        }
                    }
                    // Left out of this build: nothing to fall through from.
                    Err(_) if !status.compiled_in => {}
                    Err(e) => tracing::info!("auto: skipping {}: {e}", status.backend),
                }
            }
            best.ok_or(Error::NoDevice { backend: BackendKind::Cpu, reason: "no backend has a device".into() })
        }
    }
}

/// One line for the user when `auto` settled for a slow device on this
/// machine and a package would make it faster: the plain-Rust cpu
/// reference, or a CPU Vulkan driver (lavapipe), while OpenCL is missing.
/// `None` when the choice is already the fast one. Probes OpenCL again,
/// so call it once, after [`select`].
///
/// The gains are measured on the project's 2-core CI machine (`yamata
/// bench`, docs/design.md): PoCL moved 2.3x the cpu reference's training
/// samples per second, and made 16x lavapipe's training steps in 120 s.
pub fn advice(chosen: &dyn Device) -> Option<String> {
    let info = chosen.info();
    if info.device_type != DeviceType::Cpu {
        return None;
    }
    let opencl = if compiled_in(BackendKind::OpenCl) {
        match probe(BackendKind::OpenCl) {
            Ok(d) if !d.is_empty() => return None,
            Ok(_) => "OpenCL lists no device".to_string(),
            Err(e) => format!("OpenCL is unavailable: {e}"),
        }
    } else {
        format!("OpenCL is {}", not_built_in_reason(BackendKind::OpenCl))
    };
    match info.backend {
        BackendKind::Cpu => Some(format!(
            "running on the plain-Rust cpu reference, the slowest backend ({opencl}); OpenCL (PoCL) on these cores trains about 2-3x faster"
        )),
        BackendKind::Vulkan | BackendKind::Wgpu => Some(format!(
            "running on {} through {}, a CPU Vulkan driver ({opencl}); OpenCL (PoCL) on these cores makes about 16x the training steps",
            info.name, info.backend
        )),
        BackendKind::OpenCl => None,
    }
}
