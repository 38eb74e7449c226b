//! The OpenCL backend: OpenCL C from `kernelgen`, run through cl3 (the raw
//! layer of opencl3) with `libOpenCL.so.1` loaded at run time.
//!
//! - [`devices`] opens the library, and makes one [`OpenClDevice`] (a
//!   context and an in-order, profiling command queue, as an [`OpenClHal`]
//!   under the core's `CoreDevice`) per device of every platform. No
//!   library: `Error::MissingDriver`; no platform or device:
//!   `Error::NoDevice`.
//! - Kernels: `kernelgen` writes one OpenCL C 1.2 program per (family,
//!   specialization); it is built once (`-cl-std=CL1.2`, no fast-math) and
//!   each entry point's `__kernel` is made once (the core caches both).
//!   [`Programs`] builds OpenCL C written by hand the same way.
//! - A dispatch sets the `__kernel`'s arguments in the writer's order
//!   (`OpenClArg`: buffers, the parameter block by value, runtime array
//!   lengths) and enqueues an NDRange of `groups * workgroup_size`
//!   (src/submit.rs).
//!
//! Float atomics: OpenCL 1.2 has none; the writer emulates f32 `atomicAdd`
//! with a compare-exchange loop, so every kernel builds here, and
//! `Capabilities::float_atomics` honestly says `false`.

mod capabilities;
mod device;
mod error;
mod objects;
mod program;
mod query;
mod submit;

use std::sync::{Arc, Mutex};

use cl3::device::CL_DEVICE_TYPE_ALL;
use cl3::error_codes::CL_PLATFORM_NOT_FOUND_KHR;
use yamata_compute::{CoreDevice, Device, Result};

pub use device::{OpenClBuffer, OpenClDevice, OpenClHal, Programs};
pub use program::{BuiltProgram, OpenClKernelHandle};

use crate::error::{cl_error, library_load_failure, missing_library, no_device};
use crate::program::DeviceId;

/// Every usable OpenCL device, as the device API sees them.
pub fn devices() -> Result<Vec<Arc<dyn Device>>> {
    Ok(opencl_devices()?
        .into_iter()
        .map(|d| d as Arc<dyn Device>)
        .collect())
}

/// Every usable OpenCL device, with this backend's own extras
/// ([`Programs::build_program`]).
pub fn opencl_devices() -> Result<Vec<Arc<OpenClDevice>>> {
    // One enumeration at a time per process. PoCL (3.1 and later) checks
    // its `init_in_progress` flag outside its init lock, so a second thread
    // calling clGetDeviceIDs during the first one's driver initialisation
    // gets CL_SUCCESS and half-initialised devices, and then crashes in
    // clGetDeviceInfo (seen here as a SIGSEGV in strlen when tests ran in
    // parallel). Serialising enumeration avoids it on every driver.
    static ENUMERATION: Mutex<()> = Mutex::new(());
    let _one_at_a_time = device::lock(&ENUMERATION);
    if let Some(detail) = library_load_failure() {
        return Err(missing_library(detail));
    }
    let platforms = match cl3::platform::get_platform_ids() {
        Ok(p) => p,
        // ocl-icd's answer when no ICD is registered (/etc/OpenCL/vendors).
        Err(CL_PLATFORM_NOT_FOUND_KHR) => {
            return Err(no_device("no OpenCL platform is registered"))
        }
        Err(code) => return Err(cl_error("clGetPlatformIDs", code)),
    };
    if platforms.is_empty() {
        return Err(no_device("no OpenCL platform is registered"));
    }

    let mut found = Vec::new();
    let mut skipped = Vec::new();
    for platform in platforms {
        let ids = match cl3::device::get_device_ids(platform, CL_DEVICE_TYPE_ALL) {
            Ok(ids) => ids,
            Err(code) => {
                skipped.push(cl_error("clGetDeviceIDs", code).to_string());
                continue;
            }
        };
        for id in ids {
            let device = DeviceId(id);
            let made = capabilities::describe(platform, id).and_then(|d| match d {
                Ok(description) => OpenClHal::new(device, description).map(Some),
                Err(reason) => {
                    skipped.push(reason);
                    Ok(None)
                }
            });
            match made {
                Ok(Some(d)) => found.push(Arc::new(CoreDevice::new(d))),
                Ok(None) => {}
                Err(e) => skipped.push(e.to_string()),
            }
        }
    }
    for reason in &skipped {
        tracing::warn!("OpenCL device skipped: {reason}");
    }
    if found.is_empty() {
        let why = if skipped.is_empty() {
            "the OpenCL platforms have no devices".to_string()
        } else {
            format!("no OpenCL device is usable ({})", skipped.join("; "))
        };
        return Err(no_device(why));
    }
    Ok(found)
}
