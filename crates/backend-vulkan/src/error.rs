//! Turning Vulkan and allocator failures into `yamata_compute::Error`.
//!
//! Every `vk::Result` that is not success becomes a typed error here, so no
//! driver failure anywhere in the crate is an `unwrap`.

use ash::vk;
use yamata_compute::{BackendKind, Error};

/// A driver call failed: `what` names the call, for the message.
pub(crate) fn driver(what: &str, result: vk::Result) -> Error {
    Error::Driver {
        backend: BackendKind::Vulkan,
        message: format!("{what}: {result}"),
    }
}

/// A driver failure that is not tied to one `vk::Result`.
pub(crate) fn driver_msg(message: impl Into<String>) -> Error {
    Error::Driver {
        backend: BackendKind::Vulkan,
        message: message.into(),
    }
}

/// Allocating `bytes` failed with `result`: out-of-memory codes become
/// [`Error::OutOfMemory`], anything else a driver error.
pub(crate) fn alloc_failed(device: &str, bytes: u64, what: &str, result: vk::Result) -> Error {
    match result {
        vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => {
            Error::OutOfMemory {
                device: device.to_string(),
                bytes,
            }
        }
        other => driver(what, other),
    }
}

/// gpu-allocator's failures: out of memory is the caller's problem, the rest
/// (no compatible memory type, mapping failures) the driver's.
pub(crate) fn allocator_failed(
    device: &str,
    bytes: u64,
    error: gpu_allocator::AllocationError,
) -> Error {
    match error {
        gpu_allocator::AllocationError::OutOfMemory => Error::OutOfMemory {
            device: device.to_string(),
            bytes,
        },
        other => driver_msg(format!("allocating {bytes} bytes: {other}")),
    }
}
