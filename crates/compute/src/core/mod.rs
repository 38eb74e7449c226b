//! The core layer over [`crate::hal`], as wgpu-core is over wgpu-hal: what
//! every backend would otherwise do for itself, done once.
//!
//! [`CoreDevice`] implements the public [`Device`] for any [`hal::Device`]:
//! - **validation** (module `validate`): allocation sizes, ranges and alignment of
//!   reads, writes, fills and copies, launches against the kernel's reflected
//!   interface (buffer count, sizes, runtime-array strides, aliasing writes,
//!   parameter block) and the device's limits, kernels against the device's
//!   capabilities;
//! - **ownership** ([`ids`]): a [`DeviceId`] stamped into every buffer and
//!   kernel at creation and compared before use, so the backend only ever
//!   sees its own raw objects;
//! - **the kernel cache** ([`cache`]), one implementation for every backend;
//! - **timestamps** ([`timestamps`]): the [`SubmitReport`] is assembled here;
//! - **traffic** ([`traffic`]): submissions, commands and host reads and
//!   writes counted, for every backend alike.
//!
//! Each of these is what the hal's safety contract lists as guaranteed
//! before a backend is called.

mod cache;
pub mod ids;
pub mod timestamps;
pub mod traffic;
mod validate;

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use yamata_kernelgen::{EntryInterface, KernelSource, Specialization};

use crate::hal::{self, Bound};
use crate::{Buffer, Command, Device, DeviceInfo, Error, Kernel, Result, SubmitOptions, SubmitReport};
use cache::{KernelCache, KernelKey};
pub use ids::DeviceId;
use ids::Raw;
use validate::{validate_alloc, validate_command, validate_kernel};

/// A [`Device`] made of a backend's [`hal::Device`] and the core's checks.
pub struct CoreDevice<H: hal::Device> {
    // Field order is drop order: the cache's kernels and modules go before
    // the backend device they were made from.
    cache: Mutex<KernelCache<H::Module>>,
    hal: H,
    id: DeviceId,
    traffic: traffic::Counters,
}

impl<H: hal::Device> CoreDevice<H> {
    pub fn new(hal: H) -> Self {
        Self { cache: Mutex::new(KernelCache::default()), hal, id: DeviceId::fresh(), traffic: traffic::Counters::default() }
    }

    /// The backend device, for its own extras (e.g. building hand-written
    /// OpenCL programs).
    pub fn hal(&self) -> &H {
        &self.hal
    }

    /// Make a [`Kernel`] of a raw kernel the backend built by itself (not
    /// from a kernelgen family: e.g. a hand-written OpenCL program), after
    /// checking `interface` against the device's limits as for any kernel.
    ///
    /// # Safety
    /// `raw` was built by this device's [`hal`](CoreDevice::hal), and its
    /// arguments are exactly `interface`'s bindings (what the core validates
    /// launches against).
    pub unsafe fn adopt_kernel(&self, raw: H::Kernel, interface: EntryInterface) -> Result<Kernel> {
        validate_kernel(&interface, &self.info().caps, self.hal.float_atomics(), &self.info().name)?;
        Ok(Kernel::owned(self.id, Arc::new(Raw(raw)), interface))
    }

    fn cache(&self) -> MutexGuard<'_, KernelCache<H::Module>> {
        // The cache only ever holds complete entries: a poisoned lock is fine to reuse.
        self.cache.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The backend's buffer of `buffer`, if this device made it.
    fn bound<'b>(&self, buffer: &'b Buffer) -> Result<Bound<'b, H::Buffer>> {
        if buffer.owner() != self.id {
            return Err(Error::ForeignObject("buffer"));
        }
        let raw = buffer
            .handle()
            .as_any()
            .downcast_ref::<Raw<H::Buffer>>()
            .ok_or(Error::ForeignObject("buffer"))?;
        Ok(Bound { raw: &raw.0, size: buffer.size() })
    }

    /// The backend's kernel of `kernel`, if this device built it.
    fn own_kernel<'k>(&self, kernel: &'k Kernel) -> Result<&'k H::Kernel> {
        if kernel.owner() != self.id {
            return Err(Error::ForeignObject("kernel"));
        }
        kernel
            .handle()
            .as_any()
            .downcast_ref::<Raw<H::Kernel>>()
            .map(|raw| &raw.0)
            .ok_or(Error::ForeignObject("kernel"))
    }

    /// Check one command fully and resolve its objects to the backend's.
    fn resolve<'c>(&self, cmd: &Command<'c>) -> Result<hal::Command<'c, H>> {
        validate_command(cmd, &self.info().caps)?;
        Ok(match *cmd {
            Command::Dispatch { kernel, buffers, params, groups } => {
                let raw = self.own_kernel(kernel)?;
                let max = self.hal.max_params_bytes();
                if params.len() as u64 > max {
                    return Err(Error::InvalidLaunch {
                        kernel: kernel.name(),
                        reason: format!(
                            "a {}-byte parameter block exceeds the device's {max} bytes",
                            params.len()
                        ),
                    });
                }
                hal::Command::Dispatch {
                    kernel: raw,
                    interface: kernel.interface(),
                    buffers: buffers.iter().map(|b| self.bound(b)).collect::<Result<_>>()?,
                    params,
                    groups,
                }
            }
            Command::Fill { buffer, offset, size, value } => {
                hal::Command::Fill { buffer: self.bound(buffer)?, offset, size, value }
            }
            Command::Copy { src, src_offset, dst, dst_offset, size } => hal::Command::Copy {
                src: self.bound(src)?,
                src_offset,
                dst: self.bound(dst)?,
                dst_offset,
                size,
                same_buffer: src.same(dst),
            },
        })
    }
}

impl<H: hal::Device> std::fmt::Debug for CoreDevice<H> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let i = self.info();
        write!(f, "{} device `{}` ({})", i.backend, i.name, i.driver)
    }
}

impl<H: hal::Device> Device for CoreDevice<H> {
    fn info(&self) -> &DeviceInfo {
        self.hal.info()
    }

    fn float_atomics(&self) -> hal::FloatAtomics {
        self.hal.float_atomics()
    }

    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        validate_alloc(bytes, &self.info().caps)?;
        self.hal.check_usable()?;
        // SAFETY: the size was validated above, as the hal contract asks.
        let raw = unsafe { self.hal.alloc(bytes) }?;
        Ok(Buffer::owned(self.id, Arc::new(Raw(raw)), bytes))
    }

    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        buffer.check_range(offset, data.len() as u64)?;
        let target = self.bound(buffer)?;
        self.hal.check_usable()?;
        if data.is_empty() {
            return Ok(());
        }
        self.traffic.write(data.len());
        // SAFETY: our own live buffer; non-empty range checked and aligned above.
        unsafe { self.hal.write(target.raw, offset, data) }
    }

    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        buffer.check_range(offset, out.len() as u64)?;
        let source = self.bound(buffer)?;
        self.hal.check_usable()?;
        if out.is_empty() {
            return Ok(());
        }
        self.traffic.read(out.len());
        // SAFETY: as in `write`.
        unsafe { self.hal.read(source.raw, offset, out) }
    }

    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        self.hal.check_usable()?;
        let key = KernelKey::new(source, entry, spec);
        // Held for the build: two threads asking for the same new kernel
        // build it once.
        let mut cache = self.cache();
        if let Some(k) = cache.kernels.get(&key) {
            return Ok(k.clone());
        }
        let family = yamata_kernelgen::compile(source, spec)?;
        let interface = family.interface(entry)?;
        let info = self.info();
        validate_kernel(&interface, &info.caps, self.hal.float_atomics(), &info.name)?;
        if !cache.modules.contains_key(&key.module) {
            // SAFETY: `family` is the kernelgen output this device builds from.
            let module = unsafe { self.hal.build_module(&family) }?;
            cache.modules.insert(key.module.clone(), module);
        }
        let module = cache
            .modules
            .get(&key.module)
            .ok_or_else(|| Error::Driver { backend: info.backend, message: "module cache lost an entry".into() })?;
        // SAFETY: the module is this device's, made from `family`; the
        // interface is the entry's reflection and was checked against the
        // device's limits above.
        let raw = unsafe { self.hal.build_kernel(module, &family, &interface) }?;
        let kernel = Kernel::owned(self.id, Arc::new(Raw(raw)), interface);
        cache.kernels.insert(key, kernel.clone());
        Ok(kernel)
    }

    fn traffic(&self) -> traffic::Traffic {
        self.traffic.get()
    }

    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        // Everything is checked before anything is recorded.
        let resolved = commands.iter().map(|c| self.resolve(c)).collect::<Result<Vec<_>>>()?;
        self.hal.check_usable()?;
        if resolved.is_empty() {
            return Ok(SubmitReport::default());
        }
        self.traffic.submission(commands);
        let measured = options.timestamps && self.info().caps.timestamps;
        // SAFETY: every command was validated and resolved to this device's
        // live objects above; the list is not empty; `measured` implies the
        // device has timestamps.
        let times = unsafe { self.hal.submit(&resolved, measured) }?;
        timestamps::report(options, measured, resolved.len(), times, self.info().backend)
    }
}
