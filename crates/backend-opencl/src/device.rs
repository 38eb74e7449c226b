//! One OpenCL device: its context and its in-order queue, as a
//! [`hal::Device`]; users get it as a [`CoreDevice`] ([`OpenClDevice`]),
//! which validates every call and caches programs and kernels.

use std::sync::{Arc, Mutex, MutexGuard};

use cl3::command_queue::CL_QUEUE_PROFILING_ENABLE;
use cl3::memory::CL_MEM_READ_WRITE;
use cl3::types::CL_BLOCKING;
use yamata_compute::hal::{self, FloatAtomics};
use yamata_compute::kernelgen::CompiledFamily;
use yamata_compute::{CoreDevice, DeviceInfo, Error, Kernel, Result};
use yamata_kernelgen::{EntryInterface, OpenClProgram};

use crate::error::{cl_error, is_out_of_memory, ClResultExt};
use crate::objects::{ContextObject, EventObject, MemObject, QueueObject};
use crate::program::{BuiltProgram, DeviceId, OpenClKernelHandle};

/// An OpenCL device as users see it.
pub type OpenClDevice = CoreDevice<OpenClHal>;

/// This backend's buffer object behind a `yamata_compute::Buffer`.
#[derive(Debug)]
pub struct OpenClBuffer {
    pub(crate) mem: MemObject,
    /// Keeps the context alive as long as the buffer.
    _context: Arc<ContextObject>,
}

/// One OpenCL device (of one platform), with its own context and queue.
pub struct OpenClHal {
    /// The in-order, profiling queue. Held for a whole submit (and for
    /// reads/writes) so one submission's commands run back to back.
    pub(crate) queue: Mutex<QueueObject>,
    pub(crate) context: Arc<ContextObject>,
    pub(crate) device: DeviceId,
    pub(crate) info: DeviceInfo,
}

impl std::fmt::Debug for OpenClHal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OpenClDevice({})", self.info.name)
    }
}

/// Lock, ignoring poisoning: nothing here panics while holding a lock, and
/// the guarded OpenCL objects stay valid even if something did.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl OpenClHal {
    pub(crate) fn new(device: DeviceId, info: DeviceInfo) -> Result<Self> {
        let context =
            cl3::context::create_context(&[device.0], std::ptr::null(), None, std::ptr::null_mut())
                .cl("clCreateContext")?;
        let context = Arc::new(ContextObject::from_raw(context));
        let properties = if info.caps.timestamps {
            CL_QUEUE_PROFILING_ENABLE
        } else {
            0
        };
        // clCreateCommandQueue (1.2 API; deprecated, still present, in 2.0+)
        // so one call works on every OpenCL version. In-order: no
        // CL_QUEUE_OUT_OF_ORDER_EXEC_MODE_ENABLE.
        // SAFETY: `device` is the context's device.
        #[allow(deprecated)]
        let queue = unsafe {
            cl3::command_queue::create_command_queue(context.raw(), device.0, properties)
        }
        .cl("clCreateCommandQueue")?;
        Ok(Self {
            queue: Mutex::new(QueueObject::from_raw(queue)),
            context,
            device,
            info,
        })
    }

    fn name(&self) -> &str {
        &self.info.name
    }

    /// Build an OpenCL program (kernelgen's, or hand-written) for this
    /// device, uncached. `name` labels errors (e.g. the family).
    pub fn build_program(&self, name: &str, program: &OpenClProgram) -> Result<Arc<BuiltProgram>> {
        BuiltProgram::build(&self.context, self.device, self.name(), name, program)
    }

    /// A byte offset or length as the driver's `size_t`.
    pub(crate) fn host_size(v: u64) -> Result<usize> {
        usize::try_from(v).map_err(|_| {
            Error::BufferRange(format!("{v} bytes do not fit this host's address space"))
        })
    }
}

// SAFETY: buffers are created with exactly the size asked for; the queue is
// in order and every call finishes it (`clFinish`, or blocking transfers)
// before returning, so each command sees the writes before it; profiling
// events give one time per enqueued command; buffers, programs and kernels
// hold the context alive; driver errors are returned, never unwrapped.
unsafe impl hal::Device for OpenClHal {
    type Buffer = OpenClBuffer;
    /// One program per family and specialisation: every entry point's
    /// `__kernel` comes from it.
    type Module = Arc<BuiltProgram>;
    type Kernel = OpenClKernelHandle;

    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The OpenCL C writer lowers f32 `atomicAdd` to a compare-exchange loop
    /// on the bits, which every OpenCL 1.2 device runs
    /// (cl_khr_global_int32_base_atomics is core).
    fn float_atomics(&self) -> FloatAtomics {
        FloatAtomics::Emulated
    }

    unsafe fn alloc(&self, bytes: u64) -> Result<OpenClBuffer> {
        let oom = || Error::OutOfMemory {
            device: self.name().to_string(),
            bytes,
        };
        let size = Self::host_size(bytes)?;
        // SAFETY: no host pointer is given, so none is read.
        let mem = unsafe {
            cl3::memory::create_buffer(
                self.context.raw(),
                CL_MEM_READ_WRITE,
                size,
                std::ptr::null_mut(),
            )
        };
        let mem = match mem {
            Ok(mem) => MemObject::from_raw(mem),
            Err(code) if is_out_of_memory(code) => return Err(oom()),
            Err(code) => return Err(cl_error("clCreateBuffer", code)),
        };
        Ok(OpenClBuffer { mem, _context: Arc::clone(&self.context) })
    }

    unsafe fn write(&self, buffer: &OpenClBuffer, offset: u64, data: &[u8]) -> Result<()> {
        let queue = lock(&self.queue);
        // SAFETY: blocking write: `data` is read before the call returns;
        // the core checked the range against the buffer's size.
        let event = unsafe {
            cl3::command_queue::enqueue_write_buffer(
                queue.raw(),
                buffer.mem.raw(),
                CL_BLOCKING,
                Self::host_size(offset)?,
                data.len(),
                data.as_ptr().cast(),
                0,
                std::ptr::null(),
            )
        }
        .cl("clEnqueueWriteBuffer")?;
        drop(EventObject::from_raw(event));
        Ok(())
    }

    unsafe fn read(&self, buffer: &OpenClBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        let queue = lock(&self.queue);
        // SAFETY: blocking read into `out`, which outlives the call; the core
        // checked the range.
        let event = unsafe {
            cl3::command_queue::enqueue_read_buffer(
                queue.raw(),
                buffer.mem.raw(),
                CL_BLOCKING,
                Self::host_size(offset)?,
                out.len(),
                out.as_mut_ptr().cast(),
                0,
                std::ptr::null(),
            )
        }
        .cl("clEnqueueReadBuffer")?;
        drop(EventObject::from_raw(event));
        Ok(())
    }

    unsafe fn build_module(&self, family: &CompiledFamily) -> Result<Arc<BuiltProgram>> {
        self.build_program(family.family(), &family.opencl()?)
    }

    unsafe fn build_kernel(
        &self,
        module: &Arc<BuiltProgram>,
        _family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<OpenClKernelHandle> {
        module.kernel(interface)
    }

    unsafe fn submit(
        &self,
        commands: &[hal::Command<'_, Self>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        self.run_commands(commands, timestamps)
    }
}

/// What this backend adds to the device API: programs built from OpenCL C
/// directly (hand-written, or kernelgen's printed out), launched through an
/// interface like any kernel.
pub trait Programs {
    /// Build an OpenCL program for this device, uncached. `name` labels
    /// errors (e.g. the family).
    fn build_program(&self, name: &str, program: &OpenClProgram) -> Result<Arc<BuiltProgram>>;

    /// A launchable kernel for `interface.entry` of a program built here,
    /// validated by the core like any other.
    fn kernel_from_program(&self, program: &Arc<BuiltProgram>, interface: EntryInterface) -> Result<Kernel>;
}

impl Programs for OpenClDevice {
    fn build_program(&self, name: &str, program: &OpenClProgram) -> Result<Arc<BuiltProgram>> {
        self.hal().build_program(name, program)
    }

    fn kernel_from_program(&self, program: &Arc<BuiltProgram>, interface: EntryInterface) -> Result<Kernel> {
        if !Arc::ptr_eq(&program.context, &self.hal().context) {
            return Err(Error::ForeignObject("program"));
        }
        let raw = program.kernel(&interface)?;
        // SAFETY: the program was built by this device's hal (same context,
        // checked above), and `BuiltProgram::kernel` checked the
        // `__kernel`'s arguments against `interface`.
        unsafe { self.adopt_kernel(raw, interface) }
    }
}
