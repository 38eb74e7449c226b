//! The occupancy grid's update (`kernels/occupancy.wgsl`) driven
//! directly: cell sampling (sequential sweep, uniform, rejection sampling
//! of occupied cells, cells of nested cascades), the max-splat (NaN,
//! infinities, negative densities; each cascade's own step), the decay,
//! the bitfield (values at and around the threshold, a mean-limited grid
//! built so no value lies within the division's rounding of the limit,
//! cascades under cascade 0's mean) and the cascades' max pooling.

use rand::Rng;
use rand_pcg::Pcg64;
use yamata::kernels::occupancy::{Bitfield, BitfieldMip, BitfieldPool, Decay, GridParams, SampleCells, SplatMax};
use yamata::kernels::EntryPoint;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference::occupancy as oracle;

use super::{CaseResult, Outcome};
use crate::compare::{to_f64, u32_to_f64, Comparison};
use crate::tolerance::{self, DIV, U};
use crate::inputs;

fn oracle_error(e: String) -> yamata::Error {
    yamata::Error::BufferRange(format!("oracle: {e}"))
}

fn params(n: u32, res: u32) -> GridParams {
    GridParams { n, res, decay: 0.95, threshold: 0.01, step_size: 3.0 * 1.732_050_8 / 1024.0, ..Default::default() }
}

fn random_bits(rng: &mut Pcg64, cells: usize, p_set: f64) -> Vec<u32> {
    let mut bits = vec![0u32; cells.div_ceil(32)];
    for c in 0..cells {
        if rng.random_bool(p_set) {
            bits[c / 32] |= 1 << (c % 32);
        }
    }
    bits
}

fn sample_one(device: &dyn Device, label: &str, p: GridParams, bits: &[u32]) -> Result<Outcome, yamata::Error> {
    let k = SampleCells::kernel(device, &Default::default())?;
    let n = p.n as usize;
    let b_bits = TypedBuffer::from_slice(device, bits)?;
    let b_cells = TypedBuffer::from_slice(device, &vec![u32::MAX; n])?;
    let b_pos = TypedBuffer::from_slice(device, &vec![f32::NAN; 3 * n])?;
    let mut rec = Recording::new();
    k.dispatch_items(&mut rec, device, &SampleCells { sc_bits: &b_bits, sc_cells: &b_cells, sc_positions: &b_pos }, &p, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    let (cells, pos) = (b_cells.read(device)?, b_pos.read(device)?);
    let (want_cells, want_pos) = oracle::sample_cells(bits, &p).map_err(oracle_error)?;
    // Cells are integer hashing: exact. A position y = (c + j) / res, with
    // c, j and res exact f32, is one sum (u |c + j| = u res |y|, so u |y|
    // after the division) and one division (DIV |y|); in a cascade of
    // scale s (a power of two) x = (1 - s) / 2 + s y adds one rounding of
    // the sum of two non-negative terms (the first exact), so with s y <= x
    // the error is at most (2u + DIV) |x|. On both sides: 2x.
    let bound: Vec<f64> = want_pos.iter().map(|&w| 2.0 * ((2.0 * U + DIV) * f64::from(w).abs() + tolerance::UNDERFLOW)).collect();
    let hit = want_cells.iter().filter(|&&c| (bits[c as usize / 32] >> (c % 32)) & 1 == 1).count();
    let cmp = Comparison::uniform(&u32_to_f64(&cells), &u32_to_f64(&want_cells), tolerance::EXACT)
        .merge(Comparison::new(&to_f64(&pos), &to_f64(&want_pos), &bound));
    Ok(Outcome::new(format!("occupancy.sample {label}"), cmp).with_note(format!("{n} cells, {hit} occupied; cells exact")))
}

pub fn sample(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("occupancy.sample");
    let bits16 = random_bits(&mut rng, 16 * 16 * 16, 0.1);
    let bits128 = random_bits(&mut rng, 128 * 128 * 128, 0.3);
    // The sweep wraps around the last cell.
    let seq = GridParams { sequential: 1, first_cell: 128 * 128 * 128 - 100, seed: rng.random(), ..params(3001, 128) };
    let uniform = GridParams { n_uniform: 3001, seed: rng.random(), ..params(3001, 16) };
    // A quarter uniform, the rest rejection-sampled among 10% occupied
    // cells: 0.9^16 of them exhaust the tries and keep the last draw.
    let rejection = GridParams { n_uniform: 750, seed: rng.random(), ..params(3001, 16) };
    let rejection128 = GridParams { n_uniform: 100, seed: rng.random(), ..params(3001, 128) };
    // Three cascades of 16^3: the sweep across the boundary of cascades 0
    // and 1, and rejection sampling over all three.
    let bits_cascades = random_bits(&mut rng, 3 * 16 * 16 * 16, 0.1);
    let seq_cascades = GridParams { sequential: 1, first_cell: 4096 - 1500, cascades: 3, seed: rng.random(), ..params(3001, 16) };
    let rejection_cascades = GridParams { n_uniform: 750, cascades: 3, seed: rng.random(), ..params(3001, 16) };
    Ok(vec![
        sample_one(device, "sequential", seq, &bits128)?,
        sample_one(device, "uniform", uniform, &bits16)?,
        sample_one(device, "occupied", rejection, &bits16)?,
        sample_one(device, "occupied res128", rejection128, &bits128)?,
        sample_one(device, "sequential 3 cascades", seq_cascades, &bits_cascades)?,
        sample_one(device, "occupied 3 cascades", rejection_cascades, &bits_cascades)?,
    ])
}

/// An update's inputs: samples (their cells and densities) and the grid
/// before (`tmp`: the splat target, `grid`: the decayed values).
pub(crate) struct UpdateInputs {
    pub(crate) sample_cells: Vec<u32>,
    pub(crate) sigma: Vec<f32>,
    pub(crate) tmp0: Vec<u32>,
    pub(crate) grid0: Vec<f32>,
    /// splat_max's parameters (n = samples) and decay's (n = cells).
    pub(crate) p: GridParams,
    pub(crate) pd: GridParams,
}

/// splat_max then decay, one submission: tmp and grid after each.
pub fn update(device: &dyn Device) -> CaseResult {
    let inputs = update_inputs(4099, 6000, true); // cells: not a multiple of any workgroup size
    let [splat, decay] = check_update(device, &inputs)?;
    let (cells, n) = (inputs.grid0.len(), inputs.sigma.len());
    // Three cascades of 8^3 and 3 cells past the last: the same unit,
    // sigma step, in every one.
    let mut cascaded = update_inputs(3 * 512 + 3, 6000, true);
    cascaded.p = GridParams { res: 8, cascades: 3, ..cascaded.p };
    cascaded.pd = GridParams { res: 8, cascades: 3, ..cascaded.pd };
    let [splat3, _] = check_update(device, &cascaded)?;
    Ok(vec![
        Outcome::new("occupancy.update splat_max", splat).with_note(format!("{n} samples into {cells} cells; NaN, +-inf, <0; exact")),
        Outcome::new("occupancy.update decay", decay).with_note("one rounding of decay*grid; tmp zeroed"),
        Outcome::new("occupancy.update splat_max 3 cascades", splat3)
            .with_note("one optical-thickness unit in every cascade; exact"),
    ])
}

/// `n` samples into `cells` cells; with `special`, NaN, infinities and
/// negative densities among them, and three cells whose only sample is one.
pub(crate) fn update_inputs(cells: usize, n: usize, special: bool) -> UpdateInputs {
    let mut rng = inputs::rng("occupancy.update");
    // Many samples per cell (collisions through the atomic), a few cells
    // never hit (their tmp stays).
    let mut sample_cells: Vec<u32> = (0..n).map(|_| rng.random_range(0..cells as u32 - 3)).collect();
    let mut sigma: Vec<f32> = (0..n).map(|_| inputs::log_uniform(&mut rng, 1e-3, 1e4)).collect();
    if special {
        let special = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, -0.0, 0.0, f32::MAX, 1e38, -f32::NAN];
        for (i, v) in special.into_iter().enumerate() {
            sigma[7 * i] = v;
        }
        // Some cells whose only sample is special.
        let lone = [cells as u32 - 3, cells as u32 - 2, cells as u32 - 1];
        for (i, &c) in lone.iter().enumerate() {
            let s = n - 1 - i;
            sample_cells[s] = c;
            sigma[s] = special[i];
        }
    }
    let tmp0: Vec<u32> = (0..cells).map(|c| if c % 3 == 0 { 0 } else { inputs::log_uniform(&mut rng, 1e-4, 1.0).to_bits() }).collect();
    let grid0: Vec<f32> = (0..cells).map(|c| if c % 5 == 0 { 0.0 } else { inputs::log_uniform(&mut rng, 1e-4, 1e3) }).collect();
    let mut p = params(n as u32, 16);
    p.seed = 1;
    let pd = GridParams { n: cells as u32, ..p };
    UpdateInputs { sample_cells, sigma, tmp0, grid0, p, pd }
}

/// The update on the device against the oracle: (splat_max, decay).
pub(crate) fn check_update(device: &dyn Device, u: &UpdateInputs) -> Result<[Comparison; 2], yamata::Error> {
    let (sample_cells, sigma, tmp0, grid0, p, pd) = (&u.sample_cells, &u.sigma, &u.tmp0, &u.grid0, u.p, u.pd);
    let (cells, n) = (grid0.len(), sigma.len());
    let ks = SplatMax::kernel(device, &Default::default())?;
    let kd = Decay::kernel(device, &Default::default())?;
    let b_cells = TypedBuffer::from_slice(device, sample_cells)?;
    let b_sigma = TypedBuffer::from_slice(device, sigma)?;
    let b_tmp = TypedBuffer::from_slice(device, tmp0)?;
    let b_tmp_copy = TypedBuffer::<u32>::new(device, cells)?;
    let b_grid = TypedBuffer::from_slice(device, grid0)?;
    let mut rec = Recording::new();
    ks.dispatch_items(&mut rec, device, &SplatMax { sm_cells: &b_cells, sm_sigma: &b_sigma, sm_tmp: &b_tmp }, &p, n as u64);
    rec.copy(b_tmp.buffer(), b_tmp_copy.buffer(), (4 * cells) as u64);
    kd.dispatch_items(&mut rec, device, &Decay { dc_tmp: &b_tmp, dc_grid: &b_grid }, &pd, cells as u64);
    rec.submit(device, SubmitOptions::default())?;

    // splat_max: one correctly rounded product and integer max: exact (the
    // products stay >= 5e-6, far from the subnormals a GPU may flush).
    let mut want_tmp = tmp0.clone();
    oracle::splat_max(sample_cells, sigma, &mut want_tmp, &p).map_err(oracle_error)?;
    let splat = Comparison::uniform(&u32_to_f64(&b_tmp_copy.read(device)?), &u32_to_f64(&want_tmp), tolerance::EXACT);

    // decay: max(decay grid, tmp): exact up to the product's rounding;
    // tmp cleared exactly.
    let mut want_grid = grid0.clone();
    let mut tmp_after = want_tmp.clone();
    oracle::decay(&mut tmp_after, &mut want_grid, &pd).map_err(oracle_error)?;
    let bound: Vec<f64> = grid0.iter().map(|&g| U * f64::from(g * pd.decay).abs()).collect();
    let decay = Comparison::new(&to_f64(&b_grid.read(device)?), &to_f64(&want_grid), &bound)
        .merge(Comparison::uniform(&u32_to_f64(&b_tmp.read(device)?), &u32_to_f64(&tmp_after), tolerance::EXACT));
    Ok([splat, decay])
}

#[allow(clippy::too_many_arguments)]
fn bitfield_one(
    device: &dyn Device,
    label: &str,
    res: u32,
    cascades: u32,
    threshold: f32,
    grid: &[f32],
    sum: f32,
) -> Result<Outcome, yamata::Error> {
    let cells = (res as usize).pow(3) * cascades as usize;
    let words = cells.div_ceil(32);
    let p = GridParams { threshold, cascades, ..params(words as u32, res) };
    let k = Bitfield::kernel(device, &Default::default())?;
    let b_grid = TypedBuffer::from_slice(device, grid)?;
    let b_sum = TypedBuffer::from_slice(device, &[sum])?;
    // One word past n: must stay.
    let b_bits = TypedBuffer::from_slice(device, &vec![0xdead_beefu32; words + 1])?;
    let mut rec = Recording::new();
    k.dispatch_items(&mut rec, device, &Bitfield { bf_grid: &b_grid, bf_sum: &b_sum, bf_bits: &b_bits }, &p, words as u64);
    rec.submit(device, SubmitOptions::default())?;
    let mut want = oracle::bitfield(grid, sum, &p).map_err(oracle_error)?;
    want.push(0xdead_beef);
    let got = b_bits.read(device)?;
    let set: u32 = want[..words].iter().map(|w| w.count_ones()).sum();
    // Compare bit by bit, so the report names a cell.
    let bits = |v: &[u32]| -> Vec<f64> { v.iter().flat_map(|w| (0..32).map(move |b| f64::from((w >> b) & 1))).collect() };
    let cmp = Comparison::uniform(&bits(&got), &bits(&want), tolerance::EXACT);
    Ok(Outcome::new(format!("occupancy.bitfield {label}"), cmp).with_note(format!("{cells} cells, {set} set; exact")))
}

pub fn bitfield(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("occupancy.bitfield");
    // Threshold-limited (the mean is far above it): min(threshold, .) is
    // the threshold exactly and `>` is exact, so values at the threshold
    // and one ulp either side decide exactly. 125 cells: a partial last word.
    let threshold = 0.01f32;
    let mut grid: Vec<f32> = (0..125).map(|_| rng.random_range(0.0..2.0)).collect();
    let near = [
        threshold,
        f32::from_bits(threshold.to_bits() + 1),
        f32::from_bits(threshold.to_bits() - 1),
        0.0,
        f32::NAN,
        f32::INFINITY,
        -1.0,
    ];
    for (i, v) in near.into_iter().enumerate() {
        grid[3 + 11 * i] = v;
    }
    let finite_sum: f64 = grid.iter().filter(|v| v.is_finite()).map(|&v| f64::from(v)).sum();
    let threshold_case = bitfield_one(device, "threshold", 5, 1, threshold, &grid, finite_sum as f32)?;

    // Mean-limited (threshold far above): the kernel's limit is
    // fl(sum / f32(cells)) within DIV of the exact quotient on any backend;
    // values inside [q (1 - 4 DIV), q (1 + 4 DIV)] could go either way, so
    // they are moved 1e-4 relative away, and the quotient is the oracle's
    // f32 one computed from the given sum (the sum is an input buffer).
    let res = 32u32;
    let cells = (res as usize).pow(3);
    let mut grid: Vec<f32> = (0..cells).map(|_| inputs::log_uniform(&mut rng, 1e-4, 10.0)).collect();
    let sum = grid.iter().map(|&v| f64::from(v)).sum::<f64>() as f32;
    let q = f64::from(sum) / cells as f64;
    let margin = 4.0 * DIV * q;
    let mut moved = 0;
    for v in &mut grid {
        let d = f64::from(*v) - q;
        if d.abs() <= margin {
            *v = (q * if d >= 0.0 { 1.0 + 1e-4 } else { 1.0 - 1e-4 }) as f32;
            moved += 1;
        }
    }
    // A few exactly next to the limit's band, on purpose.
    for (i, f) in [1.0 + 1e-4, 1.0 - 1e-4, 1.0 + 1e-3, 1.0 - 1e-3].into_iter().enumerate() {
        grid[100 * i + 1] = (q * f) as f32;
    }
    let mean_case = bitfield_one(device, "mean", res, 1, 1e9, &grid, sum)?;
    let note = format!("{} moved off the limit", moved);
    // Two more cascades (the same values reversed, then again): the limit
    // is the mean of all cells, sum / (3 res^3), given as 3 sum so the
    // quotient is the one the values were moved off.
    let mut cascaded = grid.clone();
    for v in grid.iter().rev().chain(grid.iter()) {
        cascaded.push(*v);
    }
    let cascades_case = bitfield_one(device, "mean 3 cascades", res, 3, 1e9, &cascaded, 3.0 * sum)?;
    // Threshold-limited in 3 cascades of 4^3 (the mean far above): cascade
    // k's limit is threshold 2^-k exactly (a power-of-two scaling), so
    // values at it and one ulp either side decide exactly, per cascade.
    let mut grid: Vec<f32> = (0..3 * 64).map(|_| rng.random_range(0.0..0.02)).collect();
    for k in 0..3 {
        let t = threshold * 0.5f32.powi(k as i32);
        for (i, v) in [t, f32::from_bits(t.to_bits() + 1), f32::from_bits(t.to_bits() - 1), 2.0 * t, 0.5 * t].into_iter().enumerate() {
            grid[64 * k + 5 * i + 1] = v;
        }
    }
    let cascades_threshold = bitfield_one(device, "threshold 3 cascades", 4, 3, threshold, &grid, 1e9)?;
    Ok(vec![
        threshold_case,
        Outcome { note: format!("{}; {note}", mean_case.note), ..mean_case },
        Outcome { note: format!("{}; the mean of all cascades", cascades_case.note), ..cascades_case },
        Outcome { note: format!("{}; threshold 2^-k in cascade k", cascades_threshold.note), ..cascades_threshold },
    ])
}

/// `bitfield_pool` of each cascade in turn, as the grid's update runs it.
fn pool_one(device: &dyn Device, label: &str, res: u32, cascades: u32, bits: &[u32]) -> Result<Outcome, yamata::Error> {
    let k = BitfieldPool::kernel(device, &Default::default())?;
    let words = (res as usize).pow(3) / 32;
    let b_bits = TypedBuffer::from_slice(device, bits)?;
    let mut want = bits.to_vec();
    let mut rec = Recording::new();
    for level in 1..cascades {
        let p = GridParams { level, cascades, ..params(words as u32, res) };
        k.dispatch_items(&mut rec, device, &BitfieldPool { bp_bits: &b_bits }, &p, words as u64);
        oracle::bitfield_pool(&mut want, &p).map_err(oracle_error)?;
    }
    rec.submit(device, SubmitOptions::default())?;
    let got = b_bits.read(device)?;
    let set = |v: &[u32]| -> u32 { v.iter().map(|w| w.count_ones()).sum() };
    let added = set(&want) - set(bits);
    let as_bits = |v: &[u32]| -> Vec<f64> { v.iter().flat_map(|w| (0..32).map(move |b| f64::from((w >> b) & 1))).collect() };
    let cmp = Comparison::uniform(&as_bits(&got), &as_bits(&want), tolerance::EXACT);
    Ok(Outcome::new(format!("occupancy.pool {label}"), cmp)
        .with_note(format!("{cascades} cascades of {res}^3, {added} bits set by pooling; exact")))
}

pub fn pool(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("occupancy.pool");
    // Sparse (pooling sets many bits) and one word past the last cascade
    // that must stay.
    let mut sparse = random_bits(&mut rng, 4 * 16 * 16 * 16, 0.02);
    sparse.push(0xdead_beef);
    let dense = random_bits(&mut rng, 2 * 32 * 32 * 32, 0.5);
    Ok(vec![pool_one(device, "sparse res16", 16, 4, &sparse)?, pool_one(device, "dense res32", 32, 2, &dense)?])
}

/// `bitfield_mip` of every level in turn after the cells, as the grid's
/// update runs it; the words past the last level must stay.
fn mip_one(device: &dyn Device, label: &str, res: u32, cascades: u32, cells: &[u32]) -> Result<Outcome, yamata::Error> {
    use yamata_reference::ray_march::{bitfield_words, mip_words, mips_for};
    let k = BitfieldMip::kernel(device, &Default::default())?;
    let mips = mips_for(res);
    let total = bitfield_words(res, cascades, mips).unwrap_or(0);
    let mut bits = cells.to_vec();
    // Poison in the levels (every word is overwritten) and one word past them.
    bits.resize(total, 0x5a5a_5a5a);
    bits.push(0xdead_beef);
    let b_bits = TypedBuffer::from_slice(device, &bits)?;
    let mut want = bits.clone();
    let mut rec = Recording::new();
    for level in 1..=mips {
        let words = mip_words(res, cascades, level).unwrap_or(0);
        let p = GridParams { level, cascades, ..params(words as u32, res) };
        k.dispatch_items(&mut rec, device, &BitfieldMip { bm_bits: &b_bits }, &p, words as u64);
    }
    oracle::bitfield_mips(&mut want, res, cascades, mips).map_err(oracle_error)?;
    rec.submit(device, SubmitOptions::default())?;
    let got = b_bits.read(device)?;
    let set: u32 = want[cells.len()..total].iter().map(|w| w.count_ones()).sum();
    let as_bits = |v: &[u32]| -> Vec<f64> { v.iter().flat_map(|w| (0..32).map(move |b| f64::from((w >> b) & 1))).collect() };
    let cmp = Comparison::uniform(&as_bits(&got), &as_bits(&want), tolerance::EXACT);
    Ok(Outcome::new(format!("occupancy.mip {label}"), cmp)
        .with_note(format!("{cascades} cascades of {res}^3, {mips} levels, {set} block bits set; exact")))
}

pub fn mip(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("occupancy.mip");
    // Sparse (most blocks empty at the first levels) and dense (most set),
    // one and several cascades; 12^3 has levels of 6^3 and 3^3 (not whole
    // words).
    let sparse = random_bits(&mut rng, 32 * 32 * 32, 0.002);
    let cascaded = random_bits(&mut rng, 3 * 16 * 16 * 16, 0.01);
    let dense = random_bits(&mut rng, 2 * 12 * 12 * 12, 0.3);
    Ok(vec![
        mip_one(device, "sparse res32", 32, 1, &sparse)?,
        mip_one(device, "sparse res16 3 cascades", 16, 3, &cascaded)?,
        mip_one(device, "dense res12 2 cascades", 12, 2, &dense)?,
    ])
}
