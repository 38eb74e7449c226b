//! The logical device and its memory allocator: what every buffer and
//! kernel of one device holds on to.
//!
//! Ownership is by `Arc`: buffers, kernels and the [`crate::device::VulkanHal`]
//! each hold the context, so the `VkDevice` is destroyed only after the last
//! object made from it, and the instance (held here) after the device.

use std::sync::{Arc, Mutex, MutexGuard};

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use gpu_allocator::{AllocationSizes, AllocatorDebugSettings};
use yamata_compute::Result;

use crate::error::{driver, driver_msg};
use crate::instance::Instance;
use crate::physical::PhysicalDevice;

pub(crate) struct DeviceContext {
    pub device: ash::Device,
    pub physical: PhysicalDevice,
    /// `None` only while dropping: it must go before the device.
    allocator: Mutex<Option<Allocator>>,
    /// Held so the instance is destroyed after the device (fields drop
    /// after `Drop::drop` has destroyed the device).
    _instance: Arc<Instance>,
}

impl DeviceContext {
    pub(crate) fn new(instance: Arc<Instance>, physical: PhysicalDevice) -> Result<Self> {
        let vki = &instance.instance;
        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(physical.queue_family)
            .queue_priorities(&priorities)];
        let extensions: Vec<_> = physical.extensions.iter().map(|e| e.as_ptr()).collect();

        // Enable exactly the optional features the probe found.
        let f = physical.features;
        let mut float16 =
            vk::PhysicalDeviceShaderFloat16Int8Features::default().shader_float16(f.shader_float16);
        let mut storage16 = vk::PhysicalDevice16BitStorageFeatures::default()
            .storage_buffer16_bit_access(f.storage_buffer_16bit);
        let mut atomic_float = vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT::default()
            .shader_buffer_float32_atomics(f.buffer_float32_atomics)
            .shader_buffer_float32_atomic_add(f.buffer_float32_atomics);
        let mut features2 = vk::PhysicalDeviceFeatures2::default();
        if f.shader_float16 {
            features2 = features2.push_next(&mut float16);
        }
        if f.storage_buffer_16bit {
            features2 = features2.push_next(&mut storage16);
        }
        if f.buffer_float32_atomics {
            features2 = features2.push_next(&mut atomic_float);
        }
        let create = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&extensions)
            .push_next(&mut features2);
        // SAFETY: the physical device belongs to this instance; every
        // extension and feature enabled was reported present by it.
        let device = unsafe { vki.create_device(physical.handle, &create, None) }
            .map_err(|e| driver("vkCreateDevice", e))?;

        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: vki.clone(),
            device: device.clone(),
            physical_device: physical.handle,
            debug_settings: AllocatorDebugSettings::default(),
            buffer_device_address: false,
            // Smaller blocks than the 256 MiB default: the CPU drivers this
            // is tested on back device memory with host memory.
            allocation_sizes: AllocationSizes::new(64 << 20, 16 << 20),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: nothing was created from the device yet.
                unsafe { device.destroy_device(None) };
                return Err(driver_msg(format!("creating the memory allocator: {e}")));
            }
        };
        Ok(Self {
            device,
            physical,
            allocator: Mutex::new(Some(allocator)),
            _instance: instance,
        })
    }

    /// The allocator, for one allocation or free.
    pub(crate) fn allocator(&self) -> MutexGuard<'_, Option<Allocator>> {
        lock(&self.allocator)
    }

    pub(crate) fn name(&self) -> &str {
        &self.physical.info.name
    }

    /// The one queue this backend uses. Callers serialise access (the
    /// submission context's lock).
    pub(crate) fn queue(&self) -> vk::Queue {
        // SAFETY: queue 0 of this family was requested at device creation.
        unsafe { self.device.get_device_queue(self.physical.queue_family, 0) }
    }
}

impl Drop for DeviceContext {
    fn drop(&mut self) {
        // SAFETY: the last buffer, kernel and submission context holding this
        // context are gone, so no object of the device is left but the
        // allocator's memory blocks, which it frees when dropped.
        unsafe {
            let _ = self.device.device_wait_idle();
            drop(lock(&self.allocator).take());
            self.device.destroy_device(None);
        }
    }
}

/// A mutex's contents even if another thread panicked holding it: every
/// critical section here leaves its data consistent before anything that can fail.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}
