//! Buffers: a `VkBuffer` bound to memory from gpu-allocator.
//!
//! Storage buffers (what [`yamata_compute::Buffer`] wraps) live in device-local
//! memory and are reached from the host only through staging buffers and copy
//! commands; staging and uniform buffers are host-visible and mapped.

use std::fmt;
use std::sync::Arc;

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use yamata_compute::Result;

use crate::context::DeviceContext;
use crate::error::{alloc_failed, allocator_failed, driver_msg};

/// Usage of the buffers kernels bind: storage, and both ends of copies
/// (uploads, downloads, `Command::Copy`, `Command::Fill`).
pub(crate) const STORAGE_USAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::from_raw(
    vk::BufferUsageFlags::STORAGE_BUFFER.as_raw()
        | vk::BufferUsageFlags::TRANSFER_SRC.as_raw()
        | vk::BufferUsageFlags::TRANSFER_DST.as_raw(),
);

/// One buffer and its memory; freed on drop.
pub struct VulkanBuffer {
    pub(crate) ctx: Arc<DeviceContext>,
    pub(crate) buffer: vk::Buffer,
    /// `None` only while dropping.
    allocation: Option<Allocation>,
    size: u64,
}

impl VulkanBuffer {
    pub(crate) fn new(
        ctx: &Arc<DeviceContext>,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
        name: &str,
    ) -> Result<Self> {
        let device = &ctx.device;
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid device, size > 0 (callers check), usage non-empty.
        let buffer = unsafe { device.create_buffer(&info, None) }
            .map_err(|e| alloc_failed(ctx.name(), size, "vkCreateBuffer", e))?;
        // SAFETY: `buffer` was just created from `device`.
        let requirements = unsafe { device.get_buffer_memory_requirements(buffer) };
        let allocated = match ctx.allocator().as_mut() {
            Some(allocator) => allocator
                .allocate(&AllocationCreateDesc {
                    name,
                    requirements,
                    location,
                    linear: true,
                    allocation_scheme: AllocationScheme::GpuAllocatorManaged,
                })
                .map_err(|e| allocator_failed(ctx.name(), size, e)),
            None => Err(driver_msg("the device is being destroyed")),
        };
        let allocation = match allocated {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: not bound, not in use.
                unsafe { device.destroy_buffer(buffer, None) };
                return Err(e);
            }
        };
        // SAFETY: memory from this device's allocator, sized and aligned per
        // the buffer's requirements.
        let bound =
            unsafe { device.bind_buffer_memory(buffer, allocation.memory(), allocation.offset()) };
        let this = Self {
            ctx: Arc::clone(ctx),
            buffer,
            allocation: Some(allocation),
            size,
        };
        // On failure `this` drops, which destroys the buffer and frees the memory.
        bound.map_err(|e| alloc_failed(ctx.name(), size, "vkBindBufferMemory", e))?;
        Ok(this)
    }

    /// A device-local storage buffer for [`yamata_compute::Buffer`] (`size`
    /// is non-zero and within the device's limits: the core checked it).
    pub(crate) fn storage(ctx: &Arc<DeviceContext>, size: u64) -> Result<Self> {
        Self::new(
            ctx,
            size,
            STORAGE_USAGE,
            MemoryLocation::GpuOnly,
            "yamata storage buffer",
        )
    }

    pub(crate) fn size(&self) -> u64 {
        self.size
    }

    /// The mapped bytes of a host-visible buffer (gpu-allocator picks
    /// host-coherent memory for `CpuToGpu`/`GpuToCpu`, so no flush or
    /// invalidate is needed).
    pub(crate) fn mapped(&mut self) -> Result<&mut [u8]> {
        self.allocation
            .as_mut()
            .and_then(Allocation::mapped_slice_mut)
            .ok_or_else(|| driver_msg("a host-visible buffer is not mapped"))
    }
}

impl Drop for VulkanBuffer {
    fn drop(&mut self) {
        // SAFETY: every use of a buffer is inside a submission that has been
        // waited for, so the device no longer uses it.
        unsafe { self.ctx.device.destroy_buffer(self.buffer, None) };
        if let Some(allocation) = self.allocation.take() {
            if let Some(allocator) = self.ctx.allocator().as_mut() {
                if let Err(e) = allocator.free(allocation) {
                    tracing::warn!("freeing a {}-byte buffer: {e}", self.size);
                }
            }
        }
    }
}

impl fmt::Debug for VulkanBuffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VulkanBuffer")
            .field("device", &self.ctx.name())
            .field("buffer", &self.buffer)
            .field("size", &self.size)
            .finish()
    }
}

/// A host-visible buffer that grows to the largest size asked of it:
/// staging for uploads and downloads, and the per-submission uniform block.
pub(crate) struct HostBuffer {
    usage: vk::BufferUsageFlags,
    location: MemoryLocation,
    name: &'static str,
    buffer: Option<VulkanBuffer>,
}

impl HostBuffer {
    pub(crate) fn new(
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
        name: &'static str,
    ) -> Self {
        Self {
            usage,
            location,
            name,
            buffer: None,
        }
    }

    /// A buffer of at least `size` bytes (reallocated, larger, when the
    /// current one is smaller). Only call between submissions: the old
    /// buffer is destroyed at once.
    pub(crate) fn at_least(
        &mut self,
        ctx: &Arc<DeviceContext>,
        size: u64,
    ) -> Result<&mut VulkanBuffer> {
        let current = self.buffer.as_ref().map_or(0, VulkanBuffer::size);
        if current < size {
            self.buffer = None;
            // Doubling amortises growth; past the staging chunk size only
            // what is asked for (transfers never ask for more than a chunk).
            let doubled = current
                .saturating_mul(2)
                .min(crate::submission::MAX_STAGING_BYTES);
            let grown = size.max(doubled).max(64 << 10);
            self.buffer = Some(VulkanBuffer::new(
                ctx,
                grown,
                self.usage,
                self.location,
                self.name,
            )?);
        }
        self.buffer
            .as_mut()
            .ok_or_else(|| driver_msg("host buffer missing"))
    }
}
