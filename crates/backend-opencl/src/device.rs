//! One OpenCL device: its context, its in-order queue, and the built kernels.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

use cl3::command_queue::CL_QUEUE_PROFILING_ENABLE;
use cl3::memory::CL_MEM_READ_WRITE;
use cl3::types::CL_BLOCKING;
use yamata_compute::{
    Buffer, BufferHandle, Command, Device, DeviceInfo, Error, Kernel, KernelSource, Result,
    Specialization, SubmitOptions, SubmitReport,
};
use yamata_kernelgen::{EntryInterface, OpenClProgram};

use crate::error::{cl_error, is_out_of_memory, ClResultExt};
use crate::objects::{ContextObject, EventObject, MemObject, QueueObject};
use crate::program::{BuiltProgram, DeviceId};

/// This backend's buffer object behind [`Buffer`].
#[derive(Debug)]
pub(crate) struct OpenClBuffer {
    pub(crate) mem: MemObject,
    /// The owning device's context: identity for "is this buffer mine?", and
    /// it keeps the context alive as long as the buffer.
    pub(crate) context: Arc<ContextObject>,
}

impl BufferHandle for OpenClBuffer {
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// A kernel family specialized one way: what one built program is for.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct ProgramKey {
    family: &'static str,
    /// The WGSL itself, so two sources under one family name do not collide.
    wgsl: &'static str,
    /// Override values as bits (f64 is not `Eq`).
    spec: Vec<(String, u64)>,
}

impl ProgramKey {
    fn new(source: &KernelSource, spec: &Specialization) -> Self {
        Self {
            family: source.family,
            wgsl: source.wgsl,
            spec: spec.iter().map(|(k, v)| (k.clone(), v.to_bits())).collect(),
        }
    }
}

#[derive(Default)]
struct KernelCache {
    programs: HashMap<ProgramKey, Arc<BuiltProgram>>,
    kernels: HashMap<(ProgramKey, String), Kernel>,
}

/// One OpenCL device (of one platform), with its own context and queue.
pub struct OpenClDevice {
    // Field order is drop order: kernels and programs, then the queue, then
    // the context (which buffers also keep alive).
    cache: Mutex<KernelCache>,
    /// The in-order, profiling queue. Held for a whole submit (and for
    /// reads/writes) so one submission's commands run back to back.
    pub(crate) queue: Mutex<QueueObject>,
    pub(crate) context: Arc<ContextObject>,
    pub(crate) device: DeviceId,
    pub(crate) info: DeviceInfo,
}

impl std::fmt::Debug for OpenClDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "OpenClDevice({})", self.info.name)
    }
}

/// Lock, ignoring poisoning: nothing here panics while holding a lock, and
/// the guarded OpenCL objects stay valid even if something did.
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl OpenClDevice {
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
            cache: Mutex::new(KernelCache::default()),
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

    /// A launchable kernel for `interface.entry` of a program built here.
    pub fn kernel_from_program(
        &self,
        program: &Arc<BuiltProgram>,
        interface: EntryInterface,
    ) -> Result<Kernel> {
        if !Arc::ptr_eq(&program.context, &self.context) {
            return Err(Error::ForeignObject("program"));
        }
        program.kernel(interface)
    }

    /// This device's buffer object of `buffer`, or `ForeignObject`.
    pub(crate) fn own<'b>(&self, buffer: &'b Buffer) -> Result<&'b OpenClBuffer> {
        let b = buffer.backend::<OpenClBuffer>()?;
        if Arc::ptr_eq(&b.context, &self.context) {
            Ok(b)
        } else {
            Err(Error::ForeignObject("buffer"))
        }
    }

    /// A byte offset or length as the driver's `size_t`.
    pub(crate) fn host_size(v: u64) -> Result<usize> {
        usize::try_from(v).map_err(|_| {
            Error::BufferRange(format!("{v} bytes do not fit this host's address space"))
        })
    }
}

impl Device for OpenClDevice {
    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        if bytes == 0 || !bytes.is_multiple_of(4) {
            return Err(Error::BufferRange(format!(
                "allocation of {bytes} bytes: must be a non-zero multiple of 4"
            )));
        }
        let oom = || Error::OutOfMemory {
            device: self.name().to_string(),
            bytes,
        };
        if bytes > self.info.caps.max_buffer_bytes {
            return Err(oom());
        }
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
        let handle = OpenClBuffer {
            mem,
            context: Arc::clone(&self.context),
        };
        Ok(Buffer::from_handle(Arc::new(handle), bytes))
    }

    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        buffer.check_range(offset, data.len() as u64)?;
        let mem = self.own(buffer)?;
        if data.is_empty() {
            return Ok(());
        }
        let queue = lock(&self.queue);
        // SAFETY: blocking write: `data` is read before the call returns;
        // the range was checked against the buffer's size.
        let event = unsafe {
            cl3::command_queue::enqueue_write_buffer(
                queue.raw(),
                mem.mem.raw(),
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

    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        buffer.check_range(offset, out.len() as u64)?;
        let mem = self.own(buffer)?;
        if out.is_empty() {
            return Ok(());
        }
        let queue = lock(&self.queue);
        // SAFETY: blocking read into `out`, which outlives the call; range checked.
        let event = unsafe {
            cl3::command_queue::enqueue_read_buffer(
                queue.raw(),
                mem.mem.raw(),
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

    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        let key = ProgramKey::new(source, spec);
        let mut cache = lock(&self.cache);
        if let Some(k) = cache.kernels.get(&(key.clone(), entry.to_string())) {
            return Ok(k.clone());
        }
        let family = yamata_kernelgen::compile(source, spec)?;
        let interface = family.interface(entry)?;
        // `interface.uses_float_atomics` needs no check: the OpenCL C writer
        // lowers f32 atomicAdd to a compare-exchange loop on the bits, which
        // every OpenCL 1.2 device runs (cl_khr_global_int32_base_atomics is core).
        let program = match cache.programs.get(&key) {
            Some(p) => Arc::clone(p),
            None => {
                let generated = family.opencl()?;
                let built = self.build_program(source.family, &generated)?;
                cache.programs.insert(key.clone(), Arc::clone(&built));
                built
            }
        };
        let kernel = program.kernel(interface)?;
        cache
            .kernels
            .insert((key, entry.to_string()), kernel.clone());
        Ok(kernel)
    }

    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        self.run_commands(commands, options)
    }
}
