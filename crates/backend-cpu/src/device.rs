//! [`CpuHal`]: the `cpu` backend's one device as a [`hal::Device`]; users get
//! it as a [`CpuDevice`] (the core's [`CoreDevice`] over it), which does the
//! validation, ownership checks, kernel cache and timestamp reports.
//!
//! Buffers are host memory. Kernels are compiled through `kernelgen` exactly
//! as for a GPU (so the core validates a launch against the same reflected
//! interface) and then mapped to the Rust implementation registered for
//! that entry point's typed declaration (`yamata_kernels`), which the
//! reflected interface must match; it calls the oracle (module `entries`).
//! A kernel the cpu device has no implementation for is
//! [`Error::Unsupported`].
//!
//! What stays here beyond the core's checks is what only an oracle checks:
//! each dispatch is planned (every index it would touch checked against the
//! buffers, see `entries::plan`) for the whole submission before any command
//! runs. Commands then run one after another, in submission order; inside one
//! command the items (points, rays, rows, parameters) are spread over the
//! host's cores (module `parallel`). "Device time" is host wall-clock time of
//! each command.

use std::time::Instant;

use yamata_compute::hal::{self, Bound, FloatAtomics};
use yamata_compute::kernelgen::{BindingKind, CompiledFamily};
use yamata_compute::{
    BackendKind, Capabilities, CoreDevice, DeviceInfo, DeviceType, EntryInterface, Error, Result,
};

use crate::entries::{self, CpuKernel, Entry, Plan};
use crate::memory::{lock_pair, with_bindings, word_range, HostBuffer};

/// The reference device as users see it: the core over [`CpuHal`].
pub type CpuDevice = CoreDevice<CpuHal>;

/// A new [`CpuDevice`] (each one's objects are foreign to every other).
pub fn device() -> CpuDevice {
    CoreDevice::new(CpuHal::new())
}

/// The reference device under the core: plain Rust on the host.
#[derive(Debug)]
pub struct CpuHal {
    info: DeviceInfo,
}

impl Default for CpuHal {
    fn default() -> Self {
        Self::new()
    }
}

/// The name every cpu device reports.
pub const DEVICE_NAME: &str = "yamata reference (host CPU)";

impl CpuHal {
    pub fn new() -> Self {
        Self {
            info: DeviceInfo {
                backend: BackendKind::Cpu,
                name: DEVICE_NAME.into(),
                device_type: DeviceType::Cpu,
                driver: format!(
                    "yamata-backend-cpu {} (plain Rust over the f64 oracle, {} threads; timestamps are host wall-clock)",
                    env!("CARGO_PKG_VERSION"),
                    rayon::current_num_threads()
                ),
                caps: Self::capabilities(),
            },
        }
    }

    /// What the reference accepts. Its implementations are not limited by
    /// workgroup shape or memory, so the limits are those of common GPUs, to
    /// accept exactly the launches the GPU backends do: 65535 workgroups per
    /// axis, 1024 invocations, 64 KiB of workgroup memory, 4 GiB per buffer.
    pub fn capabilities() -> Capabilities {
        Capabilities {
            // Kernels run as whole-workgroup Rust functions: there are no subgroups.
            subgroup_size: None,
            max_workgroup_invocations: 1024,
            max_workgroup_size: [1024, 1024, 64],
            max_workgroups: [65535; 3],
            shared_memory_bytes: 64 * 1024,
            max_buffer_bytes: 4 << 30,
            // Float atomic adds are implemented (in f64, see `reduce::sum`).
            float_atomics: true,
            // No kernel the reference implements computes in f16.
            f16: false,
            cooperative_matrix: false,
            // Host wall-clock per command.
            timestamps: true,
        }
    }

    /// Plan one command (before anything of the submission runs): the
    /// oracle's own checks, on top of what the core validated.
    fn prepare<'c>(&self, cmd: &hal::Command<'c, Self>) -> Result<Prepared<'c>> {
        Ok(match *cmd {
            hal::Command::Fill { buffer, offset, size, value } => Prepared::Fill {
                buffer: buffer.raw,
                offset,
                size,
                value,
            },
            hal::Command::Copy { src, src_offset, dst, dst_offset, size, same_buffer } => {
                Prepared::Copy {
                    src: src.raw,
                    src_offset,
                    dst: dst.raw,
                    dst_offset,
                    size,
                    same_buffer,
                }
            }
            hal::Command::Dispatch { kernel, interface, ref buffers, params, groups } => {
                let name = format!("{}::{}", interface.family, interface.entry);
                let sizes: Vec<u64> = buffers.iter().map(|b| b.size).collect();
                let plan =
                    entries::plan(kernel.entry, &name, interface, &kernel.spec, &sizes, params, groups)?;
                let writable = interface
                    .storage_bindings()
                    .map(|b| b.kind == BindingKind::StorageReadWrite)
                    .collect();
                Prepared::Dispatch {
                    name,
                    plan,
                    buffers: buffers.iter().map(|b: &Bound<'c, HostBuffer>| b.raw).collect(),
                    writable,
                }
            }
        })
    }
}

/// A command checked and ready to run.
enum Prepared<'c> {
    Dispatch {
        name: String,
        plan: Plan,
        buffers: Vec<&'c HostBuffer>,
        writable: Vec<bool>,
    },
    Fill {
        buffer: &'c HostBuffer,
        offset: u64,
        size: u64,
        value: u32,
    },
    Copy {
        src: &'c HostBuffer,
        src_offset: u64,
        dst: &'c HostBuffer,
        dst_offset: u64,
        size: u64,
        same_buffer: bool,
    },
}

impl Prepared<'_> {
    fn run(&self) -> Result<()> {
        match self {
            Prepared::Dispatch {
                name,
                plan,
                buffers,
                writable,
            } => with_bindings(name, buffers, writable, |bindings| plan.run(name, bindings)),
            Prepared::Fill {
                buffer,
                offset,
                size,
                value,
            } => {
                let mut words = buffer.lock();
                let range = word_range(&words, *offset, *size)?;
                words[range].fill(*value);
                Ok(())
            }
            Prepared::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                size,
                same_buffer,
            } => {
                if *same_buffer {
                    // The core refused overlapping ranges.
                    let mut words = src.lock();
                    let from = word_range(&words, *src_offset, *size)?;
                    let to = word_range(&words, *dst_offset, *size)?;
                    words.copy_within(from, to.start);
                } else {
                    let (s, mut d) = lock_pair(src, dst);
                    let from = word_range(&s, *src_offset, *size)?;
                    let to = word_range(&d, *dst_offset, *size)?;
                    d[to].copy_from_slice(&s[from]);
                }
                Ok(())
            }
        }
    }
}

// SAFETY: nothing here is unsafe to call: buffers are `Mutex`-guarded host
// words, every slice index goes through `word_range` (an `Err`, never a
// panic, were a range ever outside its buffer), and `submit` runs the
// commands in order on the calling thread and returns when they are done.
// With timestamps it pushes one entry per command.
unsafe impl hal::Device for CpuHal {
    type Buffer = HostBuffer;
    // One Rust implementation per entry point: nothing is shared per family.
    type Module = ();
    type Kernel = CpuKernel;

    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn float_atomics(&self) -> FloatAtomics {
        // Float atomic adds are sums the oracle computes in f64.
        FloatAtomics::Native
    }

    unsafe fn alloc(&self, bytes: u64) -> Result<HostBuffer> {
        let oom = || Error::OutOfMemory {
            device: self.info.name.clone(),
            bytes,
        };
        let words = usize::try_from(bytes / 4).map_err(|_| oom())?;
        HostBuffer::zeroed(words).ok_or_else(oom)
    }

    unsafe fn write(&self, buffer: &HostBuffer, offset: u64, data: &[u8]) -> Result<()> {
        let mut words = buffer.lock();
        let range = word_range(&words, offset, data.len() as u64)?;
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut words[range]);
        dst.copy_from_slice(data);
        Ok(())
    }

    unsafe fn read(&self, buffer: &HostBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        let words = buffer.lock();
        let range = word_range(&words, offset, out.len() as u64)?;
        out.copy_from_slice(bytemuck::cast_slice(&words[range]));
        Ok(())
    }

    unsafe fn build_module(&self, _family: &CompiledFamily) -> Result<()> {
        Ok(())
    }

    unsafe fn build_kernel(
        &self,
        _module: &(),
        family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<CpuKernel> {
        let name = format!("{}::{}", interface.family, interface.entry);
        let unsupported = |feature: String| Error::Unsupported {
            device: self.info.name.clone(),
            kernel: name.clone(),
            feature,
        };
        let implementation = Entry::find(interface)
            .ok_or_else(|| unsupported(format!("a cpu reference implementation of {name}")))?;
        // An edited kernel fails here, loudly, instead of running with a
        // stale contract.
        implementation.decl().check(interface).map_err(|mismatch| {
            unsupported(format!(
                "a cpu reference implementation of {name} matching the kernel's interface ({})",
                mismatch.problems.join("; ")
            ))
        })?;
        Ok(CpuKernel {
            entry: implementation,
            spec: family.specialization().clone(),
        })
    }

    unsafe fn submit(
        &self,
        commands: &[hal::Command<'_, Self>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        // Every command is planned before anything runs.
        let prepared = commands
            .iter()
            .map(|c| self.prepare(c))
            .collect::<Result<Vec<_>>>()?;
        let mut command_ns = Vec::with_capacity(if timestamps { prepared.len() } else { 0 });
        for p in &prepared {
            let start = Instant::now();
            p.run()?;
            if timestamps {
                command_ns.push(Some(
                    u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX),
                ));
            }
        }
        Ok(command_ns)
    }
}
