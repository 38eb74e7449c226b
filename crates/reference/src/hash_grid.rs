//! Oracle for `kernels/hash_grid.wgsl`: the multiresolution hash encoding
//! (instant-ngp), forward and analytic backward, in f64, plus the level
//! layout computed straight from the hyper-parameters.
//!
//! ## The level math
//!
//! Hyper-parameters: `L` levels, `F` features per level, `T = 2^log2T`
//! entries per hashed level, base resolution `Nmin`, growth `b` (from a
//! finest resolution `Nmax`: `b = exp(ln(Nmax / Nmin) / (L - 1))`, 1 for
//! `L = 1`). For level `l`:
//!
//! ```text
//! scale_l = Nmin b^l - 1                (f64, then rounded to f32: the kernel's LevelInfo.scale)
//! V_l     = ceil(scale_l) + 2           (vertices per axis; tiny-cuda-nn's grid resolution + 1)
//! dense   = V_l^3 <= T
//! size_l  = V_l^3 if dense, else T
//! offset_l = sum_{k<l} size_k
//! ```
//!
//! `b^l` is `b.powf(l)`; the host (`yamata-nerf`) computes the same
//! expression, and the conformance suite checks the two tables are equal.
//!
//! Deviations from tiny-cuda-nn's grid (same positions, weights and hash):
//! its dense levels use the stride `ceil(scale) + 1`, so the upper vertex of
//! the last cell (reached for x near 1) aliases into the next row; here the
//! stride is `V = ceil(scale) + 2`, every vertex has its own entry. Level
//! sizes are not rounded up to a multiple of 8 (no unused parameters), and
//! the level scale is computed once in f64 on the host instead of
//! `exp2f(l log2 b) Nmin - 1` in f32 per thread.
//!
//! A point `x` (3 f32 in the unit cube) at level `l`, per axis `d`:
//!
//! ```text
//! c_d = clamp(x_d, 0, 1)                (NaN kept)
//! p_d = c_d scale_l + 0.5,  cell_d = floor(p_d),  frac_d = p_d - cell_d
//! ```
//!
//! so `cell_d <= ceil(scale_l) = V_l - 2` and the cell's 8 vertices
//! `cell + {0,1}^3` lie inside the level's `V_l^3` grid. Vertex `v` has the
//! trilinear weight `w_v = prod_d (v_d ? frac_d : 1 - frac_d)` and the
//! entry
//!
//! ```text
//! dense:  v_x + V (v_y + V v_z)
//! hashed: (v_x ^ v_y 2654435761 ^ v_z 805459861) mod T     (u32 wrapping products)
//! ```
//!
//! Encoding (point-major): `out[p (L F) + l F + f] = sum_v w_v table[(offset_l + entry_v) F + f]`.
//! Backward: `dL/dtable[(offset_l + entry_v) F + f] += w_v dL/dout[p (L F) + l F + f]`
//! (vertices of one point that hash to the same entry add up).
//!
//! A NaN coordinate takes cell 0 on its axis and NaN weights: the point's
//! encoding is NaN at every level and its backward adds NaN into that
//! cell's entries, as in the kernel.
//!
//! The oracle computes `p` in f64 (exactly, from the f32 inputs); the
//! kernel rounds it to f32, which is part of the error model
//! (`tests/src/tolerance.rs`, hash grid section). [`corners`] is the one
//! index/weight computation the forward, the backward and the bounds share;
//! [`finite_difference`] checks the backward against central differences of
//! the forward.

use std::fmt;

/// The default of the kernel's `N_FEATURES` override (checked against the
/// WGSL source by a test).
pub const DEFAULT_FEATURES: u32 = 2;
/// The kernel's `MAX_FEATURES`: `N_FEATURES` may be 1..=8.
pub const MAX_FEATURES: u32 = 8;

pub const PRIME_Y: u32 = 2_654_435_761;
pub const PRIME_Z: u32 = 805_459_861;

/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::hash_grid::{LevelInfo, EncodeParams};

/// Inputs that do not fit the kernel's contract.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GridError(pub String);

impl fmt::Display for GridError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for GridError {}

/// The hyper-parameters the level layout is computed from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    pub n_levels: u32,
    pub n_features: u32,
    pub log2_hashmap_size: u32,
    pub base_resolution: f64,
    /// Growth factor `b` between levels.
    pub per_level_scale: f64,
}

impl GridSpec {
    /// `b = exp(ln(max / base) / (L - 1))` (1 for a single level).
    pub fn growth(n_levels: u32, base_resolution: f64, max_resolution: f64) -> f64 {
        if n_levels <= 1 {
            1.0
        } else {
            ((max_resolution / base_resolution).ln() / f64::from(n_levels - 1)).exp()
        }
    }

    /// `scale_l = Nmin b^l - 1`, rounded to f32.
    pub fn scale(&self, level: u32) -> f32 {
        (self.base_resolution * self.per_level_scale.powf(f64::from(level)) - 1.0) as f32
    }

    /// The level table (see the module docs). Errors if the table would not
    /// be indexable with u32 floats.
    pub fn levels(&self) -> Result<Vec<LevelInfo>, GridError> {
        if self.log2_hashmap_size > 31 {
            return Err(GridError(format!("log2_hashmap_size {} > 31", self.log2_hashmap_size)));
        }
        let t = 1u64 << self.log2_hashmap_size;
        let mut offset = 0u64;
        let mut levels = Vec::with_capacity(self.n_levels as usize);
        for l in 0..self.n_levels {
            let scale = self.scale(l);
            if !(scale.is_finite() && scale >= 0.0) {
                return Err(GridError(format!("level {l}: scale {scale} is not a finite value >= 0")));
            }
            let side = f64::from(scale).ceil() as u64 + 2;
            let dense = side.checked_pow(3).is_some_and(|v| v <= t);
            let size = if dense { side * side * side } else { t };
            levels.push(LevelInfo {
                offset: u32::try_from(offset).map_err(|_| too_big(offset))?,
                size: size as u32,
                scale,
                dense_side: if dense { side as u32 } else { 0 },
            });
            offset += size;
        }
        // Float indices (offset + e) F + f must fit u32.
        let floats = offset * u64::from(self.n_features);
        if floats > u64::from(u32::MAX) {
            return Err(too_big(floats));
        }
        Ok(levels)
    }
}

/// `N_FEATURES` of a build of the kernels (the WGSL default where not given).
pub fn n_features(spec: &yamata_compute::Specialization) -> Result<usize, GridError> {
    let f = spec.get("N_FEATURES").copied().unwrap_or(f64::from(DEFAULT_FEATURES));
    if f.fract() != 0.0 || !(1.0..=f64::from(MAX_FEATURES)).contains(&f) {
        return Err(GridError(format!("N_FEATURES = {f}; the kernel takes 1..={MAX_FEATURES}")));
    }
    Ok(f as usize)
}

fn too_big(n: u64) -> GridError {
    GridError(format!("the table would need {n} entries/floats, more than u32 indices reach"))
}

/// Table entries (not floats) the levels cover.
pub fn n_entries(levels: &[LevelInfo]) -> u64 {
    levels.iter().map(|l| u64::from(l.offset) + u64::from(l.size)).max().unwrap_or(0)
}

/// One axis of a point's cell at one level, in f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axis {
    pub cell: u32,
    pub frac: f64,
    /// `p = clamp(x) scale + 0.5` (exact in f64; NaN for a NaN coordinate).
    pub p: f64,
}

/// `clamp(x, 0, 1) scale + 0.5` and its cell (the kernel's `locate`).
pub fn locate(x: f32, level: &LevelInfo) -> Axis {
    if x.is_nan() {
        return Axis { cell: 0, frac: f64::NAN, p: f64::NAN };
    }
    let p = f64::from(x.clamp(0.0, 1.0)) * f64::from(level.scale) + 0.5;
    let fl = p.floor();
    Axis { cell: cell_of(fl, level), frac: p - fl, p }
}

/// `floor(p)` as the kernel's u32 cell (saturating; the dense guard
/// `min(cell, V - 2)`, which never binds for x in [0, 1]).
fn cell_of(floor: f64, level: &LevelInfo) -> u32 {
    let c = floor.clamp(0.0, f64::from(u32::MAX)) as u32;
    if level.dense_side != 0 {
        c.min(level.dense_side.saturating_sub(2))
    } else {
        c
    }
}

/// The entry (within the level) of vertex `(x, y, z)`.
pub fn entry_index(level: &LevelInfo, x: u32, y: u32, z: u32) -> u32 {
    if level.dense_side != 0 {
        let v = level.dense_side;
        x.wrapping_add(v.wrapping_mul(y.wrapping_add(v.wrapping_mul(z))))
    } else {
        (x ^ y.wrapping_mul(PRIME_Y) ^ z.wrapping_mul(PRIME_Z)) & level.size.wrapping_sub(1)
    }
}

/// One of a point's 8 vertices at one level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Vertex coordinates.
    pub vertex: [u32; 3],
    /// Table entry: `offset_l + entry_index`.
    pub entry: u32,
    pub weight: f64,
}

/// The 8 vertices of the point's cell at `level`, corner `c` with bit 0 =
/// x, bit 1 = y, bit 2 = z (the kernel's order).
pub fn corners(level: &LevelInfo, position: [f32; 3]) -> [Corner; 8] {
    let axes = position.map(|x| locate(x, level));
    cell_corners(level, [axes[0].cell, axes[1].cell, axes[2].cell], [axes[0].frac, axes[1].frac, axes[2].frac])
}

/// The 8 vertices of `cell` with the given fractional position in it.
pub fn cell_corners(level: &LevelInfo, cell: [u32; 3], frac: [f64; 3]) -> [Corner; 8] {
    std::array::from_fn(|c| {
        let bit = |d: usize| (c >> d) & 1 == 1;
        let vertex = std::array::from_fn(|d| cell[d].wrapping_add(u32::from(bit(d))));
        let weight = (0..3).map(|d| if bit(d) { frac[d] } else { 1.0 - frac[d] }).product();
        let entry = level.offset.wrapping_add(entry_index(level, vertex[0], vertex[1], vertex[2]));
        Corner { vertex, entry, weight }
    })
}

/// Positions as points (3 per point; a trailing partial point is an error).
pub fn points(positions: &[f32]) -> Result<Vec<[f32; 3]>, GridError> {
    if !positions.len().is_multiple_of(3) {
        return Err(GridError(format!("{} position floats is not a whole number of points", positions.len())));
    }
    Ok(positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect())
}

/// Check that the levels can be indexed the way the kernel does into a
/// table of `table_floats` floats with `n_features` per entry: every index
/// the kernel can form is inside its level, and every level inside the table.
pub fn check_levels(levels: &[LevelInfo], n_features: usize, table_floats: usize) -> Result<(), GridError> {
    if !(1..=MAX_FEATURES as usize).contains(&n_features) {
        return Err(GridError(format!("{n_features} features per level; the kernel takes 1..={MAX_FEATURES}")));
    }
    let entries = table_floats / n_features;
    for (l, level) in levels.iter().enumerate() {
        let bad = |why: String| Err(GridError(format!("level {l} ({level:?}): {why}")));
        if level.dense_side != 0 {
            let side = u64::from(level.dense_side);
            if side < 2 || side * side * side > u64::from(level.size) {
                return bad(format!("a dense level of side {side} needs side >= 2 and side^3 <= size"));
            }
        } else if !level.size.is_power_of_two() {
            return bad("a hashed level's size must be a power of two".into());
        }
        if !(level.scale.is_finite() && level.scale >= 0.0) {
            return bad("scale must be finite and >= 0".into());
        }
        let end = u64::from(level.offset) + u64::from(level.size);
        if end > entries as u64 {
            return bad(format!("entries up to {end}, the table has {entries}"));
        }
        if end * n_features as u64 > u64::from(u32::MAX) {
            return bad("float indices beyond u32".into());
        }
    }
    Ok(())
}

/// The encoding in f64: `n L F` values, point-major.
pub fn forward<T: Copy + Into<f64>>(
    levels: &[LevelInfo],
    n_features: usize,
    table: &[T],
    positions: &[f32],
) -> Result<Vec<f64>, GridError> {
    Ok(forward_with_magnitude(levels, n_features, table, positions)?.0)
}

/// `forward_reuse`: point p's encoding is row `sources[p]` of `previous`
/// (an earlier pass's encodings, `levels.len() * n_features` floats a row)
/// where `sources[p]` is not `u32::MAX`, else [`forward`]'s. `Err` if a
/// source row is past `previous` or fewer sources than points are given.
pub fn forward_reuse<T: Copy + Into<f64>>(
    levels: &[LevelInfo],
    n_features: usize,
    table: &[T],
    positions: &[f32],
    sources: &[u32],
    previous: &[f32],
) -> Result<Vec<f64>, GridError> {
    let width = levels.len() * n_features;
    let n = positions.len() / 3;
    if sources.len() < n {
        return Err(GridError(format!("{} sources for {n} points", sources.len())));
    }
    let mut out = forward(levels, n_features, table, positions)?;
    for (p, &src) in sources[..n].iter().enumerate() {
        if src == u32::MAX {
            continue;
        }
        let row = previous
            .get(src as usize * width..(src as usize + 1) * width)
            .ok_or_else(|| GridError(format!("point {p}: source row {src} past the {} previous rows", previous.len() / width.max(1))))?;
        for (o, &v) in out[p * width..(p + 1) * width].iter_mut().zip(row) {
            *o = f64::from(v);
        }
    }
    Ok(out)
}

/// [`forward`] and, per output, `sum_v w_v |table value|` (the magnitude an
/// f32 evaluation's rounding error scales with).
pub fn forward_with_magnitude<T: Copy + Into<f64>>(
    levels: &[LevelInfo],
    n_features: usize,
    table: &[T],
    positions: &[f32],
) -> Result<(Vec<f64>, Vec<f64>), GridError> {
    check_levels(levels, n_features, table.len())?;
    let points = points(positions)?;
    let width = levels.len() * n_features;
    let mut out = vec![0.0; points.len() * width];
    let mut magnitude = vec![0.0; points.len() * width];
    for (p, x) in points.iter().enumerate() {
        for (l, level) in levels.iter().enumerate() {
            let o = p * width + l * n_features;
            for corner in corners(level, *x) {
                let e = corner.entry as usize * n_features;
                for f in 0..n_features {
                    let v: f64 = table[e + f].into();
                    out[o + f] += corner.weight * v;
                    magnitude[o + f] += (corner.weight * v).abs();
                }
            }
        }
    }
    Ok((out, magnitude))
}

/// The analytic backward: `dL/dtable` (the table's layout, `table_floats`
/// long) for `dL/dout = d_out`.
pub fn backward(
    levels: &[LevelInfo],
    n_features: usize,
    table_floats: usize,
    positions: &[f32],
    d_out: &[f32],
) -> Result<Vec<f64>, GridError> {
    let points = check_backward(levels, n_features, table_floats, positions, d_out)?;
    let mut grad = vec![0.0; table_floats];
    for (l, level) in levels.iter().enumerate() {
        let start = level.offset as usize * n_features;
        for (g, a) in grad[start..].iter_mut().zip(backward_level(levels.len(), l, level, n_features, &points, d_out)) {
            *g += a;
        }
    }
    Ok(grad)
}

/// Level `l`'s share of [`backward`] (of `n_levels`): `dL/dtable` for the
/// level's own table floats, `level.size * n_features` of them starting at
/// float `level.offset * n_features` (every entry a point of the level
/// reaches lies there). Each float sums its contributions in point order,
/// then corner order; levels that do not share entries therefore give
/// [`backward`] exactly, in any order or at once. `points` and `d_out` have
/// passed [`check_levels`] and the gradient length check.
pub fn backward_level(
    n_levels: usize,
    l: usize,
    level: &LevelInfo,
    n_features: usize,
    points: &[[f32; 3]],
    d_out: &[f32],
) -> Vec<f64> {
    let width = n_levels * n_features;
    let start = level.offset as usize * n_features;
    let mut grad = vec![0.0; level.size as usize * n_features];
    for (p, x) in points.iter().enumerate() {
        let g = &d_out[p * width + l * n_features..][..n_features];
        for corner in corners(level, *x) {
            let e = corner.entry as usize * n_features - start;
            for f in 0..n_features {
                grad[e + f] += corner.weight * f64::from(g[f]);
            }
        }
    }
    grad
}

/// [`check_levels`], [`points`] and the gradient length check of
/// [`backward`]: the points, or why the inputs do not fit the kernel.
pub fn check_backward(
    levels: &[LevelInfo],
    n_features: usize,
    table_floats: usize,
    positions: &[f32],
    d_out: &[f32],
) -> Result<Vec<[f32; 3]>, GridError> {
    check_levels(levels, n_features, table_floats)?;
    let points = points(positions)?;
    check_gradient(d_out, points.len() * levels.len() * n_features)?;
    Ok(points)
}

fn check_gradient(d_out: &[f32], want: usize) -> Result<(), GridError> {
    if d_out.len() < want {
        return Err(GridError(format!("{} output gradients, the points need {want}", d_out.len())));
    }
    Ok(())
}

/// What the error model of a backward needs per table float: an f32
/// device computes the same sums from a position `p` it rounded (by at most
/// `slack_l` per axis at level `l`, from the tolerance model), so a point
/// may land in a neighbouring cell. Every vertex of every cell within
/// `slack_l` of the point is a possible contribution.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScatterMagnitude {
    /// Possible contributions (vertex x point pairs) per table float: the
    /// depth of the device's sum is at most this minus one.
    pub terms: Vec<u32>,
    /// `sum |w_v g|` over the oracle's contributions.
    pub abs_sum: Vec<f64>,
    /// `sum 3 slack_l |g|` over the possible contributions: how far the
    /// weights can move when `p` moves by `slack_l` per axis (each vertex's
    /// weight is 1-Lipschitz per axis).
    pub position: Vec<f64>,
}

/// [`ScatterMagnitude`] for a backward (NaN coordinates are left out: their
/// contributions are NaN, compared as such).
pub fn scatter_magnitude(
    levels: &[LevelInfo],
    n_features: usize,
    table_floats: usize,
    positions: &[f32],
    d_out: &[f32],
    slack: &[f64],
) -> Result<ScatterMagnitude, GridError> {
    check_levels(levels, n_features, table_floats)?;
    let points = points(positions)?;
    let width = levels.len() * n_features;
    check_gradient(d_out, points.len() * width)?;
    if slack.len() < levels.len() {
        return Err(GridError(format!("{} slacks for {} levels", slack.len(), levels.len())));
    }
    let mut m = ScatterMagnitude {
        terms: vec![0; table_floats],
        abs_sum: vec![0.0; table_floats],
        position: vec![0.0; table_floats],
    };
    for (p, x) in points.iter().enumerate() {
        if x.iter().any(|c| c.is_nan()) {
            continue;
        }
        for (l, level) in levels.iter().enumerate() {
            let g = &d_out[p * width + l * n_features..][..n_features];
            for corner in corners(level, *x) {
                let e = corner.entry as usize * n_features;
                for (s, &g) in m.abs_sum[e..e + n_features].iter_mut().zip(g) {
                    *s += (corner.weight * f64::from(g)).abs();
                }
            }
            // The cells a p within slack of the oracle's can fall in.
            let axes = x.map(|c| locate(c, level));
            let range = |a: &Axis| {
                let lo = cell_of((a.p - slack[l]).floor(), level);
                let hi = cell_of((a.p + slack[l]).floor(), level);
                lo..=hi
            };
            let mut vertices: Vec<[u32; 3]> = Vec::with_capacity(27);
            for cz in range(&axes[2]) {
                for cy in range(&axes[1]) {
                    for cx in range(&axes[0]) {
                        for c in cell_corners(level, [cx, cy, cz], [0.0; 3]) {
                            if !vertices.contains(&c.vertex) {
                                vertices.push(c.vertex);
                            }
                        }
                    }
                }
            }
            for v in vertices {
                let e = level.offset.wrapping_add(entry_index(level, v[0], v[1], v[2])) as usize * n_features;
                for (f, &g) in g.iter().enumerate() {
                    m.terms[e + f] += 1;
                    m.position[e + f] += 3.0 * slack[l] * f64::from(g).abs();
                }
            }
        }
    }
    Ok(m)
}

/// Central differences of `L(table) = encoding(table) . g` in f64.
pub mod finite_difference {
    use super::{forward, GridError, LevelInfo};

    /// `L` is linear in the table, so the central difference has no
    /// truncation error: the step only has to keep `v +- h` well above the
    /// value's own rounding (`h = 1e-3 max(1, |v|)`; the rounding error of
    /// the quotient is then ~ eps |L| / h).
    pub fn step(v: f64) -> f64 {
        1e-3 * v.abs().max(1.0)
    }

    /// `L = sum_i encoding_i g_i`.
    pub fn loss(levels: &[LevelInfo], n_features: usize, table: &[f64], positions: &[f32], g: &[f64]) -> Result<f64, GridError> {
        let enc = forward(levels, n_features, table, positions)?;
        if g.len() != enc.len() {
            return Err(GridError(format!("{} gradients for {} outputs", g.len(), enc.len())));
        }
        Ok(enc.iter().zip(g).map(|(e, g)| e * g).sum())
    }

    /// `dL/dtable` by central differences, every table float in turn,
    /// dividing by the step actually taken.
    pub fn table_gradient(
        levels: &[LevelInfo],
        n_features: usize,
        table: &[f64],
        positions: &[f32],
        g: &[f64],
    ) -> Result<Vec<f64>, GridError> {
        let mut t = table.to_vec();
        let mut grad = Vec::with_capacity(table.len());
        for i in 0..table.len() {
            let v = table[i];
            let h = step(v);
            t[i] = v + h;
            let up = loss(levels, n_features, &t, positions, g)?;
            let hi = t[i];
            t[i] = v - h;
            let down = loss(levels, n_features, &t, positions, g)?;
            let lo = t[i];
            t[i] = v;
            grad.push((up - down) / (hi - lo));
        }
        Ok(grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// 3 levels, a 32-entry table: level 0 dense (V = 3, 27 entries), levels
    /// 1 and 2 hashed (V = 5 and 9: 125 and 729 vertices into 32 entries).
    fn small() -> GridSpec {
        GridSpec { n_levels: 3, n_features: 2, log2_hashmap_size: 5, base_resolution: 2.0, per_level_scale: 2.0 }
    }

    fn random_table(rng: &mut Pcg64, n: usize) -> Vec<f64> {
        (0..n).map(|_| f64::from(rng.random_range(-1.0f32..1.0))).collect()
    }

    #[test]
    fn level_layout_follows_the_math() {
        let levels = small().levels().unwrap();
        assert_eq!(levels[0], LevelInfo { offset: 0, size: 27, scale: 1.0, dense_side: 3 });
        assert_eq!(levels[1], LevelInfo { offset: 27, size: 32, scale: 3.0, dense_side: 0 });
        assert_eq!(levels[2], LevelInfo { offset: 59, size: 32, scale: 7.0, dense_side: 0 });
        // instant-ngp's defaults: 16 levels from 16 to 2048, T = 2^19.
        let b = GridSpec::growth(16, 16.0, 2048.0);
        assert!((b - 1.3819128799677).abs() < 1e-12, "{b}");
        let spec = GridSpec { n_levels: 16, n_features: 2, log2_hashmap_size: 19, base_resolution: 16.0, per_level_scale: b };
        let levels = spec.levels().unwrap();
        assert_eq!(levels[0].scale, 15.0);
        assert_eq!(levels[0].dense_side, 17);
        assert!((f64::from(levels[15].scale) - 2047.0).abs() < 1e-3);
        // (V)^3 <= 2^19 = 524288 while V <= 80.
        for l in &levels {
            let side = f64::from(l.scale).ceil() as u64 + 2;
            assert_eq!(l.dense_side != 0, side.pow(3) <= 1 << 19, "{l:?}");
        }
        assert_eq!(levels.iter().filter(|l| l.dense_side != 0).count(), 5);
        for w in levels.windows(2) {
            assert_eq!(w[1].offset, w[0].offset + w[0].size);
        }
    }

    #[test]
    fn dense_indices_are_a_bijection_onto_the_level() {
        let levels = small().levels().unwrap();
        let l = &levels[0];
        let v = l.dense_side;
        let mut seen = vec![false; l.size as usize];
        for z in 0..v {
            for y in 0..v {
                for x in 0..v {
                    let e = entry_index(l, x, y, z) as usize;
                    assert!(!seen[e]);
                    seen[e] = true;
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn hash_is_instant_ngps() {
        let l = LevelInfo { offset: 0, size: 1 << 19, scale: 100.0, dense_side: 0 };
        // (1 ^ 2 * 2654435761 ^ 3 * 805459861) mod 2^32 mod 2^19, by hand:
        // 2 * 2654435761 = 5308871522 = 1013904226 (mod 2^32); 3 * 805459861 = 2416379583.
        let want = (1u32 ^ 1_013_904_226 ^ 2_416_379_583) & ((1 << 19) - 1);
        assert_eq!(entry_index(&l, 1, 2, 3), want);
    }

    #[test]
    fn cells_and_weights_at_faces_boundaries_and_outside() {
        let level = LevelInfo { offset: 0, size: 18 * 18 * 18, scale: 16.0, dense_side: 18 };
        // x = 0: p = 0.5, cell 0, frac 0.5; outside clamps to the face.
        for x in [0.0, -1e-7, -3.0, f32::NEG_INFINITY] {
            assert_eq!(locate(x, &level), Axis { cell: 0, frac: 0.5, p: 0.5 });
        }
        for x in [1.0, 1.0 + 1e-7, 5.0, f32::INFINITY] {
            assert_eq!(locate(x, &level), Axis { cell: 16, frac: 0.5, p: 16.5 });
        }
        // On a cell boundary p = 3: cell 3, frac 0.
        assert_eq!(locate(2.5 / 16.0, &level), Axis { cell: 3, frac: 0.0, p: 3.0 });
        // Weights sum to 1, vertices inside the grid.
        let cs = corners(&level, [1.0, 0.3, 2.5 / 16.0]);
        assert!((cs.iter().map(|c| c.weight).sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(cs.iter().all(|c| c.vertex.iter().all(|&v| v < 18) && c.entry < level.size));
        // NaN: cell 0, NaN weights.
        let a = locate(f32::NAN, &level);
        assert_eq!(a.cell, 0);
        assert!(a.frac.is_nan());
    }

    /// The encoding is continuous across a cell boundary (so a device that
    /// rounds p onto the other side of it errs by O(|dp|) only).
    #[test]
    fn encoding_is_continuous_across_cells() {
        let spec = small();
        let levels = spec.levels().unwrap();
        let mut rng = Pcg64::seed_from_u64(3);
        let table = random_table(&mut rng, n_entries(&levels) as usize * 2);
        // Level 2 has scale 7: p = x 7 + 0.5 = 4 at x = 0.5.
        let below = forward(&levels, 2, &table, &[0.5 - 1e-7, 0.3, 0.7]).unwrap();
        let at = forward(&levels, 2, &table, &[0.5, 0.3, 0.7]).unwrap();
        for (a, b) in below.iter().zip(&at) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }

    #[test]
    fn backward_matches_central_differences() {
        let spec = small();
        let levels = spec.levels().unwrap();
        let n_f = spec.n_features as usize;
        let mut rng = Pcg64::seed_from_u64(7);
        let table = random_table(&mut rng, n_entries(&levels) as usize * n_f);
        let mut positions: Vec<f32> = (0..3 * 40).map(|_| rng.random_range(-0.1f32..1.1)).collect();
        // A point on a cell boundary of every level and one at a corner of the cube.
        positions.extend([0.5, 0.25, 0.75, 1.0, 0.0, 1.0]);
        let n_out = positions.len() / 3 * levels.len() * n_f;
        let g32: Vec<f32> = (0..n_out).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let g: Vec<f64> = g32.iter().map(|&v| f64::from(v)).collect();
        let analytic = backward(&levels, n_f, table.len(), &positions, &g32).unwrap();
        let numeric = finite_difference::table_gradient(&levels, n_f, &table, &positions, &g).unwrap();
        let mut collided = 0;
        for (i, (a, n)) in analytic.iter().zip(&numeric).enumerate() {
            assert!((a - n).abs() <= 1e-9 * (1.0 + a.abs()), "table float {i}: analytic {a}, numeric {n}");
            collided += usize::from(*a != 0.0);
        }
        // The hashed levels are over-full: every entry receives gradient.
        assert!(collided > table.len() / 2, "{collided} of {}", table.len());
    }

    #[test]
    fn scatter_magnitude_counts_contributions_and_neighbour_cells() {
        let spec = small();
        let levels = spec.levels().unwrap();
        let floats = n_entries(&levels) as usize * 2;
        let positions = [0.3f32, 0.6, 0.9];
        let d_out = [1.0f32; 6];
        let none = scatter_magnitude(&levels, 2, floats, &positions, &d_out, &[0.0; 3]).unwrap();
        // Without slack: 8 vertices per level, 2 features.
        assert_eq!(none.terms.iter().map(|&t| u64::from(t)).sum::<u64>(), 3 * 8 * 2);
        let grad = backward(&levels, 2, floats, &positions, &d_out).unwrap();
        for (a, s) in grad.iter().zip(&none.abs_sum) {
            assert!((a - s).abs() < 1e-12, "g = 1 everywhere: |sum| = sum |.|");
        }
        // On a boundary of level 1 (p = 0.5 * 3 + 0.5 = 2) with slack: 12 vertices there.
        let on = scatter_magnitude(&levels, 2, floats, &[0.5, 0.3, 0.3], &d_out, &[0.0, 1e-6, 0.0]).unwrap();
        let level1: u64 = (27 * 2..59 * 2).map(|i| u64::from(on.terms[i])).sum();
        assert_eq!(level1, 12 * 2);
    }

    /// `DEFAULT_FEATURES` is the WGSL default: the backward's workgroup
    /// memory (W (16 + 4 + 4 F) bytes) is the same built with and without it.
    #[test]
    fn default_features_match_the_kernel_source() {
        use yamata_compute::kernelgen::{compile, families::HASH_GRID};
        let bytes = |spec: &yamata_compute::Specialization| {
            compile(&HASH_GRID, spec).unwrap().interface("backward").unwrap().workgroup_memory_bytes
        };
        let given = |f: u32| [("N_FEATURES".to_string(), f64::from(f))].into();
        assert_eq!(bytes(&Default::default()), bytes(&given(DEFAULT_FEATURES)));
        assert_ne!(bytes(&given(DEFAULT_FEATURES)), bytes(&given(4)));
        assert_eq!(n_features(&Default::default()).unwrap(), DEFAULT_FEATURES as usize);
        assert_eq!(n_features(&given(8)).unwrap(), 8);
        assert!(n_features(&given(9)).is_err());
    }

    #[test]
    fn bad_layouts_are_errors() {
        let ok = LevelInfo { offset: 0, size: 8, scale: 1.0, dense_side: 2 };
        assert!(check_levels(&[ok], 2, 16).is_ok());
        assert!(check_levels(&[ok], 2, 15).is_err(), "table too short");
        assert!(check_levels(&[ok], 9, 16 * 9).is_err(), "too many features");
        let hashed = LevelInfo { offset: 0, size: 12, scale: 10.0, dense_side: 0 };
        assert!(check_levels(&[hashed], 1, 12).is_err(), "hashed size not a power of two");
        let dense = LevelInfo { offset: 0, size: 7, scale: 1.0, dense_side: 2 };
        assert!(check_levels(&[dense], 1, 8).is_err(), "dense side^3 > size");
        assert!(points(&[0.0; 4]).is_err());
    }

    #[test]
    fn forward_reuse_copies_the_named_rows_and_encodes_the_rest() {
        let levels = small().levels().unwrap();
        let mut rng = Pcg64::seed_from_u64(11);
        let table = random_table(&mut rng, 2 * n_entries(&levels) as usize);
        let positions = [0.1, 0.2, 0.3, 0.9, 0.5, 0.05, 0.4, 0.4, 0.6];
        let width = 3 * 2;
        let previous: Vec<f32> = (0..2 * width).map(|i| i as f32).collect();
        let got = forward_reuse(&levels, 2, &table, &positions, &[1, u32::MAX, 0], &previous).unwrap();
        let encoded = forward(&levels, 2, &table, &positions).unwrap();
        let row = |r: usize| previous[r * width..(r + 1) * width].iter().map(|&v| f64::from(v)).collect::<Vec<_>>();
        assert_eq!(got[..width], row(1)[..]);
        assert_eq!(got[width..2 * width], encoded[width..2 * width]);
        assert_eq!(got[2 * width..], row(0)[..]);
        assert!(forward_reuse(&levels, 2, &table, &positions, &[2, u32::MAX, 0], &previous).is_err(), "row past previous");
        assert!(forward_reuse(&levels, 2, &table, &positions, &[0, 0], &previous).is_err(), "too few sources");
    }
}
