//! Oracle for `kernels/occupancy.wgsl`: the occupancy grid's update
//! (cell sampling, max-splat, decay, bitfield, the cascades' max pooling).
//! The struct is the WGSL's; `yamata-nerf` re-exports it. Cell `c` of the
//! `cascades res^3` cells is cell `c % res^3` of cascade `c / res^3`.


/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::occupancy::{GridParams};

/// Rejection-sampling tries for an occupied cell (the WGSL's `MAX_TRIES`).
pub const MAX_TRIES: u32 = 16;

// ---------------------------------------------------------------------------
// Oracle functions. Every value here is either exact integer logic (the hash
// chain, cell choice, bit tests) or a single f32 operation the kernel does
// the same way (the jittered position, sigma * step, decay * grid, the
// threshold), so the oracle computes in f32 exactly as the kernel and a
// backend must agree bit for bit (except for the documented NaN cases of
// `max`, which WGSL leaves to the implementation).
// ---------------------------------------------------------------------------

use crate::ray_march::{pcg, pow2, unit_float};

/// The largest finite f32: `splat_max` clamps +inf to it.
const LARGEST: f32 = 3.402_823_5e38;

/// Cells of one `res`^3 cascade, if the kernel's u32 count does not overflow.
pub fn n_cells(res: u32) -> Option<u32> {
    res.checked_mul(res).and_then(|r2| r2.checked_mul(res))
}

/// Cascades of a parameter block (0 counts as 1).
pub fn n_cascades(p: &GridParams) -> u32 {
    p.cascades.max(1)
}

/// Cells of all cascades, if the kernel's u32 count does not overflow.
pub fn total_cells(p: &GridParams) -> Option<u32> {
    n_cells(p.res).and_then(|c| c.checked_mul(n_cascades(p)))
}

/// Cascade `k`'s size relative to the box, `2^(k - (K-1))` (exact).
pub fn cascade_scale(k: u32, p: &GridParams) -> f32 {
    pow2(k as i32 - (n_cascades(p) as i32 - 1))
}

/// Whether cell `cell` is set in `bits` (`None`: its word is missing).
fn bit(bits: &[u32], cell: u32) -> Option<bool> {
    bits.get((cell >> 5) as usize).map(|w| (w >> (cell & 31)) & 1 == 1)
}

/// `sample_cells`: `(cells, positions)` for samples `0..p.n`: the cell of
/// each sample and a uniformly jittered point in it (xyz per sample, in the
/// unit cube). `bits` is the occupancy bitfield the rejection sampling reads
/// (samples `k >= n_uniform` unless `sequential`).
pub fn sample_cells(bits: &[u32], p: &GridParams) -> Result<(Vec<u32>, Vec<f32>), String> {
    let per_cascade = n_cells(p.res).unwrap_or(0);
    let cells = total_cells(p).filter(|&c| c > 0).ok_or_else(|| {
        format!("GridParams.res {} x {} cascades: the cells must be in 1..2^32 (the kernel draws modulo them)", p.res, p.cascades)
    })?;
    let mut out_cells = Vec::with_capacity(p.n as usize);
    let mut positions = Vec::with_capacity(3 * p.n as usize);
    for k in 0..p.n {
        let mut h = pcg(p.seed ^ pcg(k));
        let cell = if p.sequential == 1 {
            p.first_cell.wrapping_add(k) % cells
        } else {
            let mut cell = h % cells;
            if k >= p.n_uniform {
                // Rejection sampling of an occupied cell; the last draw
                // stands if none hit.
                for _ in 0..MAX_TRIES {
                    let hit = bit(bits, cell).ok_or_else(|| {
                        format!("sample {k}: cell {cell} is beyond the {} bitfield words given", bits.len())
                    })?;
                    if hit {
                        break;
                    }
                    h = pcg(h);
                    cell = h % cells;
                }
            }
            cell
        };
        out_cells.push(cell);
        let local = cell % per_cascade;
        let s = cascade_scale(cell / per_cascade, p);
        let c = [local % p.res, (local / p.res) % p.res, local / (p.res * p.res)];
        let h1 = pcg(h ^ 0x68e3_1da4);
        let h2 = pcg(h1);
        let h3 = pcg(h2);
        let jitter = [unit_float(h1), unit_float(h2), unit_float(h3)];
        let res = p.res as f32;
        for a in 0..3 {
            positions.push(0.5 * (1.0 - s) + s * ((c[a] as f32 + jitter[a]) / res));
        }
    }
    Ok((out_cells, positions))
}

/// The value `splat_max` takes the max with: the optical thickness
/// `sigma step_size` of one minimal step (in every cascade), NaN and
/// negatives as 0, +inf as the largest float.
pub fn splat_value(sigma: f32, step_size: f32) -> f32 {
    let v = sigma * step_size;
    let v = if v > 0.0 { v } else { 0.0 };
    v.min(LARGEST)
}

/// `splat_max` for samples `0..p.n`: `tmp_bits[cells[k]] = max(tmp_bits[cells[k]],
/// bits(splat_value(sigma[k], step_size)))` as u32 (for the non-negative floats the
/// buffer holds, the float max; the order of the samples does not matter).
/// Nothing is written if a cell is out of range.
pub fn splat_max(cells: &[u32], sigma: &[f32], tmp_bits: &mut [u32], p: &GridParams) -> Result<(), String> {
    let n = p.n as usize;
    if cells.len() < n || sigma.len() < n {
        return Err(format!("GridParams.n {n}: {} cells and {} sigmas given", cells.len(), sigma.len()));
    }
    if let Some((k, c)) = cells[..n].iter().enumerate().find(|(_, &c)| c as usize >= tmp_bits.len()) {
        return Err(format!("sample {k}: cell {c} is beyond the {} grid values given", tmp_bits.len()));
    }
    for (&c, &s) in cells[..n].iter().zip(&sigma[..n]) {
        let t = &mut tmp_bits[c as usize];
        *t = (*t).max(splat_value(s, p.step_size).to_bits());
    }
    Ok(())
}

/// `decay` for cells `0..p.n`: `grid[c] = max(decay grid[c], tmp[c])`,
/// `tmp[c] = 0`. (With a NaN operand WGSL's `max` may return either; this
/// returns the other one.)
pub fn decay(tmp_bits: &mut [u32], grid: &mut [f32], p: &GridParams) -> Result<(), String> {
    let n = p.n as usize;
    if tmp_bits.len() < n || grid.len() < n {
        return Err(format!("GridParams.n {n}: {} tmp values and {} grid values given", tmp_bits.len(), grid.len()));
    }
    for (t, g) in tmp_bits[..n].iter_mut().zip(&mut grid[..n]) {
        *g = (*g * p.decay).max(f32::from_bits(*t));
        *t = 0;
    }
    Ok(())
}

/// Cell `c`'s occupancy threshold `min(threshold 2^-k, sum / (cascades
/// res^3))`, k its cascade (in f32, as the kernel; `sum` is the grid's, all
/// cascades): denser than the mean, or thicker than `threshold` over the
/// 2^k minimal steps the march takes in cascade k.
pub fn bitfield_limit(sum: f32, c: u32, p: &GridParams) -> f32 {
    let per_cascade = p.res.wrapping_mul(p.res).wrapping_mul(p.res).max(1);
    let cells = per_cascade.wrapping_mul(n_cascades(p));
    (p.threshold * pow2(-((c / per_cascade) as i32))).min(sum / cells as f32)
}

/// `bitfield` for words `0..p.n`: bit `b` of word `w` set iff cell
/// `c = 32 w + b` exists (`c < cascades res^3`) and `grid[c] >
/// bitfield_limit(sum, c)`. `sum` is the grid's sum (`bf_sum[0]`).
pub fn bitfield(grid: &[f32], sum: f32, p: &GridParams) -> Result<Vec<u32>, String> {
    let cells = total_cells(p)
        .ok_or_else(|| format!("GridParams.res {} x {} cascades: the cells overflow the kernel's u32", p.res, p.cascades))?;
    if u64::from(p.n) * 32 > u64::from(u32::MAX) + 1 {
        return Err(format!("GridParams.n {} words: 32 n overflows the kernel's u32 cell index", p.n));
    }
    let read = (u64::from(p.n) * 32).min(u64::from(cells));
    if (grid.len() as u64) < read {
        return Err(format!("GridParams.n {} words read {read} grid values, {} given", p.n, grid.len()));
    }
    Ok((0..p.n)
        .map(|w| {
            (0..32u32)
                .filter(|&b| {
                    let c = 32 * w + b;
                    c < cells && grid[c as usize] > bitfield_limit(sum, c, p)
                })
                .fold(0u32, |word, b| word | 1 << b)
        })
        .collect())
}

/// What `bitfield_pool` needs: a cascade `1 <= level < cascades`, `res` a
/// multiple of 4 (a cascade is whole words, and the inner cascade is its
/// central res/2 cells), `n` the words of one cascade, and the bits of
/// cascades `level - 1` and `level`.
pub fn check_pool(bits_len: usize, p: &GridParams) -> Result<(), String> {
    if p.res == 0 || !p.res.is_multiple_of(4) {
        return Err(format!("GridParams.res {}: pooling needs a multiple of 4", p.res));
    }
    total_cells(p)
        .ok_or_else(|| format!("GridParams.res {} x {} cascades: the cells overflow the kernel's u32", p.res, p.cascades))?;
    if !(1..n_cascades(p)).contains(&p.level) {
        return Err(format!("GridParams.level {}: must be in 1..{} (the cascades)", p.level, n_cascades(p)));
    }
    let words = n_cells(p.res).unwrap_or(0) / 32;
    if p.n != words {
        return Err(format!("GridParams.n {}: one cascade is {words} words", p.n));
    }
    let need = (u64::from(p.level) + 1) * u64::from(words);
    if (bits_len as u64) < need {
        return Err(format!("GridParams.level {} needs {need} bitfield words, {bits_len} given", p.level));
    }
    Ok(())
}

/// `bitfield_pool`: every cell of cascade `p.level` inside cascade
/// `level - 1` (cells `res/4 .. 3 res/4` per axis) is set if any of the 8
/// cells of cascade `level - 1` it covers is; the others are kept.
pub fn bitfield_pool(bits: &mut [u32], p: &GridParams) -> Result<(), String> {
    check_pool(bits.len(), p)?;
    let r = p.res;
    let per_cascade = r * r * r;
    let fine = (p.level - 1) * per_cascade;
    let coarse = p.level * per_cascade;
    let (lo, hi) = (r / 4, r / 4 + r / 2);
    let bit = |bits: &[u32], c: u32| (bits[(c >> 5) as usize] >> (c & 31)) & 1;
    for z in lo..hi {
        for y in lo..hi {
            for x in lo..hi {
                let f = [2 * (x - lo), 2 * (y - lo), 2 * (z - lo)];
                let any = (0..8u32).any(|j| {
                    let q = [f[0] + (j & 1), f[1] + ((j >> 1) & 1), f[2] + (j >> 2)];
                    bit(bits, fine + q[0] + r * (q[1] + r * q[2])) == 1
                });
                if any {
                    let c = coarse + x + r * (y + r * z);
                    bits[(c >> 5) as usize] |= 1 << (c & 31);
                }
            }
        }
    }
    Ok(())
}

/// What `bitfield_mip` needs: a level `1 <= level <= mips_for(res)`, `n`
/// the level's words, and a bitfield that holds levels 0 to `level`.
pub fn check_mip(bits_len: usize, p: &GridParams) -> Result<(), String> {
    use crate::ray_march::{mip_first_word, mip_words, mips_for};
    let most = mips_for(p.res);
    if !(1..=most).contains(&p.level) {
        return Err(format!("GridParams.level {}: a {}^3 grid has mip levels 1..={most}", p.level, p.res));
    }
    let (Some(words), Some(first)) = (mip_words(p.res, p.cascades, p.level), mip_first_word(p.res, p.cascades, p.level)) else {
        return Err(format!("GridParams.res {} x {} cascades: the cells overflow the kernel's u32", p.res, p.cascades));
    };
    if p.n as usize != words {
        return Err(format!("GridParams.n {}: mip level {} is {words} words", p.n, p.level));
    }
    if bits_len < first + words {
        return Err(format!("GridParams.level {} needs {} bitfield words, {bits_len} given", p.level, first + words));
    }
    Ok(())
}

/// `bitfield_mip`: mip level `p.level` of every cascade
/// (`kernels/common/bitfield.wgsl`), cell `c` at side `S = res >> level`
/// set iff any of the cells `2c + {0,1}^3` of level `level - 1` is; its
/// words are overwritten, the other levels kept.
pub fn bitfield_mip(bits: &mut [u32], p: &GridParams) -> Result<(), String> {
    use crate::ray_march::mip_first_word;
    check_mip(bits.len(), p)?;
    let side = p.res >> p.level;
    let fine_side = 2 * side;
    let (fine, out) = match (mip_first_word(p.res, p.cascades, p.level - 1), mip_first_word(p.res, p.cascades, p.level)) {
        (Some(f), Some(o)) => (f, o),
        _ => return Err(format!("GridParams.res {}: the cells overflow the kernel's u32", p.res)),
    };
    let bit = |bits: &[u32], c: u32| (bits[fine + (c >> 5) as usize] >> (c & 31)) & 1;
    bits[out..out + p.n as usize].fill(0);
    for k in 0..n_cascades(p) {
        for z in 0..side {
            for y in 0..side {
                for x in 0..side {
                    let any = (0..8u32).any(|j| {
                        let q = [2 * x + (j & 1), 2 * y + ((j >> 1) & 1), 2 * z + (j >> 2)];
                        bit(bits, k * fine_side.pow(3) + q[0] + fine_side * (q[1] + fine_side * q[2])) == 1
                    });
                    if any {
                        let c = k * side.pow(3) + x + side * (y + side * z);
                        bits[out + (c >> 5) as usize] |= 1 << (c & 31);
                    }
                }
            }
        }
    }
    Ok(())
}

/// Mip levels 1..=`mips` of `bits` in turn, as the grid's update runs
/// `bitfield_mip`: after the cells of `cascades` res^3 grids, `bits` must
/// hold the levels (`ray_march::bitfield_words`).
pub fn bitfield_mips(bits: &mut [u32], res: u32, cascades: u32, mips: u32) -> Result<(), String> {
    for level in 1..=mips {
        let n = crate::ray_march::mip_words(res, cascades, level)
            .ok_or_else(|| format!("GridParams.res {res} x {cascades} cascades: the cells overflow the kernel's u32"))?;
        bitfield_mip(bits, &GridParams { n: n as u32, res, cascades, level, ..GridParams::default() })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_matches_the_wgsl() {
        assert_eq!(std::mem::size_of::<GridParams>(), 48);
    }

    #[test]
    fn bitfield_thresholds_at_the_smaller_of_threshold_and_mean() {
        let grid: Vec<f32> = (0..64).map(|c| c as f32 / 64.0).collect();
        let sum: f32 = grid.iter().sum(); // mean 63/128
        let p = GridParams { n: 2, res: 4, threshold: 0.75, ..Default::default() };
        let words = bitfield(&grid, sum, &p).unwrap();
        let expect = |limit: f32| -> Vec<u32> {
            (0..2).map(|w| (0..32).filter(|b| grid[32 * w + b] > limit).fold(0, |a, b| a | 1u32 << b)).collect()
        };
        assert_eq!(words, expect(sum / 64.0));
        // Mean 63/128: exactly the cells 32.. are above it.
        assert_eq!(words, [0, u32::MAX]);
        // A low threshold wins over the mean.
        let low = GridParams { threshold: 0.1, ..p };
        assert_eq!(bitfield(&grid, sum, &low).unwrap(), expect(0.1));
        // Words past the last cell stay empty, and the grid is not read there.
        let past = GridParams { n: 3, ..p };
        assert_eq!(bitfield(&grid, sum, &past).unwrap()[2], 0);
        assert!(bitfield(&grid[..60], sum, &p).is_err());
    }

    #[test]
    fn splat_max_takes_the_max_and_maps_nan_to_zero() {
        let p = GridParams { n: 6, step_size: 0.5, ..Default::default() };
        let cells = [0, 0, 1, 2, 2, 3];
        let sigma = [2.0, 6.0, f32::NAN, -3.0, 1.0, f32::INFINITY];
        let mut tmp = vec![0.5f32.to_bits(); 5];
        splat_max(&cells, &sigma, &mut tmp, &p).unwrap();
        let got: Vec<f32> = tmp.iter().map(|&b| f32::from_bits(b)).collect();
        assert_eq!(got, [3.0, 0.5, 0.5, f32::MAX, 0.5]);
        let mut zero = vec![0u32; 5];
        splat_max(&cells[2..4], &sigma[2..4], &mut zero, &GridParams { n: 2, ..p }).unwrap();
        assert_eq!(zero, [0; 5]);
        assert!(splat_max(&[5], &[1.0], &mut zero, &GridParams { n: 1, ..p }).is_err());
    }

    #[test]
    fn decay_fades_unsampled_cells_and_clears_tmp() {
        let p = GridParams { n: 3, decay: 0.5, ..Default::default() };
        let mut tmp = vec![0.0f32.to_bits(), 3.0f32.to_bits(), 0.1f32.to_bits(), 9.0f32.to_bits()];
        let mut grid = vec![4.0, 1.0, 2.0, 7.0];
        decay(&mut tmp, &mut grid, &p).unwrap();
        assert_eq!(grid, [2.0, 3.0, 1.0, 7.0]);
        assert_eq!(tmp, [0, 0, 0, 9.0f32.to_bits()]);
    }

    #[test]
    fn sequential_sampling_sweeps_cells_and_jitters_inside_them() {
        let p = GridParams { n: 100, res: 4, sequential: 1, first_cell: 30, seed: 5, ..Default::default() };
        let (cells, pos) = sample_cells(&[], &p).unwrap();
        for k in 0..100u32 {
            let cell = (30 + k) % 64;
            assert_eq!(cells[k as usize], cell);
            let c = [cell % 4, cell / 4 % 4, cell / 16];
            for a in 0..3 {
                let x = pos[3 * k as usize + a];
                assert!(x >= c[a] as f32 / 4.0 && x <= (c[a] + 1) as f32 / 4.0, "{k} {a} {x}");
            }
        }
    }

    #[test]
    fn cascade_cells_are_jittered_points_of_their_own_cascade() {
        // 3 cascades of 4^3: cascade k covers [0.5 - 2^(k-3), 0.5 + 2^(k-3)].
        let p = GridParams { n: 3 * 64, res: 4, sequential: 1, cascades: 3, seed: 5, ..Default::default() };
        let (cells, positions) = sample_cells(&[], &p).unwrap();
        for (k, &c) in cells.iter().enumerate() {
            assert_eq!(c, k as u32);
            let level = c / 64;
            let half = 0.5 * cascade_scale(level, &p);
            let local = c % 64;
            let ijk = [local % 4, (local / 4) % 4, local / 16];
            for a in 0..3 {
                let x = positions[3 * k + a];
                let cell = 2.0 * half / 4.0;
                let lo = 0.5 - half + ijk[a] as f32 * cell;
                assert!(x >= lo && x <= lo + cell, "cell {c} axis {a}: {x} not in [{lo}, {}]", lo + cell);
            }
        }
        // One cascade: the single grid's points, bit for bit.
        let one = GridParams { n: 64, cascades: 1, ..p };
        let none = GridParams { n: 64, cascades: 0, ..p };
        assert_eq!(sample_cells(&[], &one).unwrap(), sample_cells(&[], &none).unwrap());
        // Cascade k's threshold is threshold 2^-k (the mean, when lower,
        // is every cascade's).
        let q = GridParams { threshold: 0.5, ..p };
        assert_eq!([63, 64, 128, 191].map(|c| bitfield_limit(1e9, c, &q)), [0.5, 0.25, 0.125, 0.125]);
        assert_eq!(bitfield_limit(3.0 * 64.0 * 0.1, 128, &q), 0.1, "the mean of all cells");
    }

    #[test]
    fn pooling_sets_the_coarse_cell_over_any_set_fine_cell_and_keeps_the_rest() {
        // 2 cascades of 8^3 (16 words each); cascade 0's cell (3, 5, 6)
        // lies under cascade 1's cell (2 + 1, 2 + 2, 2 + 3).
        let p = GridParams { n: 16, res: 8, cascades: 2, level: 1, ..Default::default() };
        let mut bits = vec![0u32; 32];
        let fine = 3 + 8 * (5 + 8 * 6);
        bits[fine / 32] |= 1 << (fine % 32);
        let outer = 512 + 7; // outside the inner region: kept
        bits[outer / 32] |= 1 << (outer % 32);
        bitfield_pool(&mut bits, &p).unwrap();
        let coarse = 512 + 3 + 8 * (4 + 8 * 5);
        let set: Vec<usize> = (0..1024).filter(|&c| bits[c / 32] >> (c % 32) & 1 == 1).collect();
        assert_eq!(set, vec![fine, outer, coarse]);
        assert!(check_pool(32, &GridParams { res: 6, ..p }).unwrap_err().contains("multiple of 4"));
        assert!(check_pool(32, &GridParams { level: 2, ..p }).unwrap_err().contains("level 2"));
        assert!(check_pool(31, &p).unwrap_err().contains("32 bitfield words"));
        assert!(check_pool(32, &GridParams { n: 15, ..p }).unwrap_err().contains("16 words"));
    }

    #[test]
    fn rejection_sampling_finds_occupied_cells() {
        // One cell in eight occupied: 16 tries miss with probability (7/8)^16 ~ 12%.
        let res = 8;
        let bits = vec![0x0101_0101u32; 16];
        let p = GridParams { n: 400, res, n_uniform: 100, seed: 11, ..Default::default() };
        let (cells, _) = sample_cells(&bits, &p).unwrap();
        let hit = |c: u32| bits[(c / 32) as usize] >> (c % 32) & 1 == 1;
        let uniform = cells[..100].iter().filter(|&&c| hit(c)).count();
        let rejected = cells[100..].iter().filter(|&&c| hit(c)).count();
        assert!(uniform < 30, "{uniform}");
        assert!(rejected > 230, "{rejected}");
        // The uniform draws are the ones without rejection.
        let (all_uniform, _) = sample_cells(&bits, &GridParams { n_uniform: 400, ..p }).unwrap();
        assert_eq!(cells[..100], all_uniform[..100]);
        assert!(sample_cells(&bits[..1], &p).is_err());
        assert!(sample_cells(&bits, &GridParams { res: 0, ..p }).is_err());
    }
}
