//! [`CpuDevice`]: the `cpu` backend's one device, behind the
//! [`yamata_compute::Device`] API.
//!
//! Buffers are host memory. Kernels are compiled through `kernelgen` exactly
//! as for a GPU (so a launch is validated against the same reflected
//! interface) and then mapped, by `family::entry`, to a Rust implementation of
//! that entry point's contract that calls the oracle (module `entries`). A kernel
//! the cpu device has no implementation for is [`Error::Unsupported`].
//!
//! Commands run one after another, in submission order; inside one command
//! the items (points, rays, rows, parameters) are spread over the host's
//! cores (module `parallel`). "Device time" is host wall-clock time of each
//! command.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use yamata_compute::{
    validate_command, BackendKind, Buffer, Capabilities, Command, Device, DeviceInfo, DeviceType,
    Error, Kernel, KernelSource, Result, Specialization, SubmitOptions, SubmitReport,
};

use crate::entries::{self, CpuKernel, Entry, Plan};
use crate::memory::{lock_pair, with_bindings, word_range, HostBuffer};

/// Identifies each [`CpuDevice`], so one device's buffers and kernels are
/// refused by another, as on every other backend.
static NEXT_DEVICE_ID: AtomicU64 = AtomicU64::new(1);

/// `(family, entry, specialization)`; the f64 override values by their bits.
type KernelKey = (String, String, Vec<(String, u64)>);

/// The reference device: plain Rust on the host.
pub struct CpuDevice {
    id: u64,
    info: DeviceInfo,
    kernels: Mutex<HashMap<KernelKey, Kernel>>,
}

impl Default for CpuDevice {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for CpuDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CpuDevice")
            .field("id", &self.id)
            .field("info", &self.info)
            .finish()
    }
}

/// The name every cpu device reports.
pub const DEVICE_NAME: &str = "yamata reference (host CPU)";

impl CpuDevice {
    pub fn new() -> Self {
        Self {
            id: NEXT_DEVICE_ID.fetch_add(1, Ordering::Relaxed),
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
            kernels: Mutex::new(HashMap::new()),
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

    fn host<'b>(&self, buffer: &'b Buffer) -> Result<&'b HostBuffer> {
        let host = buffer.backend::<HostBuffer>()?;
        if host.device != self.id {
            return Err(Error::ForeignObject("buffer"));
        }
        Ok(host)
    }

    fn cache(&self) -> std::sync::MutexGuard<'_, HashMap<KernelKey, Kernel>> {
        // The cache only ever holds complete entries: a poisoned lock is fine to reuse.
        self.kernels.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Check one command fully (before anything of the submission runs).
    fn prepare<'c>(&self, cmd: &Command<'c>) -> Result<Prepared<'c>> {
        validate_command(cmd, &self.info.caps)?;
        Ok(match *cmd {
            Command::Fill {
                buffer,
                offset,
                size,
                value,
            } => Prepared::Fill {
                buffer: self.host(buffer)?,
                offset,
                size,
                value,
            },
            Command::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                size,
            } => Prepared::Copy {
                src: self.host(src)?,
                src_offset,
                dst: self.host(dst)?,
                dst_offset,
                size,
            },
            Command::Dispatch {
                kernel,
                buffers,
                params,
                groups,
            } => {
                let cpu = kernel.backend::<CpuKernel>()?;
                if cpu.device != self.id {
                    return Err(Error::ForeignObject("kernel"));
                }
                let name = kernel.name();
                let plan = entries::plan(
                    cpu.entry,
                    &name,
                    kernel.interface(),
                    &cpu.spec,
                    buffers,
                    params,
                    groups,
                )?;
                let hosts = buffers
                    .iter()
                    .map(|b| self.host(b))
                    .collect::<Result<Vec<_>>>()?;
                let writable = kernel
                    .interface()
                    .storage_bindings()
                    .map(|b| b.kind == yamata_compute::kernelgen::BindingKind::StorageReadWrite)
                    .collect();
                Prepared::Dispatch {
                    name,
                    plan,
                    buffers: hosts,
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
            } => {
                if src.address() == dst.address() {
                    // validate_command refused overlapping ranges.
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

impl Device for CpuDevice {
    fn info(&self) -> &DeviceInfo {
        &self.info
    }

    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        #[allow(clippy::manual_is_multiple_of)] // is_multiple_of is newer than rust-version 1.85
        if bytes == 0 || bytes % 4 != 0 {
            return Err(Error::BufferRange(format!(
                "buffer size {bytes} must be a non-zero multiple of 4 bytes"
            )));
        }
        if bytes > self.info.caps.max_buffer_bytes {
            return Err(Error::BufferRange(format!(
                "{bytes} bytes exceeds the device's largest buffer ({} bytes)",
                self.info.caps.max_buffer_bytes
            )));
        }
        let oom = || Error::OutOfMemory {
            device: self.info.name.clone(),
            bytes,
        };
        let words = usize::try_from(bytes / 4).map_err(|_| oom())?;
        let host = HostBuffer::zeroed(self.id, words).ok_or_else(oom)?;
        Ok(Buffer::from_handle(Arc::new(host), bytes))
    }

    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        buffer.check_range(offset, data.len() as u64)?;
        let mut words = self.host(buffer)?.lock();
        let range = word_range(&words, offset, data.len() as u64)?;
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut words[range]);
        dst.copy_from_slice(data);
        Ok(())
    }

    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        buffer.check_range(offset, out.len() as u64)?;
        let words = self.host(buffer)?.lock();
        let range = word_range(&words, offset, out.len() as u64)?;
        out.copy_from_slice(bytemuck::cast_slice(&words[range]));
        Ok(())
    }

    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        let key: KernelKey = (
            source.family.to_string(),
            entry.to_string(),
            spec.iter().map(|(k, v)| (k.clone(), v.to_bits())).collect(),
        );
        if let Some(k) = self.cache().get(&key) {
            return Ok(k.clone());
        }
        let iface = yamata_compute::kernelgen::compile(source, spec)?.interface(entry)?;
        let name = format!("{}::{}", iface.family, iface.entry);
        let unsupported = |feature: String| Error::Unsupported {
            device: self.info.name.clone(),
            kernel: name.clone(),
            feature,
        };
        if iface.uses_float_atomics && !self.info.caps.float_atomics {
            return Err(unsupported("float atomics".into()));
        }
        let implementation = Entry::find(&iface.family, &iface.entry)
            .ok_or_else(|| unsupported(format!("a cpu reference implementation of {name}")))?;
        implementation.check_interface(&iface).map_err(|why| {
            unsupported(format!(
                "a cpu reference implementation of {name} matching the kernel's interface ({why})"
            ))
        })?;
        let kernel = Kernel::from_handle(
            Arc::new(CpuKernel {
                device: self.id,
                entry: implementation,
                spec: spec.clone(),
            }),
            iface,
        );
        self.cache().insert(key, kernel.clone());
        Ok(kernel)
    }

    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        // Everything checkable from the launch is checked before anything runs.
        let prepared = commands
            .iter()
            .map(|c| self.prepare(c))
            .collect::<Result<Vec<_>>>()?;
        let mut command_ns = Vec::with_capacity(if options.timestamps {
            prepared.len()
        } else {
            0
        });
        for p in &prepared {
            let start = Instant::now();
            p.run()?;
            if options.timestamps {
                command_ns.push(Some(
                    u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX),
                ));
            }
        }
        Ok(SubmitReport { command_ns })
    }
}
