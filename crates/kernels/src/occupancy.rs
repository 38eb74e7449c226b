//! `kernels/occupancy.wgsl`: the occupancy grid update (instant-ngp,
//! Mueller et al. 2022, appendix E.2): sample cells, splat their density
//! maxima, decay, threshold into the bitfield the marcher reads, and pool
//! each cascade into the next.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// 48 bytes.
    pub struct GridParams {
        /// Work items: samples (`sample_cells`, `splat_max`), cells (`decay`)
        /// or 32-cell words (`bitfield`).
        pub n: u32,
        pub res: u32,
        pub n_uniform: u32,
        pub sequential: u32,
        pub first_cell: u32,
        pub seed: u32,
        pub decay: f32,
        pub threshold: f32,
        pub step_size: f32,
        /// Nested grids (instant-ngp's cascades), each `res`^3; 0 counts as 1.
        pub cascades: u32,
        /// The cascade `bitfield_pool` writes (1 .. cascades - 1), or the
        /// mip level `bitfield_mip` writes (1 ..).
        pub level: u32,
        pub pad: u32,
    }
}

kernel_family! {
    family: OCCUPANCY;

    /// A cell per work item (uniform, sequential, or among occupied cells)
    /// and a jittered point in it.
    SampleCells = "sample_cells"; params GridParams; {
        sc_bits: read u32,
        sc_cells: read_write u32,
        sc_positions: read_write f32,
    }

    /// `sm_tmp[cell] = max(sm_tmp[cell], sigma step)`: an integer
    /// `atomicMax` on the f32 bits (non-negative floats order like their bits).
    SplatMax = "splat_max"; params GridParams; {
        sm_cells: read u32,
        sm_sigma: read f32,
        sm_tmp: read_write u32,
    }

    /// `dc_grid[c] = max(decay dc_grid[c], dc_tmp[c])` (`dc_tmp` holds f32
    /// bits) and `dc_tmp[c] = 0`.
    Decay = "decay"; params GridParams; {
        dc_tmp: read_write u32,
        dc_grid: read_write f32,
    }

    /// Bit c set iff `bf_grid[c] > min(threshold, bf_sum[0] / cells)`
    /// (cells and `bf_sum[0]`, the grid's sum: all cascades).
    Bitfield = "bitfield"; params GridParams; {
        bf_grid: read f32,
        bf_sum: read f32,
        bf_bits: read_write u32,
    }

    /// Cascade `level`'s cells inside cascade `level - 1` also set where
    /// any of the 8 finer cells they cover is (max pooling).
    BitfieldPool = "bitfield_pool"; params GridParams; {
        bp_bits: read_write u32,
    }

    /// Mip level `level` of the bitfield (`kernels/common/bitfield.wgsl`):
    /// each cell set where any of the 8 of level `level - 1` it covers is.
    BitfieldMip = "bitfield_mip"; params GridParams; {
        bm_bits: read_write u32,
    }
}
