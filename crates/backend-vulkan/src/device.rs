//! [`VulkanHal`]: the [`hal::Device`] of one physical device; the
//! `yamata_compute::Device` users see is a [`VulkanDevice`], the
//! [`CoreDevice`] of it, which validates everything before any of this runs.

use std::sync::{Arc, Mutex};

use yamata_compute::hal::{self, FloatAtomics, FloatAtomicsPolicy};
use yamata_compute::kernelgen::CompiledFamily;
use yamata_compute::{CoreDevice, DeviceInfo, EntryInterface, Result};

use crate::context::{lock, DeviceContext};
use crate::instance::Instance;
use crate::memory::VulkanBuffer;
use crate::physical::PhysicalDevice;
use crate::pipeline::VulkanKernel;
use crate::submission::Submitter;

/// A Vulkan device as users see it.
pub type VulkanDevice = CoreDevice<VulkanHal>;

/// One Vulkan device as the core drives it.
pub struct VulkanHal {
    ctx: Arc<DeviceContext>,
    /// The queue, command buffer and per-submission resources: one
    /// submission at a time (uploads and downloads are submissions too).
    submitter: Mutex<Submitter>,
    /// Native where the device has `shaderBufferFloat32AtomicAdd` and the
    /// policy allows it; kernelgen's compare-exchange loops otherwise.
    float_atomics: FloatAtomics,
}

impl VulkanHal {
    pub(crate) fn new(instance: Arc<Instance>, physical: PhysicalDevice, policy: FloatAtomicsPolicy) -> Result<Self> {
        let float_atomics = FloatAtomics::choose(physical.info.caps.float_atomics, policy);
        let ctx = Arc::new(DeviceContext::new(instance, physical)?);
        let submitter = Mutex::new(Submitter::new(&ctx)?);
        Ok(Self { ctx, submitter, float_atomics })
    }
}

impl std::fmt::Debug for VulkanHal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "VulkanDevice({})", self.ctx.name())
    }
}

// SAFETY: the implementation keeps the hal contract: storage buffers are
// exactly the size asked for; every call records into one command buffer
// with a full barrier before each command (the first one included, which
// orders it after the previous call) and waits on its fence before
// returning; timestamps are one (begin, end) query pair per command; buffers
// and kernels hold the `DeviceContext` (so the `VkDevice`) alive.
unsafe impl hal::Device for VulkanHal {
    type Buffer = VulkanBuffer;
    /// SPIR-V is written per entry point; what the entry points share is the
    /// family with its float atomics lowered, where the device emulates
    /// them and the family has any (`None`: build from the family as given).
    type Module = Option<CompiledFamily>;
    type Kernel = VulkanKernel;

    fn info(&self) -> &DeviceInfo {
        &self.ctx.physical.info
    }

    fn float_atomics(&self) -> FloatAtomics {
        self.float_atomics
    }

    fn max_params_bytes(&self) -> u64 {
        self.ctx.physical.max_uniform_range
    }

    unsafe fn alloc(&self, bytes: u64) -> Result<VulkanBuffer> {
        VulkanBuffer::storage(&self.ctx, bytes)
    }

    unsafe fn write(&self, buffer: &VulkanBuffer, offset: u64, data: &[u8]) -> Result<()> {
        lock(&self.submitter).write(buffer, offset, data)
    }

    unsafe fn read(&self, buffer: &VulkanBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        lock(&self.submitter).read(buffer, offset, out)
    }

    unsafe fn build_module(&self, family: &CompiledFamily) -> Result<Option<CompiledFamily>> {
        if self.float_atomics != FloatAtomics::Emulated {
            return Ok(None);
        }
        let lowered = family.lower_float_atomics()?;
        Ok(lowered.float_atomics_lowered().then_some(lowered))
    }

    unsafe fn build_kernel(
        &self,
        module: &Option<CompiledFamily>,
        family: &CompiledFamily,
        interface: &EntryInterface,
    ) -> Result<VulkanKernel> {
        // The lowered family reflects the same interface (kernelgen's
        // tests/float_atomics.rs checks it for every build).
        VulkanKernel::build(&self.ctx, module.as_ref().unwrap_or(family), interface)
    }

    unsafe fn submit(
        &self,
        commands: &[hal::Command<'_, Self>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        lock(&self.submitter).submit(commands, timestamps)
    }
}

impl Drop for VulkanHal {
    fn drop(&mut self) {
        // SAFETY: waiting idle has no preconditions; nothing should be
        // pending, this is belt and braces before the submitter is destroyed.
        let _ = unsafe { self.ctx.device.device_wait_idle() };
    }
}
