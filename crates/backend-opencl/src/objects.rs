//! Owned OpenCL objects: each releases its handle on drop.
//!
//! These wrap cl3's raw handles rather than using opencl3's object types,
//! because opencl3's `Drop` impls `expect()` the release call: a driver error
//! while releasing would be a panic. Here it is logged and dropped.
//!
//! Thread safety: the OpenCL 1.2 spec (appendix A.2) makes every API call
//! thread-safe except `clSetKernelArg` (and the kernel's argument state it
//! changes). So every wrapper is `Send + Sync` except [`KernelObject`],
//! which is only `Send`: it lives behind a `Mutex` and its arguments are set
//! and consumed (by `clEnqueueNDRangeKernel`) under that lock.

use cl3::types::{cl_command_queue, cl_context, cl_event, cl_kernel, cl_mem, cl_program};

use crate::error::code_name;

macro_rules! owned_object {
    ($(#[$doc:meta])* $name:ident, $raw:ty, $release:path, $call:literal) => {
        $(#[$doc])*
        #[derive(Debug)]
        pub(crate) struct $name($raw);

        impl $name {
            /// Take ownership of a handle the caller created (refcount 1).
            pub(crate) fn from_raw(raw: $raw) -> Self {
                Self(raw)
            }
            pub(crate) fn raw(&self) -> $raw {
                self.0
            }
        }

        impl Drop for $name {
            fn drop(&mut self) {
                // SAFETY: `self.0` was created by us and is released exactly once.
                if let Err(code) = unsafe { $release(self.0) } {
                    tracing::warn!(concat!($call, " failed: {}"), code_name(code));
                }
            }
        }
    };
}

owned_object!(
    /// A `cl_context` for one device.
    ContextObject, cl_context, cl3::context::release_context, "clReleaseContext"
);
owned_object!(
    /// An in-order `cl_command_queue`.
    QueueObject, cl_command_queue, cl3::command_queue::release_command_queue, "clReleaseCommandQueue"
);
owned_object!(
    /// A buffer `cl_mem`.
    MemObject, cl_mem, cl3::memory::release_mem_object, "clReleaseMemObject"
);
owned_object!(
    /// A built `cl_program`.
    ProgramObject, cl_program, cl3::program::release_program, "clReleaseProgram"
);
owned_object!(
    /// A `cl_kernel`: holds its argument values, so it is used under a lock.
    KernelObject, cl_kernel, cl3::kernel::release_kernel, "clReleaseKernel"
);
owned_object!(
    /// The event of one enqueued command.
    EventObject, cl_event, cl3::event::release_event, "clReleaseEvent"
);

// SAFETY: see the module comment; OpenCL objects other than kernels may be
// used from any thread at once.
unsafe impl Send for ContextObject {}
unsafe impl Sync for ContextObject {}
unsafe impl Send for QueueObject {}
unsafe impl Sync for QueueObject {}
unsafe impl Send for MemObject {}
unsafe impl Sync for MemObject {}
unsafe impl Send for ProgramObject {}
unsafe impl Sync for ProgramObject {}
unsafe impl Send for EventObject {}
unsafe impl Sync for EventObject {}
// SAFETY: a kernel may move between threads; it is never shared without its Mutex.
unsafe impl Send for KernelObject {}
