//! Recording and running submissions.
//!
//! One device has one [`Submitter`] behind a lock: a command pool with one
//! command buffer, a fence, and the per-submission resources that are reset
//! rather than reallocated (descriptor pool, timestamp query pool, the
//! uniform block, staging buffers). Every call waits for its submission, so
//! reusing them on the next call is safe.
//!
//! Synchronisation: a full compute + transfer memory barrier before every
//! command, *including the first*: the first one orders the submission after
//! the previous one (an upload, a download, another `submit`), which Vulkan
//! does not do by itself across queue submissions.

use std::sync::Arc;

use ash::vk;
use gpu_allocator::MemoryLocation;
use yamata_compute::hal;
use yamata_compute::Result;

use crate::context::DeviceContext;
use crate::device::VulkanHal;
use crate::error::{driver, driver_msg};
use crate::memory::{HostBuffer, VulkanBuffer};

/// Largest staging buffer; bigger transfers go in chunks of this size.
pub(crate) const MAX_STAGING_BYTES: u64 = 16 << 20;

const SHADER_AND_TRANSFER: vk::PipelineStageFlags = vk::PipelineStageFlags::from_raw(
    vk::PipelineStageFlags::COMPUTE_SHADER.as_raw() | vk::PipelineStageFlags::TRANSFER.as_raw(),
);

/// A validated command of this backend.
type Cmd<'a> = hal::Command<'a, VulkanHal>;

/// Per-device submission state; see the module docs.
pub(crate) struct Submitter {
    ctx: Arc<DeviceContext>,
    pool: vk::CommandPool,
    command_buffer: vk::CommandBuffer,
    fence: vk::Fence,
    descriptors: DescriptorArena,
    queries: QueryArena,
    uniforms: HostBuffer,
    upload: HostBuffer,
    download: HostBuffer,
}

impl Submitter {
    pub(crate) fn new(ctx: &Arc<DeviceContext>) -> Result<Self> {
        let device = &ctx.device;
        let mut this = Self {
            ctx: Arc::clone(ctx),
            pool: vk::CommandPool::null(),
            command_buffer: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            descriptors: DescriptorArena::default(),
            queries: QueryArena::default(),
            uniforms: HostBuffer::new(
                vk::BufferUsageFlags::UNIFORM_BUFFER,
                MemoryLocation::CpuToGpu,
                "yamata uniform block",
            ),
            upload: HostBuffer::new(
                vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::CpuToGpu,
                "yamata upload staging",
            ),
            download: HostBuffer::new(
                vk::BufferUsageFlags::TRANSFER_DST,
                MemoryLocation::GpuToCpu,
                "yamata download staging",
            ),
        };
        // An early return drops `this`, destroying what exists so far.
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(ctx.physical.queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device and create infos throughout.
        this.pool = unsafe { device.create_command_pool(&pool_info, None) }
            .map_err(|e| driver("vkCreateCommandPool", e))?;
        let alloc_info = vk::CommandBufferAllocateInfo::default()
            .command_pool(this.pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: as above.
        this.command_buffer = unsafe { device.allocate_command_buffers(&alloc_info) }
            .map_err(|e| driver("vkAllocateCommandBuffers", e))?
            .first()
            .copied()
            .ok_or_else(|| driver_msg("vkAllocateCommandBuffers returned no command buffer"))?;
        // SAFETY: as above.
        this.fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }
            .map_err(|e| driver("vkCreateFence", e))?;
        Ok(this)
    }

    /// Record with `record`, submit, and wait. The command buffer is reset
    /// first, so one that an earlier error left half-recorded is fine.
    fn run(
        &mut self,
        record: impl FnOnce(&ash::Device, vk::CommandBuffer) -> Result<()>,
    ) -> Result<()> {
        let device = &self.ctx.device;
        let cb = self.command_buffer;
        // SAFETY: the command buffer is not pending (every submission is
        // waited for before `run` returns), and only this (locked) object
        // records into it or submits to the queue.
        unsafe {
            device
                .reset_command_buffer(cb, vk::CommandBufferResetFlags::empty())
                .map_err(|e| driver("vkResetCommandBuffer", e))?;
            let begin = vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            device
                .begin_command_buffer(cb, &begin)
                .map_err(|e| driver("vkBeginCommandBuffer", e))?;
        }
        record(device, cb)?;
        let cbs = [cb];
        let submit = [vk::SubmitInfo::default().command_buffers(&cbs)];
        // SAFETY: as above; the fence is unsignalled after the reset.
        unsafe {
            device
                .end_command_buffer(cb)
                .map_err(|e| driver("vkEndCommandBuffer", e))?;
            device
                .reset_fences(&[self.fence])
                .map_err(|e| driver("vkResetFences", e))?;
            device
                .queue_submit(self.ctx.queue(), &submit, self.fence)
                .map_err(|e| driver("vkQueueSubmit", e))?;
            device
                .wait_for_fences(&[self.fence], true, u64::MAX)
                .map_err(|e| driver("vkWaitForFences", e))?;
        }
        Ok(())
    }

    /// Upload `data` into `dst` at `offset` through the staging buffer.
    pub(crate) fn write(&mut self, dst: &VulkanBuffer, offset: u64, data: &[u8]) -> Result<()> {
        for (start, chunk) in chunks(data.len()) {
            let staging = self.upload.at_least(&self.ctx, chunk as u64)?;
            staging
                .mapped()?
                .get_mut(..chunk)
                .ok_or_else(|| driver_msg("staging buffer smaller than asked for"))?
                .copy_from_slice(&data[start..start + chunk]);
            let src = staging.buffer;
            let region = [vk::BufferCopy::default()
                .src_offset(0)
                .dst_offset(offset + start as u64)
                .size(chunk as u64)];
            self.run(|device, cb| {
                // SAFETY: recording into `cb`; both buffers are alive and
                // the region lies in both (checked by the caller and `at_least`).
                unsafe {
                    full_barrier(device, cb);
                    device.cmd_copy_buffer(cb, src, dst.buffer, &region);
                }
                Ok(())
            })?;
        }
        Ok(())
    }

    /// Download `out.len()` bytes of `src` from `offset`.
    pub(crate) fn read(&mut self, src: &VulkanBuffer, offset: u64, out: &mut [u8]) -> Result<()> {
        for (start, chunk) in chunks(out.len()) {
            let staging = self.download.at_least(&self.ctx, chunk as u64)?.buffer;
            let region = [vk::BufferCopy::default()
                .src_offset(offset + start as u64)
                .dst_offset(0)
                .size(chunk as u64)];
            self.run(|device, cb| {
                // SAFETY: as in `write`. The last barrier makes the copy's
                // writes visible to the host, which a fence alone does not.
                unsafe {
                    full_barrier(device, cb);
                    device.cmd_copy_buffer(cb, src.buffer, staging, &region);
                    let to_host = [vk::MemoryBarrier::default()
                        .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                        .dst_access_mask(vk::AccessFlags::HOST_READ)];
                    device.cmd_pipeline_barrier(
                        cb,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::PipelineStageFlags::HOST,
                        vk::DependencyFlags::empty(),
                        &to_host,
                        &[],
                        &[],
                    );
                }
                Ok(())
            })?;
            let staging = self.download.at_least(&self.ctx, chunk as u64)?;
            let mapped = staging
                .mapped()?
                .get(..chunk)
                .ok_or_else(|| driver_msg("staging buffer smaller than asked for"))?;
            out[start..start + chunk].copy_from_slice(mapped);
        }
        Ok(())
    }

    /// Record `commands` into one command buffer, run it and wait. With
    /// `timestamps`, returns each command's device nanoseconds.
    pub(crate) fn submit(
        &mut self,
        commands: &[Cmd<'_>],
        timestamps: bool,
    ) -> Result<Vec<Option<u64>>> {
        let uniforms = self.upload_params(commands)?;
        let sets = self.write_descriptor_sets(commands, &uniforms)?;
        let query_count = 2 * commands.len() as u32;
        let query_pool = if timestamps {
            Some(self.queries.at_least(&self.ctx.device, query_count)?)
        } else {
            None
        };
        self.run(|device, cb| {
            // SAFETY: recording into `cb`. Every handle is alive for the
            // whole submission (the core holds the buffers and kernels; the
            // pools and uniform block belong to `self`), and every range was
            // validated by the core before we got here.
            unsafe { record_commands(device, cb, commands, &sets, query_pool) };
            Ok(())
        })?;
        match query_pool {
            Some(pool) => self.read_timestamps(pool, query_count),
            None => Ok(Vec::new()),
        }
    }

    /// The uniform block: every dispatch's parameters at aligned offsets in
    /// one host-visible buffer.
    fn upload_params(&mut self, commands: &[Cmd<'_>]) -> Result<UniformBlock> {
        let align = self.ctx.physical.min_uniform_offset_alignment;
        let mut offsets = Vec::with_capacity(commands.len());
        let mut uniform_bytes = 0u64;
        for cmd in commands {
            match cmd {
                Cmd::Dispatch { params, .. } if !params.is_empty() => {
                    offsets.push(Some(uniform_bytes));
                    uniform_bytes += (params.len() as u64).div_ceil(align) * align;
                }
                _ => offsets.push(None),
            }
        }
        if uniform_bytes == 0 {
            return Ok(UniformBlock { buffer: vk::Buffer::null(), offsets });
        }
        let ub = self.uniforms.at_least(&self.ctx, uniform_bytes)?;
        let mapped = ub.mapped()?;
        for (cmd, offset) in commands.iter().zip(&offsets) {
            if let (Cmd::Dispatch { params, .. }, Some(offset)) = (cmd, offset) {
                let at = *offset as usize;
                mapped
                    .get_mut(at..at + params.len())
                    .ok_or_else(|| driver_msg("uniform block smaller than asked for"))?
                    .copy_from_slice(params);
            }
        }
        Ok(UniformBlock { buffer: ub.buffer, offsets })
    }

    /// One descriptor set per dispatch (null for other commands and for
    /// kernels without bindings), written before recording: they must not
    /// change while the command buffer is pending, and are not.
    fn write_descriptor_sets(
        &mut self,
        commands: &[Cmd<'_>],
        uniforms: &UniformBlock,
    ) -> Result<Vec<vk::DescriptorSet>> {
        let device = &self.ctx.device;
        let mut need = DescriptorNeed::default();
        for cmd in commands {
            if let Cmd::Dispatch { interface, .. } = cmd {
                need.add(interface);
            }
        }
        self.descriptors.prepare(device, need)?;
        let mut sets = Vec::with_capacity(commands.len());
        for (cmd, uniform_offset) in commands.iter().zip(&uniforms.offsets) {
            let set = match cmd {
                Cmd::Dispatch { kernel, interface, buffers, params, .. }
                    if !interface.bindings.is_empty() =>
                {
                    let set = self.descriptors.allocate(device, kernel.set_layout)?;
                    let uniform = vk::DescriptorBufferInfo::default()
                        .buffer(uniforms.buffer)
                        .offset(uniform_offset.unwrap_or(0))
                        .range(params.len() as u64);
                    write_descriptor_set(device, set, interface, buffers, uniform)?;
                    set
                }
                _ => vk::DescriptorSet::null(),
            };
            sets.push(set);
        }
        Ok(sets)
    }

    /// Each command's nanoseconds from its (begin, end) query pair, once the
    /// submission that wrote them has been waited for.
    fn read_timestamps(&self, pool: vk::QueryPool, query_count: u32) -> Result<Vec<Option<u64>>> {
        let mut ticks = vec![0u64; query_count as usize];
        // SAFETY: the queries were written by the submission just waited for.
        unsafe {
            self.ctx.device.get_query_pool_results(
                pool,
                0,
                &mut ticks,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .map_err(|e| driver("vkGetQueryPoolResults", e))?;
        let bits = self.ctx.physical.timestamp_valid_bits;
        let mask = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
        let period = f64::from(self.ctx.physical.timestamp_period);
        Ok(ticks
            .chunks_exact(2)
            .map(|t| {
                // Counters wrap at `timestamp_valid_bits`.
                let elapsed = t[1].wrapping_sub(t[0]) & mask;
                Some((elapsed as f64 * period).round() as u64)
            })
            .collect())
    }
}

/// The submission's parameter buffer and, per command, where its block starts.
struct UniformBlock {
    buffer: vk::Buffer,
    offsets: Vec<Option<u64>>,
}

/// Point `set` at a dispatch's buffers, in the order of the interface's
/// storage bindings, and its uniform binding at `uniform`.
fn write_descriptor_set(
    device: &ash::Device,
    set: vk::DescriptorSet,
    interface: &yamata_compute::EntryInterface,
    buffers: &[hal::Bound<'_, VulkanBuffer>],
    uniform: vk::DescriptorBufferInfo,
) -> Result<()> {
    let mut storage = buffers.iter();
    let infos: Vec<(u32, vk::DescriptorType, vk::DescriptorBufferInfo)> = interface
        .bindings
        .iter()
        .map(|b| {
            if b.kind == yamata_kernelgen::BindingKind::Uniform {
                Ok((b.binding, vk::DescriptorType::UNIFORM_BUFFER, uniform))
            } else {
                let buf = storage
                    .next()
                    .ok_or_else(|| driver_msg("fewer buffers than storage bindings"))?;
                let info = vk::DescriptorBufferInfo::default()
                    .buffer(buf.raw.buffer)
                    .offset(0)
                    .range(vk::WHOLE_SIZE);
                Ok((b.binding, vk::DescriptorType::STORAGE_BUFFER, info))
            }
        })
        .collect::<Result<_>>()?;
    let writes: Vec<_> = infos
        .iter()
        .map(|(binding, ty, info)| {
            vk::WriteDescriptorSet::default()
                .dst_set(set)
                .dst_binding(*binding)
                .descriptor_type(*ty)
                .buffer_info(std::slice::from_ref(info))
        })
        .collect();
    // SAFETY: the set is fresh from this submission's pool; every buffer is
    // alive and matches its binding's type.
    unsafe { device.update_descriptor_sets(&writes, &[]) };
    Ok(())
}

/// Record every command, each after a full barrier and, with a query pool,
/// between two timestamps (bottom of pipe: written once everything before
/// has finished, so begin..end is the command alone).
///
/// # Safety
/// `cb` is recording; every object is alive until the submission is waited
/// for; the commands were validated by the core; `sets` has one entry per
/// command and `pool`, if any, at least two queries per command.
unsafe fn record_commands(
    device: &ash::Device,
    cb: vk::CommandBuffer,
    commands: &[Cmd<'_>],
    sets: &[vk::DescriptorSet],
    pool: Option<vk::QueryPool>,
) {
    let stamp = |query: u32| {
        if let Some(pool) = pool {
            // SAFETY: per this function's contract.
            unsafe {
                device.cmd_write_timestamp(cb, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, query)
            };
        }
    };
    // SAFETY: per this function's contract.
    unsafe {
        if let Some(pool) = pool {
            device.cmd_reset_query_pool(cb, pool, 0, 2 * commands.len() as u32);
        }
        for (i, (cmd, set)) in commands.iter().zip(sets).enumerate() {
            full_barrier(device, cb);
            stamp(2 * i as u32);
            record_command(device, cb, cmd, *set);
            stamp(2 * i as u32 + 1);
        }
    }
}

/// Record one command.
///
/// # Safety
/// As [`record_commands`]; `set` is the dispatch's descriptor set (or null).
unsafe fn record_command(device: &ash::Device, cb: vk::CommandBuffer, cmd: &Cmd<'_>, set: vk::DescriptorSet) {
    // SAFETY: per this function's contract.
    unsafe {
        match *cmd {
            Cmd::Dispatch { kernel, groups, .. } => {
                device.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, kernel.pipeline);
                if set != vk::DescriptorSet::null() {
                    device.cmd_bind_descriptor_sets(
                        cb,
                        vk::PipelineBindPoint::COMPUTE,
                        kernel.pipeline_layout,
                        0,
                        &[set],
                        &[],
                    );
                }
                device.cmd_dispatch(cb, groups[0], groups[1], groups[2]);
            }
            // Zero-byte fills and copies are valid commands that do nothing;
            // Vulkan requires a non-zero size, so record nothing.
            Cmd::Fill { buffer, offset, size, value } if size > 0 => {
                device.cmd_fill_buffer(cb, buffer.raw.buffer, offset, size, value);
            }
            Cmd::Copy { src, src_offset, dst, dst_offset, size, .. } if size > 0 => {
                let region = [vk::BufferCopy { src_offset, dst_offset, size }];
                device.cmd_copy_buffer(cb, src.raw.buffer, dst.raw.buffer, &region);
            }
            Cmd::Fill { .. } | Cmd::Copy { .. } => {}
        }
    }
}

impl Drop for Submitter {
    fn drop(&mut self) {
        let device = &self.ctx.device;
        // SAFETY: nothing is pending (every submission was waited for, and
        // the device waits idle before dropping this); null handles are no-ops.
        unsafe {
            let _ = device.device_wait_idle();
            self.descriptors.destroy(device);
            self.queries.destroy(device);
            device.destroy_fence(self.fence, None);
            // Frees the command buffer with it.
            device.destroy_command_pool(self.pool, None);
        }
    }
}

/// Every earlier compute and transfer write is visible to every later
/// compute and transfer access.
unsafe fn full_barrier(device: &ash::Device, cb: vk::CommandBuffer) {
    let barrier = [vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
        .dst_access_mask(
            vk::AccessFlags::SHADER_READ
                | vk::AccessFlags::SHADER_WRITE
                | vk::AccessFlags::UNIFORM_READ
                | vk::AccessFlags::TRANSFER_READ
                | vk::AccessFlags::TRANSFER_WRITE,
        )];
    // SAFETY: the caller is recording into `cb`.
    unsafe {
        device.cmd_pipeline_barrier(
            cb,
            SHADER_AND_TRANSFER,
            SHADER_AND_TRANSFER,
            vk::DependencyFlags::empty(),
            &barrier,
            &[],
            &[],
        );
    }
}

/// `(start, len)` pieces of a transfer of `len` bytes, each at most
/// [`MAX_STAGING_BYTES`].
fn chunks(len: usize) -> impl Iterator<Item = (usize, usize)> {
    let step = MAX_STAGING_BYTES as usize;
    (0..len)
        .step_by(step)
        .map(move |start| (start, step.min(len - start)))
}

/// Descriptors one submission needs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct DescriptorNeed {
    sets: u32,
    storage: u32,
    uniform: u32,
}

impl DescriptorNeed {
    fn add(&mut self, interface: &yamata_compute::EntryInterface) {
        if interface.bindings.is_empty() {
            return;
        }
        self.sets += 1;
        for b in &interface.bindings {
            if b.kind == yamata_kernelgen::BindingKind::Uniform {
                self.uniform += 1;
            } else {
                self.storage += 1;
            }
        }
    }
    fn fits_in(&self, capacity: &DescriptorNeed) -> bool {
        self.sets <= capacity.sets
            && self.storage <= capacity.storage
            && self.uniform <= capacity.uniform
    }
}

/// A descriptor pool reset at every submission, recreated larger when a
/// submission needs more than it holds.
#[derive(Default)]
struct DescriptorArena {
    pool: vk::DescriptorPool,
    capacity: DescriptorNeed,
}

impl DescriptorArena {
    fn prepare(&mut self, device: &ash::Device, need: DescriptorNeed) -> Result<()> {
        if need.sets == 0 {
            return Ok(());
        }
        if self.pool != vk::DescriptorPool::null() && need.fits_in(&self.capacity) {
            // SAFETY: no set from the pool is in use (the last submission was waited for).
            return unsafe {
                device.reset_descriptor_pool(self.pool, vk::DescriptorPoolResetFlags::empty())
            }
            .map_err(|e| driver("vkResetDescriptorPool", e));
        }
        // SAFETY: as above.
        unsafe { self.destroy(device) };
        let grow = |n: u32, old: u32| n.max(old.saturating_mul(2)).max(16);
        let capacity = DescriptorNeed {
            sets: grow(need.sets, self.capacity.sets),
            storage: grow(need.storage, self.capacity.storage),
            uniform: grow(need.uniform, self.capacity.uniform),
        };
        let sizes = [
            vk::DescriptorPoolSize {
                ty: vk::DescriptorType::STORAGE_BUFFER,
                descriptor_count: capacity.storage,
            },
            vk::DescriptorPoolSize {
                ty: vk::DescriptorType::UNIFORM_BUFFER,
                descriptor_count: capacity.uniform,
            },
        ];
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(capacity.sets)
            .pool_sizes(&sizes);
        // SAFETY: valid device and create info.
        self.pool = unsafe { device.create_descriptor_pool(&info, None) }
            .map_err(|e| driver("vkCreateDescriptorPool", e))?;
        self.capacity = capacity;
        Ok(())
    }

    fn allocate(
        &mut self,
        device: &ash::Device,
        layout: vk::DescriptorSetLayout,
    ) -> Result<vk::DescriptorSet> {
        let layouts = [layout];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized for this submission by `prepare`.
        unsafe { device.allocate_descriptor_sets(&info) }
            .map_err(|e| driver("vkAllocateDescriptorSets", e))?
            .first()
            .copied()
            .ok_or_else(|| driver_msg("vkAllocateDescriptorSets returned no set"))
    }

    /// # Safety
    /// No set from the pool may be in use.
    unsafe fn destroy(&mut self, device: &ash::Device) {
        // SAFETY: per the contract; null is a no-op.
        unsafe { device.destroy_descriptor_pool(self.pool, None) };
        self.pool = vk::DescriptorPool::null();
    }
}

/// A timestamp query pool, recreated larger when a submission has more
/// commands than it has room for.
#[derive(Default)]
struct QueryArena {
    pool: vk::QueryPool,
    capacity: u32,
}

impl QueryArena {
    fn at_least(&mut self, device: &ash::Device, queries: u32) -> Result<vk::QueryPool> {
        let queries = queries.max(2);
        if self.pool == vk::QueryPool::null() || self.capacity < queries {
            // SAFETY: no submission using the pool is pending.
            unsafe { self.destroy(device) };
            let capacity = queries.max(self.capacity.saturating_mul(2)).max(64);
            let info = vk::QueryPoolCreateInfo::default()
                .query_type(vk::QueryType::TIMESTAMP)
                .query_count(capacity);
            // SAFETY: valid device and create info.
            self.pool = unsafe { device.create_query_pool(&info, None) }
                .map_err(|e| driver("vkCreateQueryPool", e))?;
            self.capacity = capacity;
        }
        Ok(self.pool)
    }

    /// # Safety
    /// No submission using the pool may be pending.
    unsafe fn destroy(&mut self, device: &ash::Device) {
        // SAFETY: per the contract; null is a no-op.
        unsafe { device.destroy_query_pool(self.pool, None) };
        self.pool = vk::QueryPool::null();
    }
}
