//! Finding adapters, opening one device per adapter, and describing what it
//! can do as `yamata_compute::Capabilities`.

use std::sync::Arc;

use yamata_compute::{
    BackendKind, Capabilities, Device, DeviceInfo, DeviceType, Error, FloatAtomicsPolicy, Result,
};

use crate::device::{WgpuDevice, WgpuHal};

/// Features yamata uses when the adapter has them. None is required: a
/// device without one of them reports the capability as absent.
fn wanted_features() -> wgpu::Features {
    wgpu::Features::SHADER_FLOAT32_ATOMIC
        // Compute-pass timestamps (dispatches) ...
        | wgpu::Features::TIMESTAMP_QUERY
        // ... and `CommandEncoder::write_timestamp` (fills and copies).
        | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
        | wgpu::Features::SHADER_F16
        | wgpu::Features::SUBGROUP
        | wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX
}

/// Every adapter of every backend this wgpu build has (Vulkan, Metal, DX12:
/// whichever the platform offers), opened as a device if it runs compute,
/// with the float-atomics policy of `YAMATA_FLOAT_ATOMICS`.
pub fn devices() -> Result<Vec<Arc<dyn Device>>> {
    devices_with(FloatAtomicsPolicy::from_env()?)
}

/// [`devices`] with an explicit float-atomics policy.
pub fn devices_with(float_atomics: FloatAtomicsPolicy) -> Result<Vec<Arc<dyn Device>>> {
    Ok(open_all_with(float_atomics)?
        .into_iter()
        .map(|d| d as Arc<dyn Device>)
        .collect())
}

/// [`devices`], as the concrete type (for code that needs wgpu itself:
/// `device.hal().wgpu_device()`).
pub fn open_all() -> Result<Vec<Arc<WgpuDevice>>> {
    open_all_with(FloatAtomicsPolicy::from_env()?)
}

/// [`open_all`] with an explicit float-atomics policy.
pub fn open_all_with(float_atomics: FloatAtomicsPolicy) -> Result<Vec<Arc<WgpuDevice>>> {
    // Every compiled-in backend by default; `from_env` lets WGPU_BACKEND,
    // WGPU_VALIDATION and WGPU_DEBUG steer wgpu as documented upstream.
    if wgpu::Instance::enabled_backend_features().is_empty() {
        // `Instance::new` would panic.
        return Err(Error::NoDevice {
            backend: BackendKind::Wgpu,
            reason: "this build of wgpu has no backend for this platform".into(),
        });
    }
    let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    let backends = desc.backends;
    let instance = wgpu::Instance::new(desc);
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    if adapters.is_empty() {
        return Err(Error::NoDevice {
            backend: BackendKind::Wgpu,
            reason: format!(
                "wgpu found no adapter (backends tried: {}); install libvulkan1 \
                 mesa-vulkan-drivers (Vulkan; lavapipe runs on any CPU), or a GPU driver \
                 for Vulkan, Metal or DX12",
                backend_names(backends & wgpu::Instance::enabled_backend_features())
            ),
        });
    }
    let mut devices = Vec::new();
    let mut skipped = Vec::new();
    for adapter in adapters {
        let info = adapter.get_info();
        let label = format!("{} ({:?})", info.name, info.backend);
        if !adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
        {
            skipped.push(format!("{label}: no compute shaders"));
            continue;
        }
        match open(&adapter, float_atomics) {
            Ok(device) => devices.push(Arc::new(WgpuDevice::new(device))),
            Err(e) => {
                tracing::warn!("wgpu: skipping adapter {label}: {e}");
                skipped.push(format!("{label}: {e}"));
            }
        }
    }
    if devices.is_empty() {
        return Err(Error::NoDevice {
            backend: BackendKind::Wgpu,
            reason: format!("no adapter could run compute work: {}", skipped.join("; ")),
        });
    }
    Ok(devices)
}

fn backend_names(backends: wgpu::Backends) -> String {
    let names: Vec<String> = backends
        .iter_names()
        .map(|(name, _)| name.to_lowercase())
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

fn open(adapter: &wgpu::Adapter, float_atomics: FloatAtomicsPolicy) -> Result<WgpuHal> {
    let info = adapter.get_info();
    let features = adapter.features() & wanted_features();
    // The adapter's own limits, so kernels get the shared memory, buffer
    // sizes and workgroup counts the hardware has, not WebGPU's defaults.
    let limits = adapter.limits();
    let request = |features: wgpu::Features, limits: &wgpu::Limits| {
        let experimental = if features.intersects(wgpu::Features::all_experimental_mask()) {
            // SAFETY: the opt-in acknowledges that experimental wgpu APIs may
            // be buggy. The only one requested is cooperative matrices, and
            // nothing in yamata uses it (kernelgen's validator does not
            // accept cooperative-matrix WGSL): it is enabled so that
            // `Capabilities::cooperative_matrix` describes the device honestly.
            unsafe { wgpu::ExperimentalFeatures::enabled() }
        } else {
            wgpu::ExperimentalFeatures::disabled()
        };
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("yamata"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: experimental,
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
    };
    // An optional feature or limit the adapter advertises but cannot grant
    // must not cost the whole device: retry without features, then with
    // the limits every compute-capable adapter has.
    let attempts = [
        (features, limits.clone()),
        (wgpu::Features::empty(), limits),
        (wgpu::Features::empty(), wgpu::Limits::downlevel_defaults()),
    ];
    let mut failures = Vec::new();
    let mut opened = None;
    for (features, limits) in &attempts {
        match request(*features, limits) {
            Ok(pair) => {
                opened = Some(pair);
                break;
            }
            Err(e) => {
                tracing::warn!("wgpu: request_device on {} failed: {e}", info.name);
                failures.push(e.to_string());
            }
        }
    }
    let Some((device, queue)) = opened else {
        return Err(crate::errors::driver(format!(
            "request_device on {}: {}",
            info.name,
            failures.join("; ")
        )));
    };
    let granted = device.features();
    let limits = device.limits();
    let device_info = DeviceInfo {
        backend: BackendKind::Wgpu,
        name: info.name.clone(),
        device_type: match info.device_type {
            wgpu::DeviceType::DiscreteGpu => DeviceType::DiscreteGpu,
            wgpu::DeviceType::IntegratedGpu => DeviceType::IntegratedGpu,
            wgpu::DeviceType::VirtualGpu => DeviceType::VirtualGpu,
            wgpu::DeviceType::Cpu => DeviceType::Cpu,
            wgpu::DeviceType::Other => DeviceType::Other,
        },
        driver: format!("{} {} on {:?}", info.driver, info.driver_info, info.backend)
            .trim()
            .to_string(),
        caps: capabilities(&info, granted, &limits),
    };
    Ok(WgpuHal::new(device, queue, device_info, float_atomics))
}

/// Capabilities as granted to the device (not merely advertised).
fn capabilities(
    info: &wgpu::AdapterInfo,
    granted: wgpu::Features,
    limits: &wgpu::Limits,
) -> Capabilities {
    // wgpu reports a range [min, max] of subgroup widths (Vulkan subgroup
    // size control). Only a fixed width is a fact a kernel can rely on; a
    // range (e.g. AMD RDNA: 32..64) or the unknown default is reported as None.
    let subgroup_size = (granted.contains(wgpu::Features::SUBGROUP)
        && info.subgroup_min_size == info.subgroup_max_size)
        .then_some(info.subgroup_min_size);
    Capabilities {
        subgroup_size,
        max_workgroup_invocations: limits.max_compute_invocations_per_workgroup,
        max_workgroup_size: [
            limits.max_compute_workgroup_size_x,
            limits.max_compute_workgroup_size_y,
            limits.max_compute_workgroup_size_z,
        ],
        max_workgroups: [limits.max_compute_workgroups_per_dimension; 3],
        shared_memory_bytes: u64::from(limits.max_compute_workgroup_storage_size),
        // Every yamata buffer is bound as a storage buffer, so the binding
        // limit is the one that matters.
        max_buffer_bytes: limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size),
        float_atomics: granted.contains(wgpu::Features::SHADER_FLOAT32_ATOMIC),
        f16: granted.contains(wgpu::Features::SHADER_F16),
        cooperative_matrix: granted.contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX),
        timestamps: granted.contains(wgpu::Features::TIMESTAMP_QUERY),
    }
}
