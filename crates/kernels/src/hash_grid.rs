//! `kernels/hash_grid.wgsl`: the multiresolution hash encoding (instant-ngp,
//! Mueller et al. 2022), forward (from an f32 table, or from one stored in
//! f16, or reusing an earlier pass's rows) and the three backwards (merged runs, one float atomic per
//! contribution, or one invocation per level).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// One level as the kernels read it (16 bytes).
    pub struct LevelInfo {
        /// First entry of the level in the table.
        pub offset: u32,
        /// Entries of the level: `V^3` when dense, `T` (a power of two) when hashed.
        pub size: u32,
        /// `Nmin b^l - 1`.
        pub scale: f32,
        /// `V` (vertices per axis) for a dense level, 0 for a hashed one.
        pub dense_side: u32,
    }

    /// Table floats `2i` and `2i + 1`, as the f32 forwards read the table
    /// and `backward_level` its gradient: one 8-byte element (an entry's
    /// two features at `F = 2`; two entries at `F = 1`, for which both
    /// tables are padded to an even length).
    pub struct TablePair {
        pub first: f32,
        pub second: f32,
    }

    /// The kernels' parameter block (8 bytes).
    #[derive(Eq)]
    pub struct EncodeParams {
        pub n_points: u32,
        pub n_levels: u32,
    }
}

/// `fr_sources[p]` of a point the earlier pass did not encode.
pub const NO_SOURCE: u32 = u32::MAX;

kernel_family! {
    family: HASH_GRID;

    /// `fw_out[p (L F) + l F + f]`: trilinear interpolation of the level's
    /// table entries at position p (3 floats per point, unit cube).
    /// `forward` takes a point per invocation, `forward_quads` (the CPU
    /// shape) four, with vec4 arithmetic across them.
    Forward = "forward", ForwardQuads = "forward_quads"; params EncodeParams; {
        fw_positions: read f32,
        fw_levels: read LevelInfo,
        fw_table: read TablePair,
        fw_out: read_write f32,
    }

    /// `forward` and `forward_quads`, copying point p's row of an earlier
    /// pass's encodings `fr_previous` (the same table) where `fr_sources[p]`
    /// names one, encoding the points whose source is `NO_SOURCE`.
    ForwardReuse = "forward_reuse", ForwardQuadsReuse = "forward_quads_reuse"; params EncodeParams; {
        fw_positions: read f32,
        fw_levels: read LevelInfo,
        fw_table: read TablePair,
        fw_out: read_write f32,
        fr_sources: read u32,
        fr_previous: read f32,
    }

    /// The same encoding from the table stored as f16 pairs (table float
    /// `i` is half `i % 2` of `fh_table[i / 2]`, as `primitives::PackHalf`
    /// writes it).
    ForwardHalf = "forward_half"; params EncodeParams; {
        fh_positions: read f32,
        fh_levels: read LevelInfo,
        fh_table: read u32,
        fh_out: read_write f32,
    }

    /// `bw_grad[entry F + f] += w dL/dout` (`array<atomic<f32>>`, zeroed by
    /// the caller): `backward` merges runs of points in one cell first,
    /// `backward_atomic` adds every contribution on its own.
    Backward = "backward", BackwardAtomic = "backward_atomic"; params EncodeParams; {
        bw_positions: read f32,
        bw_levels: read LevelInfo,
        bw_d_out: read f32,
        bw_grad: read_write f32,
    }

    /// The same sums without atomics: one invocation per level walks every
    /// point in order (levels own disjoint table ranges); for CPU devices.
    BackwardLevel = "backward_level"; params EncodeParams; {
        bl_positions: read f32,
        bl_levels: read LevelInfo,
        bl_d_out: read f32,
        bl_grad: read_write TablePair,
    }
}
