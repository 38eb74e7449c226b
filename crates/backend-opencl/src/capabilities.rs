//! What an OpenCL device can do, read from `clGetDeviceInfo`.

use cl3::command_queue::CL_QUEUE_PROFILING_ENABLE;
use cl3::device::{
    CL_DEVICE_EXTENSIONS, CL_DEVICE_HOST_UNIFIED_MEMORY, CL_DEVICE_LOCAL_MEM_SIZE,
    CL_DEVICE_MAX_MEM_ALLOC_SIZE, CL_DEVICE_MAX_WORK_GROUP_SIZE, CL_DEVICE_MAX_WORK_ITEM_SIZES,
    CL_DEVICE_NAME, CL_DEVICE_OPENCL_C_VERSION, CL_DEVICE_QUEUE_ON_HOST_PROPERTIES, CL_DEVICE_TYPE,
    CL_DEVICE_TYPE_CPU, CL_DEVICE_TYPE_GPU, CL_DEVICE_VERSION, CL_DRIVER_VERSION,
};
use cl3::platform::{CL_PLATFORM_NAME, CL_PLATFORM_VERSION};
use cl3::types::{cl_device_id, cl_platform_id};
use yamata_compute::{BackendKind, Capabilities, DeviceInfo, DeviceType, Result};

use crate::query::{
    device_bytes, device_string, device_unsigned, platform_string, sizes, version_after,
};

/// The device's [`DeviceInfo`], or (inner `Err`) why it cannot run this
/// backend's kernels.
pub(crate) fn describe(
    platform: cl_platform_id,
    device: cl_device_id,
) -> Result<std::result::Result<DeviceInfo, String>> {
    let name = device_string(device, CL_DEVICE_NAME, "CL_DEVICE_NAME")?;
    // The generated kernels are OpenCL C 1.2 and Fill needs the 1.2 API.
    let api = device_string(device, CL_DEVICE_VERSION, "CL_DEVICE_VERSION")?;
    let lang = device_string(
        device,
        CL_DEVICE_OPENCL_C_VERSION,
        "CL_DEVICE_OPENCL_C_VERSION",
    )?;
    let api_ok = version_after(&api, "OpenCL").is_some_and(|v| v >= (1, 2));
    let lang_ok = version_after(&lang, "OpenCL C").is_some_and(|v| v >= (1, 2));
    if !api_ok || !lang_ok {
        return Ok(Err(format!(
            "`{name}` offers `{api}` / `{lang}`; OpenCL 1.2 and OpenCL C 1.2 are needed"
        )));
    }

    let kind = device_unsigned(device, CL_DEVICE_TYPE, "CL_DEVICE_TYPE")?;
    let device_type = if kind & CL_DEVICE_TYPE_GPU != 0 {
        // OpenCL does not say "integrated"; memory shared with the host is
        // the tell (deprecated in 2.0 but still answered). If a driver does
        // not answer, a GPU is taken to be discrete.
        match device_unsigned(
            device,
            CL_DEVICE_HOST_UNIFIED_MEMORY,
            "CL_DEVICE_HOST_UNIFIED_MEMORY",
        ) {
            Ok(v) if v != 0 => DeviceType::IntegratedGpu,
            _ => DeviceType::DiscreteGpu,
        }
    } else if kind & CL_DEVICE_TYPE_CPU != 0 {
        DeviceType::Cpu
    } else {
        // CL_DEVICE_TYPE_ACCELERATOR, CL_DEVICE_TYPE_CUSTOM.
        DeviceType::Other
    };

    let item_sizes = sizes(
        "CL_DEVICE_MAX_WORK_ITEM_SIZES",
        &device_bytes(
            device,
            CL_DEVICE_MAX_WORK_ITEM_SIZES,
            "CL_DEVICE_MAX_WORK_ITEM_SIZES",
        )?,
    )?;
    let mut max_workgroup_size = [1u32; 3];
    for (slot, &v) in max_workgroup_size.iter_mut().zip(&item_sizes) {
        *slot = clamp_u32(v);
    }
    let max_workgroup_invocations = clamp_u32(device_unsigned(
        device,
        CL_DEVICE_MAX_WORK_GROUP_SIZE,
        "CL_DEVICE_MAX_WORK_GROUP_SIZE",
    )?);
    let shared_memory_bytes =
        device_unsigned(device, CL_DEVICE_LOCAL_MEM_SIZE, "CL_DEVICE_LOCAL_MEM_SIZE")?;
    let max_buffer_bytes = device_unsigned(
        device,
        CL_DEVICE_MAX_MEM_ALLOC_SIZE,
        "CL_DEVICE_MAX_MEM_ALLOC_SIZE",
    )?;
    let extensions = device_string(device, CL_DEVICE_EXTENSIONS, "CL_DEVICE_EXTENSIONS")?;
    let f16 = extensions.split_whitespace().any(|e| e == "cl_khr_fp16");
    // Profiling is required of every OpenCL device, but ask rather than assume.
    let queue_properties = device_unsigned(
        device,
        CL_DEVICE_QUEUE_ON_HOST_PROPERTIES,
        "CL_DEVICE_QUEUE_ON_HOST_PROPERTIES",
    )?;
    let timestamps = queue_properties & CL_QUEUE_PROFILING_ENABLE != 0;

    let platform_name = platform_string(platform, CL_PLATFORM_NAME, "CL_PLATFORM_NAME")?;
    let platform_version = platform_string(platform, CL_PLATFORM_VERSION, "CL_PLATFORM_VERSION")?;
    let driver_version = device_string(device, CL_DRIVER_VERSION, "CL_DRIVER_VERSION")?;

    Ok(Ok(DeviceInfo {
        backend: BackendKind::OpenCl,
        name,
        device_type,
        driver: format!("{platform_name}: {platform_version}; driver {driver_version}; {lang}"),
        caps: Capabilities {
            // OpenCL C 1.2 has no subgroups (cl_khr_subgroups is 2.0+).
            subgroup_size: None,
            max_workgroup_invocations,
            max_workgroup_size,
            // OpenCL limits the global size (by size_t), not the number of
            // groups per axis; the global size is checked per launch.
            max_workgroups: [u32::MAX; 3],
            shared_memory_bytes,
            max_buffer_bytes,
            // OpenCL 1.2 has no float atomics. The OpenCL C writer emulates
            // f32 atomicAdd with a compare-exchange loop, so kernels that
            // use them still build on this backend.
            float_atomics: false,
            f16,
            cooperative_matrix: false,
            timestamps,
        },
    }))
}

fn clamp_u32(v: u64) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}
