//! The Vulkan backend, through `ash` with a run-time loaded `libvulkan`.
//!
//! Kernels arrive as SPIR-V from `kernelgen` (one WGSL source for every
//! backend; on a device without `shaderBufferFloat32AtomicAdd`, or with
//! `YAMATA_FLOAT_ATOMICS=emulated`, from its float-atomic lowering); memory comes from `gpu-allocator`; every [`Device::submit`] is
//! one command buffer with a full barrier between commands, waited on with a
//! fence.
//!
//! The data path of one call, by module:
//! - [`instance`]: load `libvulkan.so.1` (or `YAMATA_VULKAN_LIBRARY`), create
//!   the instance, optionally with the validation layer ([`validation`]);
//! - `physical`: probe each physical device for honest capabilities;
//! - `context`: the logical device, its queue and its memory allocator;
//! - `memory`: buffers; `pipeline`: kernels; `submission`: recording and
//!   running command buffers; `device`: the `hal::Device` impl tying them
//!   together, which `devices` wraps in a `CoreDevice` (validation, device
//!   ownership, the kernel cache and timestamp reports live there).
//!
//! [`Device::submit`]: yamata_compute::Device::submit

mod context;
mod device;
mod error;
pub mod instance;
mod memory;
mod physical;
mod pipeline;
mod submission;
pub mod validation;

use std::sync::Arc;

use yamata_compute::{BackendKind, Error, Result};

pub use device::{VulkanDevice, VulkanHal};
pub use instance::InstanceOptions;
pub use memory::VulkanBuffer;
pub use pipeline::VulkanKernel;
pub use validation::{validation_error_count, validation_layer_active};

/// Every usable Vulkan device (one per physical device with a compute
/// queue and Vulkan >= 1.1), with options from the environment
/// ([`InstanceOptions::from_env`]).
pub fn devices() -> Result<Vec<Arc<dyn yamata_compute::Device>>> {
    devices_with(&InstanceOptions::from_env()?)
}

/// [`devices`] with explicit options.
pub fn devices_with(options: &InstanceOptions) -> Result<Vec<Arc<dyn yamata_compute::Device>>> {
    let instance = Arc::new(instance::Instance::new(options)?);
    // SAFETY: a valid instance.
    let handles =
        unsafe { instance.instance.enumerate_physical_devices() }.map_err(|e| Error::NoDevice {
            backend: BackendKind::Vulkan,
            reason: format!("vkEnumeratePhysicalDevices: {e}"),
        })?;
    let mut devices: Vec<Arc<dyn yamata_compute::Device>> = Vec::new();
    let mut skipped = Vec::new();
    for handle in handles {
        let made = physical::PhysicalDevice::probe(&instance, handle).and_then(|physical| {
            let name = physical.info.name.clone();
            VulkanHal::new(Arc::clone(&instance), physical, options.float_atomics).map_err(|e| format!("`{name}`: {e}"))
        });
        match made {
            Ok(device) => {
                let info = yamata_compute::hal::Device::info(&device);
                let float_atomics = yamata_compute::hal::Device::float_atomics(&device);
                tracing::info!(name = %info.name, driver = %info.driver, caps = ?info.caps, %float_atomics, "Vulkan device");
                devices.push(Arc::new(VulkanDevice::new(device)));
            }
            Err(reason) => {
                tracing::info!("skipping a Vulkan device: {reason}");
                skipped.push(reason);
            }
        }
    }
    if devices.is_empty() {
        return Err(Error::NoDevice {
            backend: BackendKind::Vulkan,
            reason: if skipped.is_empty() {
                "the loader lists no physical devices".into()
            } else {
                skipped.join("; ")
            },
        });
    }
    Ok(devices)
}
