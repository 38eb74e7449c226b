//! [`VulkanDevice`]: the `yamata_compute::Device` of one physical device.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use yamata_compute::{
    validate_command, Buffer, Command, Device, DeviceInfo, Error, Kernel, KernelSource, Result,
    Specialization, SubmitOptions, SubmitReport,
};

use crate::context::{lock, DeviceContext};
use crate::instance::Instance;
use crate::memory::{check_alloc_size, VulkanBuffer};
use crate::physical::PhysicalDevice;
use crate::pipeline::VulkanKernel;
use crate::submission::{Resolved, Submitter};

/// Kernels are cached by family (name and text), entry point and the exact
/// override values (as bits: `f64` is not `Eq`).
type KernelKey = (&'static str, &'static str, String, Vec<(String, u64)>);

pub struct VulkanDevice {
    ctx: Arc<DeviceContext>,
    /// The queue, command buffer and per-submission resources: one
    /// submission at a time (uploads and downloads are submissions too).
    submitter: Mutex<Submitter>,
    kernels: Mutex<HashMap<KernelKey, Kernel>>,
}

impl VulkanDevice {
    pub(crate) fn new(instance: Arc<Instance>, physical: PhysicalDevice) -> Result<Self> {
        let ctx = Arc::new(DeviceContext::new(instance, physical)?);
        let submitter = Mutex::new(Submitter::new(&ctx)?);
        Ok(Self {
            ctx,
            submitter,
            kernels: Mutex::new(HashMap::new()),
        })
    }

    fn own<'a>(&self, buffer: &'a Buffer) -> Result<&'a VulkanBuffer> {
        let vb = buffer.backend::<VulkanBuffer>()?;
        if !Arc::ptr_eq(&vb.ctx, &self.ctx) {
            return Err(Error::ForeignObject("buffer"));
        }
        Ok(vb)
    }
}

impl Device for VulkanDevice {
    fn info(&self) -> &DeviceInfo {
        &self.ctx.physical.info
    }

    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        check_alloc_size(&self.ctx, bytes)?;
        let buffer = VulkanBuffer::storage(&self.ctx, bytes)?;
        Ok(Buffer::from_handle(Arc::new(buffer), bytes))
    }

    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        buffer.check_range(offset, data.len() as u64)?;
        let dst = self.own(buffer)?;
        if data.is_empty() {
            return Ok(());
        }
        lock(&self.submitter).write(dst, offset, data)
    }

    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        buffer.check_range(offset, out.len() as u64)?;
        let src = self.own(buffer)?;
        if out.is_empty() {
            return Ok(());
        }
        lock(&self.submitter).read(src, offset, out)
    }

    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        let key: KernelKey = (
            source.family,
            source.wgsl,
            entry.to_string(),
            spec.iter().map(|(k, v)| (k.clone(), v.to_bits())).collect(),
        );
        if let Some(k) = lock(&self.kernels).get(&key) {
            return Ok(k.clone());
        }
        // Built outside the lock: two threads asking for the same new kernel
        // both build it and the first insert wins, which is harmless.
        let (built, interface) = VulkanKernel::build(&self.ctx, source, entry, spec)?;
        let kernel = Kernel::from_handle(Arc::new(built), interface);
        Ok(lock(&self.kernels).entry(key).or_insert(kernel).clone())
    }

    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        let caps = &self.ctx.physical.info.caps;
        // Everything is checked before anything is recorded.
        let resolved = commands
            .iter()
            .map(|cmd| {
                validate_command(cmd, caps)?;
                Resolved::new(&self.ctx, cmd)
            })
            .collect::<Result<Vec<_>>>()?;
        if resolved.is_empty() {
            return Ok(SubmitReport::default());
        }
        let measure = options.timestamps && caps.timestamps;
        let times = lock(&self.submitter).submit(&resolved, measure)?;
        let command_ns = match times {
            Some(ns) => ns.into_iter().map(Some).collect(),
            // Asked for but not supported: say so per command.
            None if options.timestamps => vec![None; resolved.len()],
            None => Vec::new(),
        };
        Ok(SubmitReport { command_ns })
    }
}

impl Drop for VulkanDevice {
    fn drop(&mut self) {
        // Kernels still held by callers keep the context (and so the
        // `VkDevice`) alive; the cache's own references go now.
        lock(&self.kernels).clear();
        // SAFETY: waiting idle has no preconditions; nothing should be
        // pending, this is belt and braces before the submitter is destroyed.
        let _ = unsafe { self.ctx.device.device_wait_idle() };
    }
}
