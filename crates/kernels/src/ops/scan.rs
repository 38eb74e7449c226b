//! `kernels/scan.wgsl`: exclusive prefix sum of u32, any length.

use yamata_compute::{Device, Error, Recording, Result, Specialization, TypedBuffer};

use crate::array::ArrayOf;
use crate::entry::{EntryPoint, TypedKernel};
use crate::scan::{AddBlockOffsets, ScanBlocks};
pub use crate::scan::{OffsetParams, ScanParams};

/// A scan of up to `capacity` elements, with its scratch buffers: one level
/// of block sums per factor of the block size (3 levels cover 16M elements
/// with 256-wide blocks).
pub struct ExclusiveScan {
    scan_blocks: TypedKernel<ScanBlocks<'static>>,
    add_offsets: TypedKernel<AddBlockOffsets<'static>>,
    block: u32,
    max_groups_x: u32,
    capacity: u32,
    /// Per level k >= 1: (scanned block sums of level k-1, block sums of level k).
    levels: Vec<(TypedBuffer<u32>, TypedBuffer<u32>)>,
    /// Block sums of level 0.
    sums0: TypedBuffer<u32>,
}

impl ExclusiveScan {
    pub fn new(device: &dyn Device, capacity: u32) -> Result<Self> {
        let spec = Specialization::new();
        let scan_blocks = ScanBlocks::kernel(device, &spec)?;
        let add_offsets = AddBlockOffsets::kernel(device, &spec)?;
        let block = scan_blocks.workgroup_size()[0];
        let mut n = capacity.max(1).div_ceil(block);
        let sums0 = TypedBuffer::new(device, n as usize)?;
        let mut levels = Vec::new();
        while n > 1 {
            let next = n.div_ceil(block);
            levels.push((TypedBuffer::new(device, n as usize)?, TypedBuffer::new(device, next as usize)?));
            n = next;
        }
        Ok(Self {
            scan_blocks,
            add_offsets,
            block,
            max_groups_x: device.info().caps.max_workgroups[0],
            capacity,
            levels,
            sums0,
        })
    }

    /// A 2-D grid of `blocks` workgroups (the kernels number blocks x + y * X).
    fn grid(&self, blocks: u32) -> [u32; 3] {
        let x = blocks.clamp(1, self.max_groups_x);
        [x, blocks.div_ceil(x), 1]
    }

    /// Record `output[i] = sum(input[..i])` for i < n. Input and output must
    /// be different buffers.
    pub fn record<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        input: &'a dyn ArrayOf<u32>,
        output: &'a dyn ArrayOf<u32>,
        n: u32,
    ) -> Result<()> {
        if n > self.capacity {
            return Err(Error::InvalidLaunch {
                kernel: format!("{}::{}", ScanBlocks::FAMILY.family, ScanBlocks::NAME),
                reason: format!("{n} elements, the scan was planned for {}", self.capacity),
            });
        }
        // Up: scan each level, writing its block totals to the next.
        let mut sizes = vec![n.max(1)];
        let mut level_in = input;
        let mut level_out = output;
        let mut sums: &'a dyn ArrayOf<u32> = &self.sums0;
        for k in 0..=self.levels.len() {
            let len = sizes[k];
            let blocks = len.div_ceil(self.block);
            let bindings = ScanBlocks { scan_in: level_in, scan_out: level_out, block_sums: sums };
            self.scan_blocks.dispatch(rec, &bindings, &ScanParams { n: len }, self.grid(blocks));
            if blocks <= 1 {
                break;
            }
            let (scanned, next_sums) = &self.levels[k];
            level_in = sums;
            level_out = scanned;
            sums = next_sums;
            sizes.push(blocks);
        }
        // Down: add each level's scanned block totals to the level below.
        for k in (0..sizes.len() - 1).rev() {
            let data: &'a dyn ArrayOf<u32> = if k == 0 { output } else { &self.levels[k - 1].0 };
            let blocks = sizes[k].div_ceil(self.block);
            let bindings = AddBlockOffsets { offset_data: data, block_offsets: &self.levels[k].0 };
            self.add_offsets.dispatch(rec, &bindings, &OffsetParams { n: sizes[k] }, self.grid(blocks));
        }
        Ok(())
    }
}
