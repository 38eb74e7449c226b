//! Oracle for `kernels/scan.wgsl`: exclusive prefix sums of u32.
//!
//! Integer addition is exact (modulo 2^32, like the kernel's `u32` adds), so
//! every backend must agree with these bit for bit.
//!
//! The kernel family is the three-phase "scan then propagate":
//! 1. [`scan_blocks`]: block `b` covers elements `b*W .. (b+1)*W` (W = the
//!    workgroup size); within it `out_i = sum_{b*W <= j < i} in_j`, and the
//!    block's total `sum_{j in block} in_j` goes to `block_sums[b]`
//!    (elements at or past `n` count as 0);
//! 2. the host scans `block_sums` the same way, recursively, until one block;
//! 3. [`add_block_offsets`]: `data_i += offsets[i / W]`.
//!
//! [`exclusive_scan_by_blocks`] composes the three exactly as a host would,
//! which [`exclusive_scan`] must equal for every block size.

/// The parameter block of `scan::scan_blocks` (`n` elements), the device API's own host type.
pub use yamata_kernels::scan::ScanParams;

/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::scan::{OffsetParams};

/// `out_i = sum_{j < i} in_j` (mod 2^32); `out_0 = 0`.
pub fn exclusive_scan(input: &[u32]) -> Vec<u32> {
    let mut running = 0u32;
    input
        .iter()
        .map(|&v| {
            let before = running;
            running = running.wrapping_add(v);
            before
        })
        .collect()
}

/// Result of phase 1 ([`scan_blocks`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlockScan {
    /// Per element, the exclusive scan within its block (same length as the input).
    pub scanned: Vec<u32>,
    /// Per block, the sum of its elements (mod 2^32): `ceil(len / block_size)` entries.
    pub block_sums: Vec<u32>,
}

/// Phase 1: exclusive scan within blocks of `block_size` elements, plus each
/// block's total. A `block_size` of 0 is treated as 1.
pub fn scan_blocks(input: &[u32], block_size: usize) -> BlockScan {
    let block_size = block_size.max(1);
    let mut scanned = Vec::with_capacity(input.len());
    let mut block_sums = Vec::with_capacity(input.len().div_ceil(block_size));
    for block in input.chunks(block_size) {
        let within = exclusive_scan(block);
        let total = within
            .last()
            .zip(block.last())
            .map_or(0, |(&s, &v)| s.wrapping_add(v));
        scanned.extend(within);
        block_sums.push(total);
    }
    BlockScan {
        scanned,
        block_sums,
    }
}

/// Phase 3: `data_i += offsets[i / block_size]` (mod 2^32). Elements whose
/// block has no offset are left alone (the kernel is never launched so).
/// A `block_size` of 0 is treated as 1.
pub fn add_block_offsets(data: &mut [u32], offsets: &[u32], block_size: usize) {
    for (block, &offset) in data.chunks_mut(block_size.max(1)).zip(offsets) {
        for v in block {
            *v = v.wrapping_add(offset);
        }
    }
}

/// The whole exclusive scan the way the kernels compute it: scan blocks,
/// scan the block sums recursively (until they fit one block), add the
/// block offsets back. Equals [`exclusive_scan`] for every `block_size`
/// (the unit tests check it); the conformance suite uses it to know what
/// each phase's intermediate buffers must hold.
///
/// Blocks of one element would never shrink the problem (a host recursing on
/// them would not terminate), so `block_size` is at least 2 here.
pub fn exclusive_scan_by_blocks(input: &[u32], block_size: usize) -> Vec<u32> {
    let block_size = block_size.max(2);
    let BlockScan {
        mut scanned,
        block_sums,
    } = scan_blocks(input, block_size);
    if block_sums.len() > 1 {
        let offsets = exclusive_scan_by_blocks(&block_sums, block_size);
        add_block_offsets(&mut scanned, &offsets, block_size);
    }
    scanned
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exclusive_scan_edge_cases() {
        assert_eq!(exclusive_scan(&[]), Vec::<u32>::new());
        assert_eq!(exclusive_scan(&[7]), [0]);
        assert_eq!(exclusive_scan(&[1, 2, 3, 4]), [0, 1, 3, 6]);
        assert_eq!(exclusive_scan(&[0, 0, 5, 0]), [0, 0, 0, 5]);
        // Wraps modulo 2^32, like the kernel's u32 adds.
        assert_eq!(exclusive_scan(&[u32::MAX, 2, 1]), [0, u32::MAX, 1]);
    }

    #[test]
    fn block_scan_contract() {
        let got = scan_blocks(&[1, 2, 3, 4, 5, 6, 7], 3);
        assert_eq!(got.scanned, [0, 1, 3, 0, 4, 9, 0]);
        assert_eq!(got.block_sums, [6, 15, 7]);
        let empty = scan_blocks(&[], 4);
        assert!(empty.scanned.is_empty() && empty.block_sums.is_empty());
        // Block size 0 means 1: every element is its own block.
        assert_eq!(
            scan_blocks(&[4, 5], 0),
            BlockScan {
                scanned: vec![0, 0],
                block_sums: vec![4, 5]
            }
        );
        // Totals wrap too.
        assert_eq!(scan_blocks(&[u32::MAX, 3], 2).block_sums, [2]);
    }

    #[test]
    fn add_block_offsets_contract() {
        let mut data = vec![0, 1, 3, 0, 4, 9, 0];
        add_block_offsets(&mut data, &[0, 6, 21], 3);
        assert_eq!(data, [0, 1, 3, 6, 10, 15, 21]);
        let mut wrap = vec![u32::MAX];
        add_block_offsets(&mut wrap, &[2], 8);
        assert_eq!(wrap, [1]);
    }

    #[test]
    fn three_phases_equal_the_direct_scan() {
        // Lengths around block boundaries and several recursion depths,
        // including non-power-of-two block sizes (Hillis-Steele handles any).
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for &block in &[0usize, 2, 3, 4, 7, 32, 256] {
            for &len in &[0usize, 1, 2, 3, 31, 32, 33, 255, 256, 257, 1000, 4097] {
                let input: Vec<u32> = (0..len)
                    .map(|i| {
                        if i % 5 == 0 {
                            u32::MAX - (next() as u32 % 3)
                        } else {
                            next() as u32 % 100
                        }
                    })
                    .collect();
                assert_eq!(
                    exclusive_scan_by_blocks(&input, block),
                    exclusive_scan(&input),
                    "len {len}, block {block}"
                );
            }
        }
    }
}
