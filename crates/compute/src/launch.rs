//! Launch geometry shared by every kernel user.

/// Workgroups needed to cover `n` items with `per_group` items each, capped
/// at `max` (kernels in `kernels/` loop over the grid, so a capped grid still
/// covers every item).
pub fn groups_for(n: u64, per_group: u32, max: u32) -> u32 {
    let g = n.div_ceil(u64::from(per_group.max(1)));
    g.clamp(1, u64::from(max.max(1))) as u32
}
