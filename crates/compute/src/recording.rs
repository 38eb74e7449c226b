//! Building one submission out of many commands.
//!
//! [`Command`] borrows everything (so backends never copy), which makes it
//! awkward to build lists of commands in helper functions. A [`Recording`]
//! owns the small parts (parameter bytes, buffer lists) and hands out the
//! borrowed commands when submitted.

use crate::{groups_for, Buffer, Command, Device, Kernel, Result, SubmitOptions, SubmitReport};

enum Item<'a> {
    Dispatch { kernel: &'a Kernel, buffers: Vec<&'a Buffer>, params: Vec<u8>, groups: [u32; 3] },
    Fill { buffer: &'a Buffer, offset: u64, size: u64, value: u32 },
    Copy { src: &'a Buffer, src_offset: u64, dst: &'a Buffer, dst_offset: u64, size: u64 },
}

/// An ordered list of commands for one [`Device::submit`].
#[derive(Default)]
pub struct Recording<'a> {
    items: Vec<Item<'a>>,
}

impl<'a> Recording<'a> {
    pub fn new() -> Self {
        Self { items: Vec::new() }
    }

    /// Number of commands recorded.
    pub fn len(&self) -> usize {
        self.items.len()
    }
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Dispatch `kernel` over an explicit grid of workgroups.
    pub fn dispatch<P: bytemuck::NoUninit>(
        &mut self,
        kernel: &'a Kernel,
        buffers: &[&'a Buffer],
        params: &P,
        groups: [u32; 3],
    ) -> &mut Self {
        self.items.push(Item::Dispatch {
            kernel,
            buffers: buffers.to_vec(),
            params: bytemuck::bytes_of(params).to_vec(),
            groups,
        });
        self
    }

    /// Dispatch a grid-stride kernel over `items` work items: as many
    /// workgroups as cover them, capped at the device's limit (the kernels
    /// loop over the grid, so a capped grid still covers every item).
    pub fn dispatch_items<P: bytemuck::NoUninit>(
        &mut self,
        device: &dyn Device,
        kernel: &'a Kernel,
        buffers: &[&'a Buffer],
        params: &P,
        items: u64,
    ) -> &mut Self {
        let per_group = kernel.workgroup_size()[0];
        let groups = groups_for(items, per_group, device.info().caps.max_workgroups[0]);
        self.dispatch(kernel, buffers, params, [groups, 1, 1])
    }

    /// A dispatch with no parameter block.
    pub fn dispatch_without_params(
        &mut self,
        kernel: &'a Kernel,
        buffers: &[&'a Buffer],
        groups: [u32; 3],
    ) -> &mut Self {
        self.items.push(Item::Dispatch { kernel, buffers: buffers.to_vec(), params: Vec::new(), groups });
        self
    }

    /// Fill the whole buffer with a 32-bit pattern.
    pub fn fill(&mut self, buffer: &'a Buffer, value: u32) -> &mut Self {
        self.items.push(Item::Fill { buffer, offset: 0, size: buffer.size(), value });
        self
    }

    pub fn copy(&mut self, src: &'a Buffer, dst: &'a Buffer, size: u64) -> &mut Self {
        self.items.push(Item::Copy { src, src_offset: 0, dst, dst_offset: 0, size });
        self
    }

    /// Append another recording's commands.
    pub fn extend(&mut self, other: Recording<'a>) -> &mut Self {
        self.items.extend(other.items);
        self
    }

    /// The commands, borrowing from this recording.
    pub fn commands(&self) -> Vec<Command<'_>> {
        self.items
            .iter()
            .map(|item| match item {
                Item::Dispatch { kernel, buffers, params, groups } => {
                    Command::Dispatch { kernel, buffers, params, groups: *groups }
                }
                &Item::Fill { buffer, offset, size, value } => Command::Fill { buffer, offset, size, value },
                &Item::Copy { src, src_offset, dst, dst_offset, size } => {
                    Command::Copy { src, src_offset, dst, dst_offset, size }
                }
            })
            .collect()
    }

    /// Run everything as one submission.
    pub fn submit(&self, device: &dyn Device, options: SubmitOptions) -> Result<SubmitReport> {
        device.submit(&self.commands(), options)
    }
}
