//! The cpu device's `hash_grid` entry points (`kernels/hash_grid.wgsl`),
//! computed by the f64 oracle [`yamata_reference::hash_grid`] and stored in the
//! kernels' f32 layouts.
//!
//! `forward_quads` (four points per invocation) has `forward`'s contract.
//! `forward_reuse` and `forward_quads_reuse` copy point p's row of the
//! previous encodings where `sources[p]` names one, and encode the rest.
//! `forward_half` reads the table stored as binary16 pairs: it is widened
//! (exactly) and encoded as `forward` encodes an f32 table.
//!
//! `backward` (workgroup-merged), `backward_atomic` and `backward_level`
//! (one invocation per level) have one contract:
//! the gradient table gets every point's contributions *added* (the caller
//! zeroed it); the cpu device adds the f64 sum of each table float's
//! contributions once. Floats no contribution reaches are left untouched.
//! `N_FEATURES` comes from the build's override values (the WGSL default
//! where not given).
//!
//! Checked before running: the parameter block against the buffers (3 n
//! positions, n_levels levels, n L F encodings or gradients). Checked when
//! running, before anything is written: the level table's contents (every
//! index the kernel can form inside its level, every level inside the table),
//! where a GPU would read or write out of bounds.
//!
//! On the cores: the forward in fixed chunks of points (each point's
//! encoding is its own); the backward one level per task, when no two levels
//! share table entries (the kernels' layout): each level's floats then sum
//! their contributions in point order exactly as the sequential oracle does.
//! Levels that overlap are run by the sequential oracle.

use yamata_compute::{Error, Result, Specialization};

use crate::entries::Entry;
use rayon::prelude::*;

use crate::memory::Bindings;
use crate::parallel::{self, ROWS_PER_TASK};
use yamata_kernels::hash_grid::{EncodeParams, LevelInfo};
use yamata_reference::hash_grid::{self, GridError};

/// A decoded, checked dispatch of a `hash_grid` entry.
#[derive(Clone, Copy, Debug)]
pub(crate) struct HashGridPlan {
    forward: bool,
    /// The table is binary16 pairs (`forward_half`).
    half_table: bool,
    /// Rows come from an earlier pass's encodings where a source names one.
    reuse: bool,
    n_points: usize,
    n_levels: usize,
    features: usize,
}

/// Decode and check one dispatch. `fits(slot, need, what)` checks that
/// binding `slot` has `need` elements; `bad` makes a launch error.
pub(crate) fn plan(
    entry: Entry,
    p: &EncodeParams,
    spec: &Specialization,
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
    bad: &dyn Fn(String) -> Error,
) -> Result<HashGridPlan> {
    let features = hash_grid::n_features(spec).map_err(|e| bad(e.0))?;
    let n = u64::from(p.n_points);
    let levels = u64::from(p.n_levels);
    let outputs = n * levels * features as u64;
    // The kernel indexes outputs (and counts tiles) in u32.
    if outputs > u64::from(u32::MAX) || n > u64::from(u32::MAX) - 1024 {
        return Err(bad(format!("{n} points x {levels} levels x {features} features overflow the kernel's u32 indices")));
    }
    fits(0, 3 * n, "3 position floats per point")?;
    fits(1, levels, "n_levels level descriptions")?;
    let half_table = entry == Entry::HashForwardHalf;
    let reuse = matches!(entry, Entry::HashForwardReuse | Entry::HashForwardQuadsReuse);
    let forward = matches!(entry, Entry::HashForward | Entry::HashForwardQuads) || half_table || reuse;
    fits(if forward { 3 } else { 2 }, outputs, "n_points x n_levels x N_FEATURES encodings")?;
    if reuse {
        fits(4, n, "a source per point")?;
        // The source rows are buffer contents: checked by the oracle when
        // running, before anything is written.
    }
    Ok(HashGridPlan { forward, half_table, reuse, n_points: n as usize, n_levels: levels as usize, features })
}

impl HashGridPlan {
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        let grid = |e: GridError| Error::InvalidLaunch { kernel: kernel.into(), reason: e.0 };
        let short = |what: &str| Error::InvalidLaunch { kernel: kernel.into(), reason: format!("{what}: buffer too short") };
        let positions = b.read::<f32>(0)?.get(..3 * self.n_points).ok_or_else(|| short("positions"))?;
        let levels = b.read::<LevelInfo>(1)?.get(..self.n_levels).ok_or_else(|| short("levels"))?;
        let outputs = self.n_points * self.n_levels * self.features;
        if self.forward {
            let widened;
            let table = if self.half_table {
                let packed = b.read::<u32>(2)?;
                widened = yamata_reference::primitives::unpack_half(packed, 2 * packed.len());
                &widened[..]
            } else {
                b.read::<f32>(2)?
            };
            // Checked once for the whole dispatch (also when it has no points).
            hash_grid::check_levels(levels, self.features, table.len()).map_err(grid)?;
            let (sources, previous) = if self.reuse {
                (b.read::<u32>(4)?.get(..self.n_points).ok_or_else(|| short("sources"))?, b.read::<f32>(5)?)
            } else {
                (&[][..], &[][..])
            };
            let chunks = parallel::map_chunks(self.n_points, ROWS_PER_TASK, |points| {
                let at = &positions[3 * points.start..3 * points.end];
                if self.reuse {
                    hash_grid::forward_reuse(levels, self.features, table, at, &sources[points.clone()], previous)
                } else {
                    hash_grid::forward(levels, self.features, table, at)
                }
            });
            let enc = parallel::first_error(chunks).map_err(grid)?;
            let out = b.write::<f32>(3)?.get_mut(..outputs).ok_or_else(|| short("encodings"))?;
            for (o, v) in out.iter_mut().zip(enc.iter().flatten()) {
                *o = *v as f32;
            }
        } else {
            let d_out = b.read::<f32>(2)?.get(..outputs).ok_or_else(|| short("encoding gradients"))?;
            let grad = b.write::<f32>(3)?;
            let points = hash_grid::check_backward(levels, self.features, grad.len(), positions, d_out).map_err(grid)?;
            // NaN != 0: a NaN contribution is added.
            let add = |g: &mut f32, a: f64| {
                if a != 0.0 {
                    *g = (f64::from(*g) + a) as f32;
                }
            };
            match level_regions(levels, self.features, grad) {
                Some(regions) => regions.into_par_iter().for_each(|(l, region)| {
                    let sums = hash_grid::backward_level(levels.len(), l, &levels[l], self.features, &points, d_out);
                    for (g, a) in region.iter_mut().zip(sums) {
                        add(g, a);
                    }
                }),
                None => {
                    let sums = hash_grid::backward(levels, self.features, grad.len(), positions, d_out).map_err(grid)?;
                    for (g, a) in grad.iter_mut().zip(sums) {
                        add(g, a);
                    }
                }
            }
        }
        Ok(())
    }
}

/// The gradient table cut into each level's own floats, `(level index,
/// floats)`, or `None` if two levels share entries. The levels have passed
/// `check_levels`: each lies inside the table.
fn level_regions<'g>(levels: &[LevelInfo], features: usize, table: &'g mut [f32]) -> Option<Vec<(usize, &'g mut [f32])>> {
    let mut order: Vec<usize> = (0..levels.len()).collect();
    order.sort_by_key(|&l| levels[l].offset);
    let mut regions = Vec::with_capacity(levels.len());
    let (mut rest, mut consumed) = (table, 0usize);
    for l in order {
        let start = levels[l].offset as usize * features;
        let len = levels[l].size as usize * features;
        let skip = start.checked_sub(consumed)?;
        if skip + len > rest.len() {
            return None;
        }
        let (region, tail) = std::mem::take(&mut rest)[skip..].split_at_mut(len);
        regions.push((l, region));
        rest = tail;
        consumed = start + len;
    }
    Some(regions)
}
