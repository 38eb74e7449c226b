//! The Khronos validation layer, when asked for: its messages go to
//! `tracing`, and its errors are counted so tests can assert there were none.
//!
//! The count is process-wide because the layer reports through one C
//! callback; tests run every Vulkan call with validation on and check
//! [`validation_error_count`] stays at zero.

use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use ash::vk;

/// The layer's name as the loader lists it.
pub(crate) const LAYER_NAME: &CStr = c"VK_LAYER_KHRONOS_validation";

static ERRORS: AtomicU64 = AtomicU64::new(0);
static ACTIVE: AtomicBool = AtomicBool::new(false);

/// Validation errors reported so far in this process, by every instance
/// created with validation on.
pub fn validation_error_count() -> u64 {
    ERRORS.load(Ordering::Relaxed)
}

/// Whether some instance in this process has run with the validation layer
/// enabled (so a zero [`validation_error_count`] means something).
pub fn validation_layer_active() -> bool {
    ACTIVE.load(Ordering::Relaxed)
}

pub(crate) fn mark_active() {
    ACTIVE.store(true, Ordering::Relaxed);
}

/// What the messenger listens to: warnings and errors of every type (info
/// and verbose are the loader chatting).
pub(crate) fn messenger_info() -> vk::DebugUtilsMessengerCreateInfoEXT<'static> {
    vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(on_message))
}

/// Called by the layer on any thread. It must not unwind into C, and nothing
/// here can panic: the strings are read with checked conversions.
unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes a valid callback-data struct (or null) that
    // lives for the duration of the call.
    let (id, message) = match unsafe { data.as_ref() } {
        Some(d) => (
            unsafe { d.message_id_name_as_c_str() }
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            unsafe { d.message_as_c_str() }
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        ),
        None => (String::new(), String::new()),
    };
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        ERRORS.fetch_add(1, Ordering::Relaxed);
        tracing::error!(target: "yamata::vulkan::validation", ?types, id, "{message}");
    } else {
        tracing::warn!(target: "yamata::vulkan::validation", ?types, id, "{message}");
    }
    // VK_FALSE: never abort the call that triggered the message.
    vk::FALSE
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use ash::vk;

    use crate::context::DeviceContext;
    use crate::instance::{Instance, InstanceOptions};
    use crate::physical::PhysicalDevice;

    /// The counter really counts: a deliberate misuse (a buffer with no
    /// usage flags, VUID-VkBufferCreateInfo-usage-requiredbitmask) must be
    /// reported. Without this, "zero errors" in the other tests could mean
    /// the messenger was never wired up.
    #[test]
    fn a_deliberate_misuse_is_counted() {
        let options = InstanceOptions {
            validation: true,
            library: None,
            ..InstanceOptions::default()
        };
        let ci = yamata_compute::ci::is_ci();
        let instance = match Instance::new(&options) {
            Ok(i) => i,
            Err(e) if ci => panic!("CI and no Vulkan: {e}"),
            Err(_) => {
                eprintln!("skipping: no Vulkan");
                return;
            }
        };
        if !super::validation_layer_active() {
            assert!(!ci, "CI and the validation layer is not installed: the misuse cannot be caught");
            eprintln!("skipping: validation layer not installed");
            return;
        }
        let instance = Arc::new(instance);
        // SAFETY: valid instance.
        let handles = unsafe { instance.instance.enumerate_physical_devices() }.unwrap_or_default();
        let Some(physical) = handles
            .into_iter()
            .find_map(|h| PhysicalDevice::probe(&instance, h).ok())
        else {
            eprintln!("skipping: no usable device");
            return;
        };
        let ctx = DeviceContext::new(Arc::clone(&instance), physical).expect("device");
        let before = super::validation_error_count();
        let info = vk::BufferCreateInfo::default()
            .size(16)
            .usage(vk::BufferUsageFlags::empty());
        // SAFETY: deliberately invalid usage flags; the layer reports it and
        // the CPU driver used in tests creates the buffer anyway.
        if let Ok(buffer) = unsafe { ctx.device.create_buffer(&info, None) } {
            // SAFETY: unused buffer of this device.
            unsafe { ctx.device.destroy_buffer(buffer, None) };
        }
        assert!(
            super::validation_error_count() > before,
            "the misuse was not reported"
        );
    }
}
