//! The cpu device's `mlp` entry points (`kernels/mlp.wgsl`), computed by the
//! f64 oracle [`yamata_reference::mlp`] and stored in the kernels' f32 layouts.
//!
//! The tiled and the naive kernels have one contract, so they share one
//! implementation here. The network's shape comes from the kernel build's
//! override values (all five shape overrides must be given explicitly);
//! HALF_WEIGHTS = 1 reads the weights as binary16 pairs, widened exactly.
//!
//! Weight gradients: the GPU kernels add each workgroup's contribution into
//! slice `workgroup_id % n_slices` of the gradient buffer; only the sum over
//! slices is meaningful (that is what `reduce_slices` and every caller use),
//! so the cpu device adds the whole batch's gradient into slice 0.
//!
//! Rows are independent and spread over the cores in fixed chunks of
//! [`ROWS_PER_TASK`]; the weight gradient is each chunk's f64 sum over its
//! rows, the chunk sums added in chunk order (module `parallel`), so it is
//! the same on any number of threads.

use yamata_compute::{Error, Result, Specialization};

use crate::entries::Entry;
use crate::memory::Bindings;
use crate::parallel::{self, ROWS_PER_TASK};
use yamata_kernels::mlp::MlpParams;
use yamata_reference::mlp::{self, MlpShape, ROWS};

/// A decoded, checked dispatch of an `mlp` entry.
#[derive(Clone, Copy, Debug)]
pub(crate) enum MlpPlan {
    Forward { shape: MlpShape, half: bool, n: usize, store: bool },
    Backward { shape: MlpShape, half: bool, n: usize, want_d_input: bool, store_deltas: bool },
    ReduceSlices { n_params: usize, n_slices: usize },
    WeightGrad { shape: MlpShape, n: usize, n_slices: usize },
}

/// Decode and check one dispatch. `fits(slot, need, what)` checks that
/// binding `slot` has `need` elements; `bad` makes a launch error.
pub(crate) fn plan(
    entry: Entry,
    p: &MlpParams,
    spec: &Specialization,
    groups: [u32; 3],
    block: usize,
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
    bad: &dyn Fn(String) -> Error,
) -> Result<MlpPlan> {
    let shape = MlpShape::from_overrides(spec).map_err(|e| bad(format!("the network's shape: {e}")))?;
    let n = p.n_rows as usize;
    let n64 = u64::from(p.n_rows);
    let per_row = |width: usize| n64 * width as u64;
    let n_params = shape.n_params() as u64;
    // The weights' 32-bit words: one per f32, or one per pair of halves.
    let half = spec.get("HALF_WEIGHTS").is_some_and(|&v| v != 0.0);
    let weight_words = if half { n_params.div_ceil(2) } else { n_params };
    // Workgroups that get work: a tile (tiled) or a sample (naive) each.
    let per_group = match entry {
        Entry::MlpForward | Entry::MlpBackward => {
            if block != shape.width {
                return Err(bad(format!(
                    "workgroup size {block}: the tiled kernels run WIDTH = {} invocations",
                    shape.width
                )));
            }
            ROWS
        }
        Entry::MlpForwardBlocked | Entry::MlpBackwardBlocked | Entry::MlpForwardWide | Entry::MlpBackwardWide => {
            if block != (shape.width / 4).max(1) {
                return Err(bad(format!(
                    "workgroup size {block}: the blocked and wide kernels run WIDTH / 4 = {} invocations",
                    (shape.width / 4).max(1)
                )));
            }
            ROWS
        }
        _ => block.max(1),
    };
    let busy_groups = n64.div_ceil(per_group as u64).min(u64::from(groups[0]));
    Ok(match entry {
        Entry::MlpForward | Entry::MlpForwardNaive | Entry::MlpForwardBlocked | Entry::MlpForwardWide => {
            fits(0, per_row(shape.input), "n_rows x IN_DIM inputs")?;
            fits(1, weight_words, "the network's parameters")?;
            fits(2, per_row(shape.output), "n_rows x OUT_DIM outputs")?;
            let store = p.store_activations != 0;
            if store {
                fits(3, record_elements(entry, &shape, n), "the record: n_rows rounded up to 16, HIDDEN_LAYERS WIDTH + OUT_DIM floats each")?;
            }
            MlpPlan::Forward { shape, half, n, store }
        }
        Entry::MlpBackward | Entry::MlpBackwardNaive | Entry::MlpBackwardBlocked | Entry::MlpBackwardWide => {
            fits(0, per_row(shape.input), "n_rows x IN_DIM inputs")?;
            fits(1, weight_words, "the network's parameters")?;
            fits(2, record_elements(entry, &shape, n), "the record: n_rows rounded up to 16, HIDDEN_LAYERS WIDTH + OUT_DIM floats each")?;
            fits(3, per_row(shape.output), "n_rows x OUT_DIM output gradients")?;
            let slices = u64::from(p.n_slices.max(1)).min(busy_groups);
            fits(4, slices * n_params, "one gradient slice per busy workgroup, up to n_slices")?;
            let want_d_input = p.want_d_input != 0;
            if want_d_input {
                fits(5, per_row(shape.input), "n_rows x IN_DIM input gradients")?;
            }
            // The split shape (backward and backward_blocked only: the wide
            // backward has none and adds weight gradients whatever the
            // override says): the delta record instead of weight gradients.
            let store_deltas = !matches!(entry, Entry::MlpBackwardNaive | Entry::MlpBackwardWide) && spec.get("STORE_DELTAS").is_some_and(|&v| v != 0.0);
            if store_deltas {
                let (act, delta) = split_strides(&shape);
                let rows = split_rows(n) as u64;
                fits(6, rows * delta as u64 / 4, "the delta record: n_rows rounded up to 16, DELTA4 vec4s each")?;
                fits(7, rows * act as u64 / 4, "the activation record: n_rows rounded up to 16, ACT4 vec4s each")?;
            }
            MlpPlan::Backward { shape, half, n, want_d_input, store_deltas }
        }
        Entry::MlpWeightGrad => {
            let n_slices = p.n_slices.max(1);
            if groups[1] != n_slices || groups[2] != 1 {
                return Err(bad(format!(
                    "grid {groups:?}: weight_grad runs one row of workgroups per slice, [_, n_slices = {n_slices}, 1]"
                )));
            }
            let blocks: u64 = (0..shape.n_layers())
                .map(|l| (shape.layer_out(l).div_ceil(4) * shape.layer_in(l).div_ceil(8)) as u64)
                .sum();
            if u64::from(groups[0]) * block as u64 <= blocks.saturating_sub(1) {
                return Err(bad(format!("{} invocations over x for {blocks} weight blocks", u64::from(groups[0]) * block as u64)));
            }
            let (act, delta) = split_strides(&shape);
            let rows = split_rows(n) as u64;
            fits(0, rows * act as u64 / 4, "the activation record: n_rows rounded up to 16, ACT4 vec4s each")?;
            fits(1, rows * delta as u64 / 4, "the delta record: n_rows rounded up to 16, DELTA4 vec4s each")?;
            fits(2, u64::from(n_slices) * n_params, "n_slices x N_PARAMS slices")?;
            MlpPlan::WeightGrad { shape, n, n_slices: n_slices as usize }
        }
        Entry::MlpReduceSlices => {
            fits(0, u64::from(p.n_slices) * n_params, "n_slices x N_PARAMS slices")?;
            fits(1, n_params, "the network's parameter gradients")?;
            MlpPlan::ReduceSlices { n_params: n_params as usize, n_slices: p.n_slices as usize }
        }
        other => return Err(bad(format!("{other:?} is not an mlp entry"))),
    })
}

/// Rows of the split shape's records: the batch rounded up to 16-row tiles.
fn split_rows(n: usize) -> usize {
    n.div_ceil(ROWS) * ROWS
}

/// Elements of the training record for n rows (whole tiles of 16 rows):
/// floats, or for the wide kernels, which see it as its tiles' columns,
/// `Rows16`s of 16 floats.
fn record_elements(entry: Entry, shape: &MlpShape, n: usize) -> u64 {
    let floats = (split_rows(n) * shape.record()) as u64;
    match entry {
        Entry::MlpForwardWide | Entry::MlpBackwardWide => floats / ROWS as u64,
        _ => floats,
    }
}

/// Where column c of row s is in the training record (`kernels/mlp.wgsl`,
/// `record_at`): tiles of 16 rows, each column-major.
fn record_at(shape: &MlpShape, s: usize, c: usize) -> usize {
    s / ROWS * ROWS * shape.record() + c * ROWS + s % ROWS
}

/// Floats per row of the split shape's records (`kernels/mlp.wgsl`,
/// `bw_deltas`): activations x (padded to 4 columns) then a_1..a_H; deltas
/// d_1..d_{H+1} (the last padded to 4).
fn split_strides(shape: &MlpShape) -> (usize, usize) {
    let hidden = shape.hidden_layers * shape.width;
    (4 * shape.input.div_ceil(4) + hidden, hidden + 4 * shape.output.div_ceil(4))
}

/// Column of a_l's input k in the activation record (l = 0: x).
fn act_column(shape: &MlpShape, l: usize, k: usize) -> usize {
    if l == 0 { k } else { 4 * shape.input.div_ceil(4) + (l - 1) * shape.width + k }
}

fn short(kernel: &str, n: usize, len: usize) -> Error {
    Error::InvalidLaunch { kernel: kernel.into(), reason: format!("{n} elements needed, the buffer has {len}") }
}

/// The network's weights: binding `slot`'s f32s, or its binary16 pairs widened.
fn weights(b: &Bindings<'_>, slot: usize, shape: &MlpShape, half: bool, kernel: &str) -> Result<Vec<f32>> {
    let n = shape.n_params();
    if half {
        let packed = prefix(b.read::<u32>(slot)?, n.div_ceil(2), kernel)?;
        Ok(yamata_reference::primitives::unpack_half(packed, n))
    } else {
        Ok(prefix(b.read::<f32>(slot)?, n, kernel)?.to_vec())
    }
}

fn prefix<'s, T>(slice: &'s [T], n: usize, kernel: &str) -> Result<&'s [T]> {
    slice.get(..n).ok_or_else(|| short(kernel, n, slice.len()))
}

fn prefix_mut<'s>(slice: &'s mut [f32], n: usize, kernel: &str) -> Result<&'s mut [f32]> {
    let len = slice.len();
    slice.get_mut(..n).ok_or_else(|| short(kernel, n, len))
}

impl MlpPlan {
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        match self {
            MlpPlan::Forward { shape, half, n, store } => {
                let x = prefix(b.read::<f32>(0)?, n * shape.input, kernel)?;
                let w = &weights(&b, 1, &shape, half, kernel)?;
                let chunks = parallel::map_chunks(n, ROWS_PER_TASK, |rows| {
                    mlp::forward(&shape, w, &x[rows.start * shape.input..rows.end * shape.input], rows.len())
                });
                let fwd = || chunks.iter().flatten();
                let out = prefix_mut(b.write::<f32>(2)?, n * shape.output, kernel)?;
                for (dst, f) in out.chunks_exact_mut(shape.output).zip(fwd()) {
                    for (d, &y) in dst.iter_mut().zip(&f.y) {
                        *d = y as f32;
                    }
                }
                if store {
                    let rec = prefix_mut(b.write::<f32>(3)?, split_rows(n) * shape.record(), kernel)?;
                    for (s, f) in fwd().enumerate() {
                        for (c, v) in f.record().into_iter().enumerate() {
                            rec[record_at(&shape, s, c)] = v as f32;
                        }
                    }
                }
            }
            MlpPlan::Backward { shape, half, n, want_d_input, store_deltas } => {
                let x = prefix(b.read::<f32>(0)?, n * shape.input, kernel)?;
                let w = &weights(&b, 1, &shape, half, kernel)?;
                let tiled = prefix(b.read::<f32>(2)?, split_rows(n) * shape.record(), kernel)?;
                // Row-major, as the reference takes it.
                let width = shape.record();
                let rec: Vec<f32> = (0..n * width).map(|i| tiled[record_at(&shape, i / width, i % width)]).collect();
                let dy = prefix(b.read::<f32>(3)?, n * shape.output, kernel)?;
                let chunks = parallel::map_chunks(n, ROWS_PER_TASK, |r| {
                    let rows = |width: usize| r.start * width..r.end * width;
                    mlp::backward(&shape, w, &x[rows(shape.input)], &rec[rows(shape.record())], &dy[rows(shape.output)], r.len())
                });
                if store_deltas {
                    // Row-major records (split_strides); rows past the
                    // batch up to its last tile are 0.
                    let (act, delta) = split_strides(&shape);
                    let rows = split_rows(n);
                    let deltas = prefix_mut(b.write::<f32>(6)?, rows * delta, kernel)?;
                    deltas.fill(0.0);
                    for (r, s) in chunks.iter().flat_map(|c| &c.samples).enumerate() {
                        for (l, d) in s.deltas.iter().enumerate() {
                            for (j, &g) in d.iter().enumerate() {
                                deltas[r * delta + l * shape.width + j] = g as f32;
                            }
                        }
                    }
                    let acts = prefix_mut(b.write::<f32>(7)?, rows * act, kernel)?;
                    acts.fill(0.0);
                    for r in 0..n {
                        for k in 0..shape.input {
                            acts[r * act + k] = x[r * shape.input + k];
                        }
                        for l in 1..=shape.hidden_layers {
                            for k in 0..shape.width {
                                acts[r * act + act_column(&shape, l, k)] = rec[r * shape.record() + (l - 1) * shape.width + k];
                            }
                        }
                    }
                } else if n > 0 {
                    // Slice 0 holds the whole batch (module docs).
                    let d_weights =
                        parallel::sum_in_order(chunks.iter().map(|c| c.d_weights.as_slice()), shape.n_params());
                    let dw = prefix_mut(b.write::<f32>(4)?, shape.n_params(), kernel)?;
                    for (d, &g) in dw.iter_mut().zip(&d_weights) {
                        *d = (f64::from(*d) + g) as f32;
                    }
                }
                if want_d_input {
                    let dx = prefix_mut(b.write::<f32>(5)?, n * shape.input, kernel)?;
                    for (dst, s) in dx.chunks_exact_mut(shape.input).zip(chunks.iter().flat_map(|c| &c.samples)) {
                        for (d, &g) in dst.iter_mut().zip(&s.d_input) {
                            *d = g as f32;
                        }
                    }
                }
            }
            MlpPlan::WeightGrad { shape, n, n_slices } => {
                let (act, delta) = split_strides(&shape);
                let rows = split_rows(n);
                let acts = prefix(b.read::<f32>(0)?, rows * act, kernel)?;
                let deltas = prefix(b.read::<f32>(1)?, rows * delta, kernel)?;
                let n_params = shape.n_params();
                // Slice s sums rows [s c, s c + c), c = ceil(rows /
                // n_slices), in f64; every slice is written.
                let chunk = rows.div_ceil(n_slices).max(1);
                let sums = parallel::map_items(n_slices, 1, |s| {
                    let mut g = vec![0.0f64; n_params];
                    let slice = (s * chunk).min(rows)..((s + 1) * chunk).min(rows);
                    for l in 0..shape.n_layers() {
                        let (n_in, off) = (shape.layer_in(l), shape.layer_offset(l));
                        for j in 0..shape.layer_out(l) {
                            for k in 0..n_in {
                                g[off + j * n_in + k] = slice
                                    .clone()
                                    .map(|r| {
                                        f64::from(deltas[r * delta + l * shape.width + j])
                                            * f64::from(acts[r * act + act_column(&shape, l, k)])
                                    })
                                    .sum();
                            }
                        }
                    }
                    g
                });
                let out = prefix_mut(b.write::<f32>(2)?, n_slices * n_params, kernel)?;
                for (dst, g) in out.chunks_exact_mut(n_params).zip(&sums) {
                    for (o, &v) in dst.iter_mut().zip(g) {
                        *o = v as f32;
                    }
                }
            }
            MlpPlan::ReduceSlices { n_params, n_slices } => {
                let slices = prefix(b.read::<f32>(0)?, n_slices * n_params, kernel)?;
                let dw = prefix_mut(b.write::<f32>(1)?, n_params, kernel)?;
                for (p, d) in dw.iter_mut().enumerate() {
                    let sum: f64 = (0..n_slices).map(|i| f64::from(slices[i * n_params + p])).sum();
                    *d = (f64::from(*d) + sum) as f32;
                }
            }
        }
        Ok(())
    }
}
