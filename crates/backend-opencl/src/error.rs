//! Turning OpenCL status codes into `yamata_compute::Error`.
//!
//! cl3 (with its default `dynamic` feature) opens `libOpenCL.so.1` with
//! dlopen on the first call. If that fails, every cl3 function returns
//! `Err(DLOPEN_RUNTIME_LOAD_FAILED)` instead of panicking, and
//! `cl3::load_library()` keeps the loader's own error; so a missing library
//! is an ordinary error value here and needs no `catch_unwind`.

use cl3::error_codes::{
    error_text, CL_INVALID_BUFFER_SIZE, CL_MEM_OBJECT_ALLOCATION_FAILURE, CL_OUT_OF_HOST_MEMORY,
    CL_OUT_OF_RESOURCES, CL_PLATFORM_NOT_FOUND_KHR, DLOPEN_FUNCTION_NOT_AVAILABLE,
    DLOPEN_RUNTIME_LOAD_FAILED,
};
use cl3::types::cl_int;
use yamata_compute::{BackendKind, Error};

/// The library cl3 opens (its default name on Linux).
pub(crate) const LIBRARY: &str = "libOpenCL.so.1";
/// Debian packages that provide the ICD loader and the CPU driver.
pub(crate) const LIBRARY_PACKAGES: &str = "ocl-icd-libopencl1 pocl-opencl-icd";
/// Debian package of an OpenCL driver (ICD) for this machine's CPU.
pub(crate) const DRIVER_PACKAGE: &str = "pocl-opencl-icd";

/// `libOpenCL.so.1` could not be opened; `detail` is the loader's reason.
pub(crate) fn missing_library(detail: String) -> Error {
    Error::MissingDriver {
        backend: BackendKind::OpenCl,
        what: LIBRARY.into(),
        package: LIBRARY_PACKAGES.into(),
        detail,
    }
}

/// The loader's reason for not opening the library, if it did not.
pub(crate) fn library_load_failure() -> Option<String> {
    match cl3::load_library() {
        Ok(_) => None,
        Err(e) => Some(e.to_string()),
    }
}

/// The library loaded but no platform or device is usable.
pub(crate) fn no_device(reason: impl Into<String>) -> Error {
    let reason = reason.into();
    Error::NoDevice {
        backend: BackendKind::OpenCl,
        reason: format!(
            "{reason}; install an OpenCL driver (ICD), e.g. `apt-get install {DRIVER_PACKAGE}`"
        ),
    }
}

/// `NAME (code)` for messages.
pub(crate) fn code_name(code: cl_int) -> String {
    format!("{} ({code})", error_text(code))
}

/// A failed OpenCL call `call` (the C function's name, for the message).
pub(crate) fn cl_error(call: &str, code: cl_int) -> Error {
    match code {
        DLOPEN_RUNTIME_LOAD_FAILED => missing_library(
            library_load_failure().unwrap_or_else(|| format!("{call}: dlopen failed")),
        ),
        DLOPEN_FUNCTION_NOT_AVAILABLE => Error::Driver {
            backend: BackendKind::OpenCl,
            message: format!(
                "the loaded {LIBRARY} has no `{call}` (an OpenCL 1.2 loader is needed)"
            ),
        },
        CL_PLATFORM_NOT_FOUND_KHR => no_device(format!("{call}: no OpenCL platform is installed")),
        _ => Error::Driver {
            backend: BackendKind::OpenCl,
            message: format!("{call} failed: {}", code_name(code)),
        },
    }
}

/// Codes that mean "the device (or host) ran out of memory".
pub(crate) fn is_out_of_memory(code: cl_int) -> bool {
    matches!(
        code,
        CL_MEM_OBJECT_ALLOCATION_FAILURE
            | CL_OUT_OF_RESOURCES
            | CL_OUT_OF_HOST_MEMORY
            | CL_INVALID_BUFFER_SIZE
    )
}

/// `call`'s error as a `Result`, for `?`.
pub(crate) trait ClResultExt<T> {
    fn cl(self, call: &str) -> yamata_compute::Result<T>;
}

impl<T> ClResultExt<T> for Result<T, cl_int> {
    fn cl(self, call: &str) -> yamata_compute::Result<T> {
        self.map_err(|code| cl_error(call, code))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The library cannot be hidden from a running process (cl3's
    // OPENCL_DYLIB_PATH only adds candidates before `libOpenCL.so.1`), so the
    // mapping of cl3's "dlopen failed" code is checked directly.
    #[test]
    fn dlopen_failure_is_missing_driver() {
        match cl_error("clGetPlatformIDs", DLOPEN_RUNTIME_LOAD_FAILED) {
            Error::MissingDriver { what, package, .. } => {
                assert_eq!(what, "libOpenCL.so.1");
                assert_eq!(package, "ocl-icd-libopencl1 pocl-opencl-icd");
            }
            other => panic!("expected MissingDriver, got {other:?}"),
        }
    }

    #[test]
    fn no_platform_is_no_device_naming_the_package() {
        match cl_error("clGetPlatformIDs", CL_PLATFORM_NOT_FOUND_KHR) {
            Error::NoDevice { reason, .. } => {
                assert!(reason.contains("pocl-opencl-icd"), "{reason}")
            }
            other => panic!("expected NoDevice, got {other:?}"),
        }
    }

    #[test]
    fn other_codes_name_the_call_and_code() {
        let e = cl_error("clFinish", -5).to_string();
        assert!(
            e.contains("clFinish") && e.contains("CL_OUT_OF_RESOURCES"),
            "{e}"
        );
    }
}
