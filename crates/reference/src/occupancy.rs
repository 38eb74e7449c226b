//! Oracle for `kernels/occupancy.wgsl`: the occupancy grid's update
//! (cell sampling, max-splat, decay, bitfield). The struct is the WGSL's;
//! `yamata-nerf` re-exports it.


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

use crate::ray_march::{pcg, unit_float};

/// The largest finite f32: `splat_max` clamps +inf to it.
const LARGEST: f32 = 3.402_823_5e38;

/// Cells of a `res`^3 grid, if the kernel's u32 count does not overflow.
pub fn n_cells(res: u32) -> Option<u32> {
    res.checked_mul(res).and_then(|r2| r2.checked_mul(res))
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
    let cells = n_cells(p.res)
        .filter(|&c| c > 0)
        .ok_or_else(|| format!("GridParams.res {}: res^3 must be in 1..2^32 (the kernel draws modulo it)", p.res))?;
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
        let c = [cell % p.res, (cell / p.res) % p.res, cell / (p.res * p.res)];
        let h1 = pcg(h ^ 0x68e3_1da4);
        let h2 = pcg(h1);
        let h3 = pcg(h2);
        let jitter = [unit_float(h1), unit_float(h2), unit_float(h3)];
        let res = p.res as f32;
        for a in 0..3 {
            positions.push((c[a] as f32 + jitter[a]) / res);
        }
    }
    Ok((out_cells, positions))
}

/// The value `splat_max` takes the max with: the optical thickness
/// `sigma step_size` of one minimal step, NaN and negatives as 0, +inf as the
/// largest float.
pub fn splat_value(sigma: f32, step_size: f32) -> f32 {
    let v = sigma * step_size;
    let v = if v > 0.0 { v } else { 0.0 };
    v.min(LARGEST)
}

/// `splat_max` for samples `0..p.n`: `tmp_bits[cells[k]] = max(tmp_bits[cells[k]],
/// bits(splat_value(sigma[k])))` as u32 (for the non-negative floats the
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

/// The occupancy threshold `min(threshold, sum / n_cells)` (in f32, as the kernel).
pub fn bitfield_limit(sum: f32, p: &GridParams) -> f32 {
    let cells = p.res.wrapping_mul(p.res).wrapping_mul(p.res);
    p.threshold.min(sum / cells as f32)
}

/// `bitfield` for words `0..p.n`: bit `b` of word `w` set iff cell
/// `c = 32 w + b` exists (`c < res^3`) and `grid[c] > bitfield_limit(sum)`.
/// `sum` is the grid's sum (`bf_sum[0]`).
pub fn bitfield(grid: &[f32], sum: f32, p: &GridParams) -> Result<Vec<u32>, String> {
    let cells = n_cells(p.res).ok_or_else(|| format!("GridParams.res {}: res^3 overflows the kernel's u32", p.res))?;
    if u64::from(p.n) * 32 > u64::from(u32::MAX) + 1 {
        return Err(format!("GridParams.n {} words: 32 n overflows the kernel's u32 cell index", p.n));
    }
    let read = (u64::from(p.n) * 32).min(u64::from(cells));
    if (grid.len() as u64) < read {
        return Err(format!("GridParams.n {} words read {read} grid values, {} given", p.n, grid.len()));
    }
    let limit = bitfield_limit(sum, p);
    Ok((0..p.n)
        .map(|w| {
            (0..32u32)
                .filter(|&b| {
                    let c = 32 * w + b;
                    c < cells && grid[c as usize] > limit
                })
                .fold(0u32, |word, b| word | 1 << b)
        })
        .collect())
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
