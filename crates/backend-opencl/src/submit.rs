//! Running a list of commands on the device's in-order queue.
//!
//! The queue is in order (no CL_QUEUE_OUT_OF_ORDER_EXEC_MODE_ENABLE), so
//! each command starts after the previous one finished and sees all its
//! writes: that is the "full barrier between commands" the API asks for.
//! Every command keeps its event until the queue is finished, to check that
//! it ran (a failure on the device shows only in the event's status) and,
//! when asked, to read its profiling times.

use std::ffi::c_void;

use cl3::event::{
    CL_EVENT_COMMAND_EXECUTION_STATUS, CL_PROFILING_COMMAND_END, CL_PROFILING_COMMAND_START,
};
use cl3::types::{cl_command_queue, cl_event, cl_mem, cl_uint};
use yamata_compute::EntryInterface;
use yamata_compute::hal;
use yamata_compute::{BackendKind, Error, Result};

use crate::device::{lock, OpenClHal};
use crate::error::{code_name, ClResultExt};
use crate::objects::EventObject;
use crate::device::OpenClBuffer;
use crate::program::{ArgSource, OpenClKernelHandle};
use crate::query::{int, unsigned};

/// A validated command of this backend.
type Command<'a> = hal::Command<'a, OpenClHal>;

fn command_name(cmd: &Command<'_>) -> String {
    match cmd {
        Command::Dispatch { interface, .. } => {
            format!("dispatch of `{}::{}`", interface.family, interface.entry)
        }
        Command::Fill { .. } => "fill".into(),
        Command::Copy { .. } => "copy".into(),
    }
}

impl OpenClHal {
    /// Enqueue the (validated) commands, finish the queue, check each ran;
    /// with `timestamps`, one device time per command.
    pub(crate) fn run_commands(
        &self,
        commands: &[Command<'_>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        let queue = lock(&self.queue);
        let mut events = Vec::with_capacity(commands.len());
        let mut failure = None;
        for cmd in commands {
            match self.enqueue(queue.raw(), cmd) {
                Ok(event) => events.push(event),
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        // Even after a failed enqueue, wait for what was enqueued: the
        // caller may free buffers the device is still using once we return.
        let finished = cl3::command_queue::finish(queue.raw()).cl("clFinish");
        drop(queue);
        if let Some(e) = failure {
            return Err(e);
        }
        finished?;

        for (i, event) in events.iter().enumerate() {
            if let Some(event) = event {
                let bytes =
                    cl3::event::get_event_data(event.raw(), CL_EVENT_COMMAND_EXECUTION_STATUS)
                        .cl("clGetEventInfo(CL_EVENT_COMMAND_EXECUTION_STATUS)")?;
                let status = int("CL_EVENT_COMMAND_EXECUTION_STATUS", &bytes)?;
                if status < 0 {
                    return Err(Error::Driver {
                        backend: BackendKind::OpenCl,
                        message: format!(
                            "command {i} ({}) failed on the device: {}",
                            command_name(&commands[i]),
                            code_name(status)
                        ),
                    });
                }
            }
        }

        if !timestamps {
            return Ok(Vec::new());
        }
        events
            .iter()
            .map(|event| event.as_ref().map(command_ns).transpose())
            .collect()
    }

    /// Enqueue one (checked) command; `None` for a command with nothing to do.
    fn enqueue(&self, queue: cl_command_queue, cmd: &Command<'_>) -> Result<Option<EventObject>> {
        let event = match *cmd {
            Command::Fill {
                buffer,
                offset,
                size,
                value,
            } => {
                if size == 0 {
                    return Ok(None);
                }
                let mem = buffer.raw.mem.raw();
                // SAFETY: the pattern is copied by the call; range checked
                // and 4-byte aligned (by the core).
                unsafe {
                    cl3::command_queue::enqueue_fill_buffer(
                        queue,
                        mem,
                        std::ptr::from_ref(&value).cast(),
                        std::mem::size_of::<u32>(),
                        Self::host_size(offset)?,
                        Self::host_size(size)?,
                        0,
                        std::ptr::null(),
                    )
                }
                .cl("clEnqueueFillBuffer")?
            }
            Command::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                size,
                ..
            } => {
                if size == 0 {
                    return Ok(None);
                }
                let (s, d) = (src.raw.mem.raw(), dst.raw.mem.raw());
                // SAFETY: ranges checked and not overlapping (by the core).
                unsafe {
                    cl3::command_queue::enqueue_copy_buffer(
                        queue,
                        s,
                        d,
                        Self::host_size(src_offset)?,
                        Self::host_size(dst_offset)?,
                        Self::host_size(size)?,
                        0,
                        std::ptr::null(),
                    )
                }
                .cl("clEnqueueCopyBuffer")?
            }
            Command::Dispatch { kernel, interface, ref buffers, params, groups } => {
                self.enqueue_dispatch(queue, kernel, interface, buffers, params, groups)?
            }
        };
        Ok(Some(EventObject::from_raw(event)))
    }

    /// Set a dispatch's `__kernel` arguments in the writer's order (buffers,
    /// the parameter block by value, runtime array lengths) and enqueue an
    /// NDRange of `groups * workgroup_size`.
    fn enqueue_dispatch(
        &self,
        queue: cl_command_queue,
        handle: &OpenClKernelHandle,
        interface: &EntryInterface,
        buffers: &[hal::Bound<'_, OpenClBuffer>],
        params: &[u8],
        groups: [u32; 3],
    ) -> Result<cl_event> {
        let wg = interface.workgroup_size;
        let name = || format!("{}::{}", interface.family, interface.entry);
        let local = wg.map(|v| v as usize);
        let global = [0, 1, 2].map(|a| groups[a] as usize * wg[a] as usize);
        // Arguments are captured by clEnqueueNDRangeKernel; hold the
        // kernel's lock from the first clSetKernelArg until then.
        let k = lock(&handle.kernel);
        let buffer = |b: usize| {
            buffers.get(b).copied().ok_or_else(|| Error::InvalidLaunch {
                kernel: name(),
                reason: format!("no buffer {b}"),
            })
        };
        for (index, source) in handle.args.iter().enumerate() {
            let index = index as cl_uint;
            let set = |size: usize, value: *const c_void| {
                // SAFETY: `value` points at `size` readable bytes,
                // which clSetKernelArg copies.
                unsafe { cl3::kernel::set_kernel_arg(k.raw(), index, size, value) }
                    .cl("clSetKernelArg")
            };
            match *source {
                ArgSource::Buffer { index: b } => {
                    let mem: cl_mem = buffer(b)?.raw.mem.raw();
                    set(
                        std::mem::size_of::<cl_mem>(),
                        std::ptr::from_ref(&mem).cast(),
                    )?;
                }
                ArgSource::Params => set(params.len(), params.as_ptr().cast())?,
                ArgSource::ArrayLength { index: b, stride } => {
                    let len = buffer(b)?.size / u64::from(stride);
                    let len = cl_uint::try_from(len).map_err(|_| Error::InvalidLaunch {
                        kernel: name(),
                        reason: format!(
                            "buffer {b} holds {len} elements; array lengths are 32-bit"
                        ),
                    })?;
                    set(
                        std::mem::size_of::<cl_uint>(),
                        std::ptr::from_ref(&len).cast(),
                    )?;
                }
            }
        }
        // SAFETY: all arguments are set; sizes are the kernel's
        // reqd_work_group_size times the (checked) group counts.
        unsafe {
            cl3::command_queue::enqueue_nd_range_kernel(
                queue,
                k.raw(),
                3,
                std::ptr::null(),
                global.as_ptr(),
                local.as_ptr(),
                0,
                std::ptr::null(),
            )
        }
        .cl("clEnqueueNDRangeKernel")
    }

}

/// A finished command's device time, from its profiling counters.
fn command_ns(event: &EventObject) -> Result<u64> {
    let read = |param, what| {
        let bytes = cl3::event::get_event_profiling_data(event.raw(), param)
            .cl(&format!("clGetEventProfilingInfo({what})"))?;
        unsigned(what, &bytes)
    };
    let start = read(CL_PROFILING_COMMAND_START, "CL_PROFILING_COMMAND_START")?;
    let end = read(CL_PROFILING_COMMAND_END, "CL_PROFILING_COMMAND_END")?;
    Ok(end.saturating_sub(start))
}
