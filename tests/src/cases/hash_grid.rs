//! The hash encoding (`kernels/hash_grid.wgsl` through
//! `yamata_nerf::model::hash_grid`): the host's level table against the
//! oracle's, forward and every backward against the f64 oracle with the
//! bounds of `tolerance::hash_*`, the device's gradient against central
//! differences on a small colliding table, the stress grid (cell
//! boundaries, box faces, outside the box, table sizes 2^10..2^22, a 4-entry
//! table) and NaN coordinates, every forward in both shapes (a point or
//! four per invocation); the f16 storage's forward, before and after an
//! optimizer step; the forward that copies an earlier pass's rows.

use rand::Rng;
use rand_pcg::Pcg64;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata::kernels::hash_grid::LevelInfo;
use yamata_nerf::model::adam::{Adam, AdamConfig, ParamGroup};
use yamata_nerf::model::hash_grid::{BackwardMode, EncodingReuse, ForwardShape, HashGrid, HashGridConfig, TablePrecision, NO_SOURCE};
use yamata_nerf::model::ModelError;
use yamata_reference::hash_grid::{self as oracle, finite_difference, GridSpec};

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

/// A config from its essentials (`max` None: `per_level_scale` = `growth`).
fn config(levels: u32, features: u32, log2t: u32, base: f64, max: Option<f64>, growth: f64) -> HashGridConfig {
    HashGridConfig {
        n_levels: levels,
        n_features_per_level: features,
        log2_hashmap_size: log2t,
        base_resolution: base,
        max_resolution: max,
        per_level_scale: if max.is_some() { None } else { Some(growth) },
        ..HashGridConfig::default()
    }
}

/// The oracle's own layout of a config (from the math, not from the host).
fn spec(c: &HashGridConfig) -> GridSpec {
    GridSpec {
        n_levels: c.n_levels,
        n_features: c.n_features_per_level,
        log2_hashmap_size: c.log2_hashmap_size,
        base_resolution: c.base_resolution,
        per_level_scale: match (c.per_level_scale, c.max_resolution) {
            (Some(b), _) => b,
            (None, Some(m)) => GridSpec::growth(c.n_levels, c.base_resolution, m),
            (None, None) => 1.0,
        },
    }
}

pub(crate) fn oracle_levels(c: &HashGridConfig) -> Result<Vec<LevelInfo>, yamata::Error> {
    spec(c).levels().map_err(|e| yamata::Error::BufferRange(format!("oracle layout: {e}")))
}

fn oracle_error(e: oracle::GridError) -> yamata::Error {
    yamata::Error::BufferRange(format!("oracle: {e}"))
}

/// Points in the unit cube: `n_random` uniform ones, then `n_rays` rays of
/// `per_ray` consecutive samples `step` apart (coherent: at coarse levels
/// a workgroup's tile shares a few cells, which the merged backward sums
/// in workgroup memory), which may leave the cube (clamped).
pub(crate) fn positions(rng: &mut Pcg64, n_random: usize, n_rays: usize, per_ray: usize, step: f32) -> Vec<f32> {
    let mut p: Vec<f32> = (0..3 * n_random).map(|_| rng.random::<f32>()).collect();
    for _ in 0..n_rays {
        let o: [f32; 3] = [rng.random(), rng.random(), rng.random()];
        let d: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-3);
        for k in 0..per_ray {
            let t = k as f32 * step;
            p.extend((0..3).map(|a| o[a] + t * d[a] / len));
        }
    }
    p
}

fn random_table(rng: &mut Pcg64, n: usize) -> Vec<f32> {
    inputs::uniform_f32(rng, n, -1.0, 1.0)
}

/// What the device computed for one config.
struct DeviceRun {
    encoding: Vec<f32>,
    /// Empty without a backward.
    grads: Vec<f32>,
}

/// Forward in `shape` (and with `d_out` the backward, in `mode`) of
/// `table` at `positions`, in one submission.
#[allow(clippy::too_many_arguments)]
fn run_device(
    device: &dyn Device,
    c: &HashGridConfig,
    table: &[f32],
    positions: &[f32],
    d_out: Option<&[f32]>,
    shape: ForwardShape,
    mode: BackwardMode,
) -> Result<DeviceRun, yamata::Error> {
    let mut grid = HashGrid::new(device, c.clone()).map_err(device_error)?;
    grid.set_forward_shape(shape);
    grid.set_backward_mode(mode);
    grid.write_params(device, table).map_err(device_error)?;
    let n = (positions.len() / 3) as u32;
    let pos = TypedBuffer::from_slice(device, positions)?;
    let width = grid.output_width() as usize;
    // Poisoned, so an encoding the kernel forgets to write shows up.
    let out = TypedBuffer::from_slice(device, &vec![f32::NAN; n as usize * width])?;
    let d = d_out.map(|g| TypedBuffer::from_slice(device, g)).transpose()?;
    let mut rec = Recording::new();
    grid.record_forward(&mut rec, device, pos.buffer(), n, out.buffer()).map_err(device_error)?;
    if let Some(d) = &d {
        grid.record_zero_grads(&mut rec);
        grid.record_backward(&mut rec, device, pos.buffer(), n, d.buffer()).map_err(device_error)?;
    }
    rec.submit(device, SubmitOptions::default())?;
    let grads = if d.is_some() { grid.read_grads(device).map_err(device_error)? } else { Vec::new() };
    Ok(DeviceRun { encoding: out.read(device)?, grads })
}

pub(crate) fn device_error(e: ModelError) -> yamata::Error {
    match e {
        ModelError::Device(d) => d,
        other => yamata::Error::BufferRange(other.to_string()),
    }
}

fn slacks(levels: &[LevelInfo]) -> Vec<f64> {
    levels.iter().map(|l| tolerance::hash_position_slack(l.scale)).collect()
}

/// Encodings vs the oracle.
pub(crate) fn compare_forward(
    levels: &[LevelInfo],
    nf: usize,
    table: &[f32],
    positions: &[f32],
    got: &[f32],
) -> Result<Comparison, yamata::Error> {
    compare_forward_as(levels, nf, table, positions, got, TablePrecision::F32)
}

/// Encodings vs the oracle on the f32 `table`, read from it (`F32`) or
/// from its f16 copy (`F16`: `tolerance::hash_encode_half`).
pub(crate) fn compare_forward_as(
    levels: &[LevelInfo],
    nf: usize,
    table: &[f32],
    positions: &[f32],
    got: &[f32],
    precision: TablePrecision,
) -> Result<Comparison, yamata::Error> {
    let (want, bound) = forward_bounds(levels, nf, table, positions, precision)?;
    let got: Vec<f64> = got.iter().map(|&v| f64::from(v)).collect();
    Ok(Comparison::new(&got, &want, &bound))
}

/// The oracle's encodings and their per-float bounds.
fn forward_bounds(
    levels: &[LevelInfo],
    nf: usize,
    table: &[f32],
    positions: &[f32],
    precision: TablePrecision,
) -> Result<(Vec<f64>, Vec<f64>), yamata::Error> {
    let (want, magnitude) = oracle::forward_with_magnitude(levels, nf, table, positions).map_err(oracle_error)?;
    let slack = slacks(levels);
    let vmax: Vec<f64> = levels
        .iter()
        .map(|l| {
            let r = l.offset as usize * nf..(l.offset + l.size) as usize * nf;
            table[r].iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()))
        })
        .collect();
    let width = levels.len() * nf;
    let bound: Vec<f64> = (0..want.len())
        .map(|i| {
            let l = (i % width) / nf;
            match precision {
                TablePrecision::F32 => tolerance::hash_encode(magnitude[i], slack[l], vmax[l]),
                TablePrecision::F16 => tolerance::hash_encode_half(magnitude[i], slack[l], vmax[l]),
            }
        })
        .collect();
    Ok((want, bound))
}

/// The oracle's gradient table, its per-float bounds and the largest
/// number of contributions to one float.
pub(crate) fn oracle_backward(
    levels: &[LevelInfo],
    nf: usize,
    floats: usize,
    positions: &[f32],
    d_out: &[f32],
) -> Result<(Vec<f64>, Vec<f64>, u32), yamata::Error> {
    let want = oracle::backward(levels, nf, floats, positions, d_out).map_err(oracle_error)?;
    let m = oracle::scatter_magnitude(levels, nf, floats, positions, d_out, &slacks(levels)).map_err(oracle_error)?;
    let bound = (0..floats).map(|i| tolerance::hash_scatter(m.terms[i], m.abs_sum[i], m.position[i])).collect();
    Ok((want, bound, m.terms.iter().copied().max().unwrap_or(0)))
}

/// One config, forward (in both shapes) and (in each mode) backward,
/// against the oracle.
struct Checked {
    /// Both forward shapes' encodings.
    forward: Comparison,
    merged: Comparison,
    atomic: Comparison,
    /// The per-level backward (the CPU shape).
    level: Comparison,
    /// Largest number of contributions to one gradient float.
    deepest: u32,
}

fn check(device: &dyn Device, c: &HashGridConfig, table: &[f32], positions: &[f32], d_out: &[f32]) -> Result<Checked, yamata::Error> {
    let levels = oracle_levels(c)?;
    let nf = c.n_features_per_level as usize;
    let merged = run_device(device, c, table, positions, Some(d_out), ForwardShape::Points, BackwardMode::Merged)?;
    let atomic = run_device(device, c, table, positions, Some(d_out), ForwardShape::Points, BackwardMode::Atomic)?;
    // The CPU shapes together, as a CPU device trains.
    let level = run_device(device, c, table, positions, Some(d_out), ForwardShape::Quads, BackwardMode::PerLevel)?;
    let forward = compare_forward(&levels, nf, table, positions, &merged.encoding)?
        .merge(compare_forward(&levels, nf, table, positions, &level.encoding)?);
    let (want, bound, deepest) = oracle_backward(&levels, nf, merged.grads.len(), positions, d_out)?;
    let cmp = |got: &[f32]| {
        let got: Vec<f64> = got.iter().map(|&v| f64::from(v)).collect();
        Comparison::new(&got, &want, &bound)
    };
    Ok(Checked { forward, merged: cmp(&merged.grads), atomic: cmp(&atomic.grads), level: cmp(&level.grads), deepest })
}

/// Inputs for a config: its table and output gradients.
pub(crate) fn inputs_for(rng: &mut Pcg64, c: &HashGridConfig, positions: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let table = random_table(rng, c.n_params());
    let d_out = inputs::uniform_f32(rng, positions.len() / 3 * c.output_width() as usize, -1.0, 1.0);
    (table, d_out)
}

/// The main config: 8 levels from 16 to 256 with T = 2^14, so levels 0
/// and 1 are dense (V = 17, 25) and 2..7 hashed.
fn main_config() -> HashGridConfig {
    config(8, 2, 14, 16.0, Some(256.0), 0.0)
}

pub fn levels(_device: &dyn Device) -> CaseResult {
    let configs = [
        HashGridConfig::default(),
        HashGridConfig::instant_ngp(16.0),
        main_config(),
        config(3, 2, 5, 2.0, None, 2.0),
        config(12, 8, 17, 4.0, None, 1.7),
        config(1, 1, 10, 16.0, Some(16.0), 0.0),
    ];
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for c in &configs {
        let host = c.levels();
        let math = oracle_levels(c)?;
        if host.len() != math.len() {
            return Err(yamata::Error::BufferRange(format!("{} host levels, {} from the math", host.len(), math.len())));
        }
        for (h, m) in host.iter().zip(&math) {
            got.extend([h.offset, h.size, h.dense_side].map(f64::from));
            got.push(f64::from(h.scale));
            want.extend([m.offset, m.size, m.dense_side].map(f64::from));
            want.push(f64::from(m.scale));
        }
        got.push(c.n_params() as f64);
        want.push((oracle::n_entries(&math) * u64::from(c.n_features_per_level)) as f64);
    }
    Ok(vec![Outcome::new("hash_grid.levels", Comparison::uniform(&got, &want, tolerance::EXACT))
        .with_note(format!("host layout = the math's, {} configs; exact", configs.len()))])
}

pub fn forward(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.forward");
    let mut out = Vec::new();
    let c = main_config();
    let pos = positions(&mut rng, 2048, 16, 64, 1.0 / 512.0);
    let (table, _) = inputs_for(&mut rng, &c, &pos);
    let run = run_device(device, &c, &table, &pos, None, ForwardShape::Points, BackwardMode::Merged)?;
    let cmp = compare_forward(&oracle_levels(&c)?, 2, &table, &pos, &run.encoding)?;
    out.push(Outcome::new("hash_grid.forward", cmp).with_note(format!(
        "{} points, L=8 F=2 T=2^14 16..256 (2 dense levels)",
        pos.len() / 3
    )));
    // Four points per invocation: a count that leaves a partial quad and a
    // partial tile (2053 = 8 tiles of 256 + 5), on poisoned outputs.
    let quad_pos = positions(&mut rng, 1029, 16, 64, 1.0 / 512.0);
    let (quad_table, _) = inputs_for(&mut rng, &c, &quad_pos);
    let run = run_device(device, &c, &quad_table, &quad_pos, None, ForwardShape::Quads, BackwardMode::Merged)?;
    let cmp = compare_forward(&oracle_levels(&c)?, 2, &quad_table, &quad_pos, &run.encoding)?;
    out.push(Outcome::new("hash_grid.forward quads", cmp).with_note(format!(
        "{} points (a partial quad and tile), L=8 F=2 T=2^14 16..256",
        quad_pos.len() / 3
    )));
    // The other widths on a smaller grid, in both shapes.
    let mut widths = Comparison::default();
    for f in [1, 4, 8] {
        let c = config(4, f, 10, 4.0, Some(64.0), 0.0);
        let pos = positions(&mut rng, 256, 4, 64, 1.0 / 256.0);
        let (table, _) = inputs_for(&mut rng, &c, &pos);
        for shape in [ForwardShape::Points, ForwardShape::Quads] {
            let run = run_device(device, &c, &table, &pos, None, shape, BackwardMode::Merged)?;
            widths = widths.merge(compare_forward(&oracle_levels(&c)?, f as usize, &table, &pos, &run.encoding)?);
        }
    }
    out.push(Outcome::new("hash_grid.forward F=1,4,8", widths).with_note("L=4 T=2^10 4..64, points and quads"));
    Ok(out)
}

/// The f16 storage (`table_precision: f16`, `forward_half`): the encoding
/// from the table's binary16 copy against the f64 oracle on the f32 table,
/// within forward's bound plus the storage's rounding; it must also lie
/// outside the f32 bound somewhere (else the kernel did not read the
/// copy). Then one backward and Adam step: the forward after it reads the
/// updated table (the optimizer refreshed the copy).
pub fn forward_half(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.forward_half");
    let half = |c: HashGridConfig| HashGridConfig { table_precision: TablePrecision::F16, ..c };
    let c = half(main_config());
    let pos = positions(&mut rng, 2048, 16, 64, 1.0 / 512.0);
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let levels = oracle_levels(&c)?;
    let run = run_device(device, &c, &table, &pos, None, ForwardShape::Points, BackwardMode::Merged)?;
    let cmp = compare_forward_as(&levels, 2, &table, &pos, &run.encoding, TablePrecision::F16)?;
    let as_f32 = compare_forward(&levels, 2, &table, &pos, &run.encoding)?;
    if as_f32.failures == 0 {
        return Err(yamata::Error::BufferRange(
            "the f16 table's encoding is within the f32 forward's bound everywhere: the kernel did not read the f16 copy".into(),
        ));
    }
    let mut out = vec![Outcome::new("hash_grid.forward f16 table", cmp).with_note(format!(
        "{} points, L=8 F=2 T=2^14; {} of {} encodings outside the f32 bound (the storage shows)",
        pos.len() / 3,
        as_f32.failures,
        as_f32.elements
    ))];
    let mut widths = Comparison::default();
    for f in [1, 4, 8] {
        let c = half(config(4, f, 10, 4.0, Some(64.0), 0.0));
        let pos = positions(&mut rng, 256, 4, 64, 1.0 / 256.0);
        let (table, _) = inputs_for(&mut rng, &c, &pos);
        let run = run_device(device, &c, &table, &pos, None, ForwardShape::Points, BackwardMode::Merged)?;
        widths = widths.merge(compare_forward_as(&oracle_levels(&c)?, f as usize, &table, &pos, &run.encoding, TablePrecision::F16)?);
    }
    out.push(Outcome::new("hash_grid.forward f16 table F=1,4,8", widths).with_note("L=4 T=2^10 4..64"));

    // backward -> Adam step -> forward, in one submission.
    let grid = HashGrid::new(device, c.clone()).map_err(device_error)?;
    grid.write_params(device, &table).map_err(device_error)?;
    let group = ParamGroup::hash_table("table", grid.params().clone(), grid.grads().clone(), grid.n_params() as u32)
        .with_half_copy(grid.half_table().cloned());
    let adam = Adam::new(device, AdamConfig::default(), vec![group]).map_err(device_error)?;
    let n = (pos.len() / 3) as u32;
    let pos_b = TypedBuffer::from_slice(device, &pos)?;
    let d = TypedBuffer::from_slice(device, &d_out)?;
    let enc = TypedBuffer::from_slice(device, &vec![f32::NAN; run.encoding.len()])?;
    let mut rec = Recording::new();
    grid.record_backward(&mut rec, device, pos_b.buffer(), n, d.buffer()).map_err(device_error)?;
    adam.record_step(&mut rec, device);
    grid.record_forward(&mut rec, device, pos_b.buffer(), n, enc.buffer()).map_err(device_error)?;
    rec.submit(device, SubmitOptions::default())?;
    let updated = grid.read_params(device).map_err(device_error)?;
    let moved = updated.iter().zip(&table).filter(|(a, b)| a != b).count();
    if moved == 0 {
        return Err(yamata::Error::BufferRange("the Adam step changed no table value".into()));
    }
    let after = compare_forward_as(&levels, 2, &updated, &pos, &enc.read(device)?, TablePrecision::F16)?;
    out.push(
        Outcome::new("hash_grid.forward f16 table after an Adam step", after)
            .with_note(format!("against the updated f32 table ({moved} values moved by ~lr = 1e-2)")),
    );
    Ok(out)
}

/// The occlusion pass's forward (`forward_reuse`, `forward_quads_reuse`):
/// point p gets row `sources[p]` of the earlier encodings exactly, and a
/// point without a source (`NO_SOURCE`) the encoding, within forward's
/// bound. As in the second march, each "ray" of 16 points has a source for
/// a prefix of random length (0 to 16, so quads mix) pointing at
/// consecutive rows of an earlier batch; those rows hold random values, not
/// encodings, so a point encoded instead of copied fails, and the rows no
/// source names are NaN. 2053 points: a partial quad and tile.
pub fn forward_reuse(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.forward_reuse");
    let c = main_config();
    let levels = oracle_levels(&c)?;
    let width = c.output_width() as usize;
    let pos = positions(&mut rng, 1029, 16, 64, 1.0 / 512.0);
    let n = pos.len() / 3;
    let (table, _) = inputs_for(&mut rng, &c, &pos);
    let previous_rows = n + 64;
    let mut previous = vec![f32::NAN; previous_rows * width];
    let mut sources = vec![NO_SOURCE; n];
    let mut next_row = 7usize;
    for ray in (0..n).step_by(16) {
        let len = (n - ray).min(16);
        let prefix = rng.random_range(0..=len);
        for k in 0..prefix {
            sources[ray + k] = (next_row + k) as u32;
            for v in &mut previous[(next_row + k) * width..(next_row + k + 1) * width] {
                *v = rng.random_range(-1.0..1.0);
            }
        }
        next_row += prefix + rng.random_range(0..3usize);
    }
    let hits = sources.iter().filter(|&&s| s != NO_SOURCE).count();
    let want = oracle::forward_reuse(&levels, 2, &table, &pos, &sources, &previous).map_err(oracle_error)?;
    // Copied rows exactly, encoded ones within forward's bound.
    let (_, mut bound) = forward_bounds(&levels, 2, &table, &pos, TablePrecision::F32)?;
    for (i, b) in bound.iter_mut().enumerate() {
        if sources[i / width] != NO_SOURCE {
            *b = tolerance::EXACT;
        }
    }
    let mut out = Vec::new();
    for shape in [ForwardShape::Points, ForwardShape::Quads] {
        let mut grid = HashGrid::new(device, c.clone()).map_err(device_error)?;
        grid.set_forward_shape(shape);
        grid.write_params(device, &table).map_err(device_error)?;
        let b_pos = TypedBuffer::from_slice(device, &pos)?;
        let b_sources = TypedBuffer::from_slice(device, &sources)?;
        let b_previous = TypedBuffer::from_slice(device, &previous)?;
        let b_out = TypedBuffer::from_slice(device, &vec![f32::NAN; n * width])?;
        let mut rec = Recording::new();
        let reuse = EncodingReuse { sources: b_sources.buffer(), previous: b_previous.buffer() };
        grid.record_forward_reusing(&mut rec, device, b_pos.buffer(), n as u32, reuse, b_out.buffer()).map_err(device_error)?;
        rec.submit(device, SubmitOptions::default())?;
        let got: Vec<f64> = b_out.read(device)?.iter().map(|&v| f64::from(v)).collect();
        out.push(Outcome::new(format!("hash_grid.forward_reuse {}", shape.name()), Comparison::new(&got, &want, &bound)).with_note(format!(
            "{n} points, {hits} copied (exact), the rest encoded; L=8 F=2 T=2^14"
        )));
    }
    Ok(out)
}

pub fn backward(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.backward");
    let c = main_config();
    let pos = positions(&mut rng, 1024, 32, 64, 1.0 / 1024.0);
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let main = check(device, &c, &table, &pos, &d_out)?;
    let note = format!("{} points (1024 random, 32 rays x 64); up to {} terms per float", pos.len() / 3, main.deepest);
    let mut merged = Comparison::default();
    let mut atomic = Comparison::default();
    let mut level = Comparison::default();
    for f in [1, 4, 8] {
        let c = config(4, f, 10, 4.0, Some(64.0), 0.0);
        let pos = positions(&mut rng, 128, 4, 64, 1.0 / 256.0);
        let (table, d_out) = inputs_for(&mut rng, &c, &pos);
        let r = check(device, &c, &table, &pos, &d_out)?;
        merged = merged.merge(r.merged);
        atomic = atomic.merge(r.atomic);
        level = level.merge(r.level);
    }
    Ok(vec![
        Outcome::new("hash_grid.backward merged", main.merged).with_note(note),
        Outcome::new("hash_grid.backward atomic", main.atomic),
        Outcome::new("hash_grid.backward per-level", main.level),
        Outcome::new("hash_grid.backward F=1,4,8", merged.merge(atomic).merge(level)).with_note("every mode, L=4 T=2^10"),
    ])
}

/// The device's gradient against central differences of the f64 forward,
/// on 3 levels and a 32-entry table: level 0 dense (27 entries), levels 1
/// and 2 hashed (125 and 729 vertices into 32 entries: every entry
/// collides).
pub fn finite_differences(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.finite_difference");
    let c = config(3, 2, 5, 2.0, None, 2.0);
    let mut pos = positions(&mut rng, 48, 2, 8, 1.0 / 64.0);
    // On cell boundaries of every level (p = 1, 2, 4) and a cube corner.
    pos.extend([0.5, 0.25, 0.75, 1.0, 0.0, 1.0]);
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let levels = oracle_levels(&c)?;
    let table64: Vec<f64> = table.iter().map(|&v| f64::from(v)).collect();
    let g64: Vec<f64> = d_out.iter().map(|&v| f64::from(v)).collect();
    let numeric = finite_difference::table_gradient(&levels, 2, &table64, &pos, &g64).map_err(oracle_error)?;
    let (_, bound, _) = oracle_backward(&levels, 2, table.len(), &pos, &d_out)?;
    let mut out = Vec::new();
    for mode in [BackwardMode::Merged, BackwardMode::Atomic, BackwardMode::PerLevel] {
        let run = run_device(device, &c, &table, &pos, Some(&d_out), ForwardShape::Points, mode)?;
        let got: Vec<f64> = run.grads.iter().map(|&v| f64::from(v)).collect();
        // The device's f32 error (its model) plus the difference quotient's.
        let b: Vec<f64> = bound.iter().zip(&numeric).map(|(b, n)| b + tolerance::finite_difference(*n)).collect();
        out.push(
            Outcome::new(format!("hash_grid.backward vs central diff ({mode:?})"), Comparison::new(&got, &numeric, &b))
                .with_note("f64 central differences; L=3, T=2^5, all hashed entries collide"),
        );
    }
    Ok(out)
}

/// Coordinates that matter at the stress config's level 0 (scale 16:
/// p = 16 x + 0.5 is exact) and everywhere: cell boundaries, cell centres,
/// the box faces, just inside and outside them, far outside, infinities,
/// subnormals.
fn special_coordinates() -> Vec<f32> {
    let mut v: Vec<f32> = (0..=16).map(|k| (k as f32 - 0.5) / 16.0).filter(|&x| x >= 0.0).collect();
    v.extend((0..16).map(|k| k as f32 / 16.0));
    v.extend([
        0.0,
        -0.0,
        1.0,
        1.0 - f32::EPSILON / 2.0,
        f32::EPSILON,
        1e-40,
        -1e-7,
        1.0 + 1e-7,
        1.0 + f32::EPSILON,
        -3.0,
        7.5,
        f32::MAX,
        -f32::MAX,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ]);
    v
}

pub fn stress(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.stress");
    let mut out = Vec::new();

    // Boundaries, faces, outside: each special value on each axis of
    // random points, and all face/outside corners.
    let c = config(4, 2, 16, 17.0, None, 2.0);
    let special = special_coordinates();
    let mut pos = Vec::new();
    for &s in &special {
        for axis in 0..3 {
            let mut p: [f32; 3] = [rng.random(), rng.random(), rng.random()];
            p[axis] = s;
            pos.extend(p);
        }
    }
    let faces = [0.0, 1.0, -1e-7, 1.0 + 1e-7];
    for &x in &faces {
        for &y in &faces {
            for &z in &faces {
                pos.extend([x, y, z]);
            }
        }
    }
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let r = check(device, &c, &table, &pos, &d_out)?;
    out.push(
        Outcome::new("hash_grid.stress boundaries+faces", r.forward.merge(r.merged).merge(r.atomic).merge(r.level)).with_note(format!(
            "{} points; scales 16, 33, 67, 135; fwd + every bwd",
            pos.len() / 3
        )),
    );

    // Table sizes 2^10 .. 2^22 (2 levels: 16 and 2048; few points).
    let mut sizes = Comparison::default();
    for log2t in [10, 14, 18, 22] {
        let c = config(2, 2, log2t, 16.0, Some(2048.0), 0.0);
        let pos = positions(&mut rng, 192, 1, 64, 1.0 / 4096.0);
        let (table, d_out) = inputs_for(&mut rng, &c, &pos);
        let r = check(device, &c, &table, &pos, &d_out)?;
        sizes = sizes.merge(r.forward).merge(r.merged).merge(r.atomic).merge(r.level);
    }
    out.push(Outcome::new("hash_grid.stress T=2^10..2^22", sizes).with_note("L=2, 256 points, fwd + every bwd"));

    // Collisions: 3 hashed levels into 4 entries; 512 points pile
    // hundreds of contributions onto each float.
    let c = config(3, 2, 2, 8.0, None, 2.0);
    let pos = positions(&mut rng, 256, 4, 64, 1.0 / 128.0);
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let r = check(device, &c, &table, &pos, &d_out)?;
    out.push(
        Outcome::new("hash_grid.stress collisions", r.forward.merge(r.merged).merge(r.atomic).merge(r.level))
            .with_note(format!("T=2^2, 512 points, up to {} terms per float", r.deepest)),
    );

    // An odd-length table at F = 1 (one dense level of 5^3 entries): the
    // forwards and the per-level backward read it in pairs of floats, and
    // the corner (1, 1, 1) reaches its last entry, whose pair ends in the
    // buffer's padding float.
    let c = config(1, 1, 16, 4.0, None, 2.0);
    let mut pos = positions(&mut rng, 64, 2, 32, 1.0 / 64.0);
    for &x in &faces {
        for &y in &faces {
            for &z in &faces {
                pos.extend([x, y, z]);
            }
        }
    }
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    if c.n_params() % 2 == 0 {
        return Err(yamata::Error::BufferRange(format!("the odd-table row's table has {} floats", c.n_params())));
    }
    let r = check(device, &c, &table, &pos, &d_out)?;
    out.push(
        Outcome::new("hash_grid.stress F=1 odd table", r.forward.merge(r.merged).merge(r.atomic).merge(r.level))
            .with_note(format!("{} floats, {} points with the box's corners, fwd + every bwd", c.n_params(), pos.len() / 3)),
    );
    Ok(out)
}

/// A NaN coordinate propagates (kernels/hash_grid.wgsl): the point's
/// encoding is NaN at every level, the other points are untouched, and the
/// backward adds NaN into the entries of that point's cells (coordinate 0
/// on the NaN axis), exactly where the oracle puts it.
pub fn non_finite(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("hash_grid.non_finite");
    let c = config(3, 2, 8, 4.0, None, 2.0);
    let mut pos = positions(&mut rng, 32, 0, 0, 0.0);
    pos[3 * 5] = f32::NAN;
    pos[3 * 9 + 1] = f32::NAN;
    pos[3 * 20..3 * 21].copy_from_slice(&[f32::NAN; 3]);
    let (table, d_out) = inputs_for(&mut rng, &c, &pos);
    let r = check(device, &c, &table, &pos, &d_out)?;
    let levels = oracle_levels(&c)?;
    let want = oracle::forward(&levels, 2, &table, &pos).map_err(oracle_error)?;
    let width = 3 * 2;
    let nan_rows = [5, 9, 20];
    let all_nan = nan_rows.iter().all(|&p| want[p * width..(p + 1) * width].iter().all(|v| v.is_nan()));
    let others_finite = (0..pos.len() / 3).filter(|p| !nan_rows.contains(p)).all(|p| want[p * width..(p + 1) * width].iter().all(|v| v.is_finite()));
    if !(all_nan && others_finite) {
        return Err(yamata::Error::BufferRange("the oracle does not propagate NaN as documented".into()));
    }
    Ok(vec![
        Outcome::new("hash_grid.non_finite forward", r.forward).with_note("NaN x, y, xyz: NaN rows, others exact"),
        Outcome::new("hash_grid.non_finite backward", r.merged.merge(r.atomic).merge(r.level)).with_note("NaN lands where the oracle puts it"),
    ])
}
