//! What one physical device can do, asked of the driver once: the honest
//! [`Capabilities`], the queue family to use, and the features and
//! extensions to enable on the logical device.

use std::ffi::CStr;

use ash::vk;
use yamata_compute::{BackendKind, Capabilities, DeviceInfo, DeviceType};

use crate::instance::{has_name, version_string, Instance, MIN_API};

/// Optional features this backend turns on where the device has them.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct OptionalFeatures {
    /// `shaderFloat16` (VkPhysicalDeviceShaderFloat16Int8Features).
    pub shader_float16: bool,
    /// 16-bit storage buffer access, so f16 arrays can live in storage buffers.
    pub storage_buffer_16bit: bool,
    /// VK_EXT_shader_atomic_float's `shaderBufferFloat32Atomics` (load,
    /// store, exchange) and `shaderBufferFloat32AtomicAdd`, both: the
    /// kernels add to `atomic<f32>` and store to it (the MLP's own
    /// gradient slices). Without them the kernels' float atomics are
    /// lowered to compare-exchange loops on the bits.
    pub buffer_float32_atomics: bool,
}

/// A usable physical device and everything the logical device needs.
pub(crate) struct PhysicalDevice {
    pub handle: vk::PhysicalDevice,
    pub queue_family: u32,
    pub timestamp_valid_bits: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period: f32,
    pub min_uniform_offset_alignment: u64,
    pub max_uniform_range: u64,
    pub features: OptionalFeatures,
    /// Device extensions to enable (all present on the device).
    pub extensions: Vec<&'static CStr>,
    pub info: DeviceInfo,
}

impl PhysicalDevice {
    /// Probe `handle`; `Err` says why the device is not usable.
    pub(crate) fn probe(
        instance: &Instance,
        handle: vk::PhysicalDevice,
    ) -> std::result::Result<Self, String> {
        let vki = &instance.instance;
        // SAFETY: `handle` was enumerated from this instance.
        let props = unsafe { vki.get_physical_device_properties(handle) };
        let name = props
            .device_name_as_c_str()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|_| "unnamed Vulkan device".into());
        let api_version = props.api_version.min(instance.api_version);
        if api_version < MIN_API {
            return Err(format!(
                "`{name}` supports Vulkan {} only; 1.1 is needed",
                version_string(props.api_version)
            ));
        }

        // SAFETY: as above.
        let families = unsafe { vki.get_physical_device_queue_family_properties(handle) };
        let (queue_family, family) = choose_queue_family(&families)
            .ok_or_else(|| format!("`{name}` has no compute queue"))?;

        // SAFETY: as above.
        let extensions = unsafe { vki.enumerate_device_extension_properties(handle) }
            .map_err(|e| format!("`{name}`: listing extensions failed: {e}"))?;
        let has_ext = |n: &CStr| extensions.iter().any(|e| has_name(e, n));
        let core_1_2 = api_version >= vk::API_VERSION_1_2;
        let has_float16_struct = core_1_2 || has_ext(ash::khr::shader_float16_int8::NAME);
        let has_driver_props = core_1_2 || has_ext(ash::khr::driver_properties::NAME);
        let has_atomic_float = has_ext(ash::ext::shader_atomic_float::NAME);
        let cooperative_matrix = has_ext(ash::khr::cooperative_matrix::NAME);

        // Properties that need the 1.1 query.
        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut maintenance3 = vk::PhysicalDeviceMaintenance3Properties::default();
        let mut driver_props = vk::PhysicalDeviceDriverProperties::default();
        {
            let mut props2 = vk::PhysicalDeviceProperties2::default()
                .push_next(&mut subgroup)
                .push_next(&mut maintenance3);
            if has_driver_props {
                props2 = props2.push_next(&mut driver_props);
            }
            // SAFETY: the chain holds only structs the device's version or extensions define.
            unsafe { vki.get_physical_device_properties2(handle, &mut props2) };
        }

        let mut float16 = vk::PhysicalDeviceShaderFloat16Int8Features::default();
        let mut storage16 = vk::PhysicalDevice16BitStorageFeatures::default();
        let mut atomic_float = vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default();
        {
            let mut features2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut storage16);
            if has_float16_struct {
                features2 = features2.push_next(&mut float16);
            }
            if has_atomic_float {
                features2 = features2.push_next(&mut atomic_float);
            }
            // SAFETY: as above.
            unsafe { vki.get_physical_device_features2(handle, &mut features2) };
        }
        let features = OptionalFeatures {
            shader_float16: has_float16_struct && float16.shader_float16 == vk::TRUE,
            storage_buffer_16bit: storage16.storage_buffer16_bit_access == vk::TRUE,
            buffer_float32_atomics: has_atomic_float
                && atomic_float.shader_buffer_float32_atomics == vk::TRUE
                && atomic_float.shader_buffer_float32_atomic_add == vk::TRUE,
        };
        let mut enable: Vec<&'static CStr> = Vec::new();
        if features.buffer_float32_atomics {
            enable.push(ash::ext::shader_atomic_float::NAME);
        }
        if features.shader_float16 && !core_1_2 {
            enable.push(ash::khr::shader_float16_int8::NAME);
        }

        let limits = &props.limits;
        let subgroup_size = (subgroup.subgroup_size > 0
            && subgroup
                .supported_stages
                .contains(vk::ShaderStageFlags::COMPUTE))
        .then_some(subgroup.subgroup_size);
        // Timestamps are per queue family: zero valid bits means none.
        let timestamps = family.timestamp_valid_bits > 0 && limits.timestamp_period > 0.0;
        // One storage binding sees at most maxStorageBufferRange bytes, and
        // one allocation is at most maxMemoryAllocationSize.
        let max_buffer_bytes = u64::from(limits.max_storage_buffer_range)
            .min(maintenance3.max_memory_allocation_size.max(1));

        let driver = if has_driver_props {
            let dname = driver_props
                .driver_name_as_c_str()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let dinfo = driver_props
                .driver_info_as_c_str()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            format!(
                "{dname} {dinfo}, Vulkan {}",
                version_string(props.api_version)
            )
        } else {
            format!(
                "driver version {:#x}, Vulkan {}",
                props.driver_version,
                version_string(props.api_version)
            )
        };

        let info = DeviceInfo {
            backend: BackendKind::Vulkan,
            name,
            device_type: device_type(props.device_type),
            driver,
            caps: Capabilities {
                subgroup_size,
                max_workgroup_invocations: limits.max_compute_work_group_invocations,
                max_workgroup_size: limits.max_compute_work_group_size,
                max_workgroups: limits.max_compute_work_group_count,
                shared_memory_bytes: u64::from(limits.max_compute_shared_memory_size),
                max_buffer_bytes,
                float_atomics: features.buffer_float32_atomics,
                f16: features.shader_float16,
                cooperative_matrix,
                timestamps,
            },
        };
        Ok(Self {
            handle,
            queue_family,
            timestamp_valid_bits: family.timestamp_valid_bits,
            timestamp_period: limits.timestamp_period,
            min_uniform_offset_alignment: limits.min_uniform_buffer_offset_alignment.max(1),
            max_uniform_range: u64::from(limits.max_uniform_buffer_range),
            features,
            extensions: enable,
            info,
        })
    }
}

/// A compute-capable family; among those, one with timestamps, then the
/// one with the fewest other abilities (a dedicated compute queue, where
/// there is one, does not share the hardware queue with graphics).
fn choose_queue_family(
    families: &[vk::QueueFamilyProperties],
) -> Option<(u32, vk::QueueFamilyProperties)> {
    families
        .iter()
        .enumerate()
        .filter(|(_, f)| f.queue_flags.contains(vk::QueueFlags::COMPUTE) && f.queue_count > 0)
        .min_by_key(|(_, f)| {
            let no_timestamps = f.timestamp_valid_bits == 0;
            let extra = f.queue_flags.contains(vk::QueueFlags::GRAPHICS);
            (no_timestamps, extra)
        })
        .and_then(|(i, f)| Some((u32::try_from(i).ok()?, *f)))
}

fn device_type(t: vk::PhysicalDeviceType) -> DeviceType {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => DeviceType::DiscreteGpu,
        vk::PhysicalDeviceType::INTEGRATED_GPU => DeviceType::IntegratedGpu,
        vk::PhysicalDeviceType::VIRTUAL_GPU => DeviceType::VirtualGpu,
        vk::PhysicalDeviceType::CPU => DeviceType::Cpu,
        _ => DeviceType::Other,
    }
}
