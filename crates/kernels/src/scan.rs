//! `kernels/scan.wgsl`: exclusive prefix sum of u32 in three phases (scan
//! each block, scan the block totals, add each block's offset).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    pub struct ScanParams {
        pub n: u32,
    }

    /// Parameter block of `add_block_offsets`.
    pub struct OffsetParams {
        /// Elements to offset: `offset_data[0..n]`.
        pub n: u32,
    }
}

kernel_family! {
    family: SCAN;

    /// Per block of `WORKGROUP_SIZE` elements: the exclusive scan into
    /// `scan_out` and the block's total into `block_sums[block]`.
    ScanBlocks = "scan_blocks"; params ScanParams; {
        scan_in: read u32,
        scan_out: read_write u32,
        block_sums: read_write u32,
    }

    /// `offset_data[i] += block_offsets[block of i]`.
    AddBlockOffsets = "add_block_offsets"; params OffsetParams; {
        offset_data: read_write u32,
        block_offsets: read u32,
    }
}
