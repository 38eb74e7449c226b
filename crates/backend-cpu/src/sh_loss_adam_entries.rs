//! The cpu device's entry points of three small families, computed by their
//! f64 oracles and stored in the kernels' f32 layouts:
//! - `spherical_harmonics::encode` ([`yamata_reference::spherical_harmonics`]);
//! - `loss::loss` ([`yamata_reference::loss`]): the gradient is stored, the loss is
//!   *added* to `loss_out[0]` (the kernel adds each workgroup's share with a
//!   float atomic into a result the caller zeroed);
//! - `adam::update` ([`yamata_reference::adam`]): skipped elements are not written, a
//!   gradient is cleared only where it was non-zero (exactly the kernel's
//!   writes); `update_blocks` stores back what a skipped element holds,
//!   the same bits, so both are this one plan over the elements the
//!   dispatch covers (`update_half(_blocks)` also keep the binary16 copy;
//!   `update_quads` covers four elements an invocation, whole quads only).
//!
//! On the cores: the encoding in fixed chunks of directions, Adam in fixed
//! chunks of parameters (both element-wise: the oracle's values exactly);
//! the loss stays sequential (one f64 sum over all elements, as the oracle
//! specifies, and cheap: a few channels per ray).

use yamata_compute::{Error, Result};

use crate::entries::{params_of, Entry};
use rayon::prelude::*;

use crate::memory::Bindings;
use crate::parallel::{self, ELEMENTS_PER_TASK, ROWS_PER_TASK};
use yamata_kernels as declared;
use yamata_kernels::adam::AdamParams;
use yamata_kernels::loss::LossParams;
use yamata_kernels::spherical_harmonics::ShParams;
use yamata_reference::adam;
use yamata_reference::loss::{self, Kind, Shape};
use yamata_reference::spherical_harmonics as sh;

/// A decoded, checked dispatch of one of these entries.
#[derive(Clone, Copy, Debug)]
pub(crate) enum ShLossAdamPlan {
    Sh(ShParams),
    Loss { params: LossParams, kind: Kind },
    /// The elements `range` of the group stepped; `half`: `update_half`,
    /// which also rewrites the binary16 copy's words of the pairs it changed.
    Adam { params: AdamParams, half: bool, range: (usize, usize) },
}

/// Which of Adam's four entries a dispatch is.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AdamShape {
    /// `update_half(_blocks)`: an invocation per pair, the binary16 copy kept.
    pub(crate) half: bool,
    /// `update(_half)_blocks`: no invocation may be spare.
    pub(crate) whole_blocks: bool,
    /// `update_quads`: an invocation per four elements, whole quads only.
    pub(crate) quads: bool,
}

/// Decode and check one dispatch: every index the kernel touches must lie
/// in its binding (`fits(slot, need, what)`: binding `slot` has `need`
/// elements), and parameters outside the kernel's contract are refused
/// (`bad`). Grid semantics: both are 1-D grid-stride loops whose results
/// do not depend on `groups.x` (checked by the caller); Adam is
/// [`plan_adam`].
pub(crate) fn plan(
    entry: Entry,
    params: &[u8],
    block: usize,
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
    bad: &dyn Fn(String) -> Error,
) -> Result<ShLossAdamPlan> {
    match entry {
        Entry::ShEncode => {
            let p = params_of::<declared::spherical_harmonics::Encode>(params, bad)?;
            if !(1..=sh::MAX_DEGREE).contains(&p.degree) {
                return Err(bad(format!("degree {}: the kernel evaluates 1..={} bands", p.degree, sh::MAX_DEGREE)));
            }
            let width = sh::width(p.degree) as u64;
            if p.n > 1 && u64::from(p.out_offset) + width > u64::from(p.out_stride) {
                return Err(bad(format!(
                    "output rows of stride {} with {width} values at offset {} overlap: invocations would race",
                    p.out_stride, p.out_offset
                )));
            }
            if p.n > 0 {
                let last = u64::from(p.n - 1);
                fits(0, last * u64::from(p.in_stride) + 3, "3 floats per direction at in_stride")?;
                fits(1, last * u64::from(p.out_stride) + u64::from(p.out_offset) + width, "the output rows")?;
            }
            Ok(ShLossAdamPlan::Sh(p))
        }
        Entry::Loss => {
            if !block.is_power_of_two() {
                return Err(bad(format!(
                    "WORKGROUP_SIZE {block} is not a power of two: the kernel's tree reduction would drop partial sums"
                )));
            }
            let p = params_of::<declared::loss::Loss>(params, bad)?;
            let kind = Kind::from_params(&p).ok_or_else(|| bad(format!("loss kind {} (0 = L2, 1 = Huber)", p.kind)))?;
            if let Kind::Huber { delta } = kind {
                if !(delta > 0.0 && delta.is_finite()) {
                    return Err(bad(format!("Huber delta {delta}: must be finite and > 0")));
                }
            }
            let total = u64::from(p.n_rows) * u64::from(p.channels);
            if total >= 1 << 24 {
                return Err(bad(format!("{total} elements: f32(N C) is exact only below 2^24")));
            }
            if p.n_rows > 0 && p.channels > 0 {
                if p.pred_stride < p.channels || p.grad_stride < p.channels {
                    return Err(bad(format!(
                        "strides pred {} / grad {} below {} channels: rows would overlap",
                        p.pred_stride, p.grad_stride, p.channels
                    )));
                }
                let last = u64::from(p.n_rows - 1);
                fits(0, last * u64::from(p.pred_stride) + u64::from(p.channels), "pred rows")?;
                fits(1, total, "n_rows x channels targets")?;
                if p.weighted != 0 {
                    fits(2, u64::from(p.n_rows), "one weight per row")?;
                }
                fits(3, last * u64::from(p.grad_stride) + u64::from(p.channels), "grad rows")?;
            }
            fits(4, 1, "the loss")?;
            Ok(ShLossAdamPlan::Loss { params: p, kind })
        }
        other => Err(bad(format!("{other:?} is not a spherical_harmonics or loss entry"))),
    }
}

/// Decode and check an Adam dispatch. Grid semantics: one element (`half`:
/// pair) per invocation, workgroups numbered `x + y * groups.x` (z must be
/// 1), invocation k on element `first + k` (pair `first / 2 + k`, `first`
/// even); a grid too small for the group updates only the elements it
/// covers, and so does this plan (which elements are updated is
/// observable). The straight-line entries have no guard, so a grid that
/// reaches past the group (past its complete pairs) is refused.
/// `update_quads`: quad `first / 4 + k` per invocation (`first` a multiple
/// of 4), only the group's whole quads (its last n % 4 elements are
/// `update`'s).
pub(crate) fn plan_adam(
    params: &[u8],
    block: usize,
    groups: [u32; 3],
    shape: AdamShape,
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
    bad: &dyn Fn(String) -> Error,
) -> Result<ShLossAdamPlan> {
    if groups[2] != 1 {
        return Err(bad(format!(
            "grid {groups:?}: workgroups are numbered x + y * groups.x; workgroups along z would redo the work"
        )));
    }
    let p = params_of::<declared::adam::Update>(params, bad)?;
    let n = u64::from(p.n);
    for slot in 0..4 {
        if shape.quads {
            fits(slot, n / 4, "the n / 4 whole quads of params, grads and both moments")?;
        } else {
            fits(slot, n, "n elements of params, grads and both moments")?;
        }
    }
    if shape.quads && p.first % 4 != 0 {
        return Err(bad(format!("first = {}: update_quads steps whole quads, so the first element is a multiple of 4", p.first)));
    }
    if shape.half {
        fits(4, n.div_ceil(2), "ceil(n / 2) words of the binary16 copy")?;
        if p.first % 2 != 0 {
            return Err(bad(format!("first = {}: update_half steps pairs, so the first element is even", p.first)));
        }
    }
    let per_unit = if shape.half { 2 } else if shape.quads { 4 } else { 1 };
    let units = if shape.half { n.div_ceil(2) } else if shape.quads { n / 4 } else { n };
    let first = u64::from(p.first) / per_unit;
    let covered = u64::from(groups[0]) * u64::from(groups[1]) * block as u64;
    if shape.whole_blocks {
        // Every invocation has its unit: complete pairs only for the half copy.
        let whole = if shape.half { n / 2 } else { n };
        if first + covered > whole {
            return Err(bad(format!(
                "grid {groups:?} from first = {} covers {} {} past the group's {whole}: the straight-line entries take whole workgroups inside the group only",
                p.first,
                first + covered - whole,
                if shape.half { "pairs" } else { "elements" },
            )));
        }
    }
    let end = (first + covered).min(units);
    let range = ((first * per_unit).min(n) as usize, (end * per_unit).min(n) as usize);
    Ok(ShLossAdamPlan::Adam { params: p, half: shape.half, range })
}

fn short(kernel: &str, what: &str) -> Error {
    Error::InvalidLaunch { kernel: kernel.into(), reason: format!("{what}: the buffer is shorter than planned") }
}

impl ShLossAdamPlan {
    /// Run the planned dispatch on its bindings (slots in binding order).
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        match self {
            ShLossAdamPlan::Sh(p) => {
                let (n, in_stride, out_stride, offset) =
                    (p.n as usize, p.in_stride as usize, p.out_stride as usize, p.out_offset as usize);
                if n == 0 {
                    return Ok(());
                }
                let dirs = b.read::<f32>(0)?;
                let reach = (n - 1) * in_stride + 3;
                let dirs = dirs.get(..reach).ok_or_else(|| short(kernel, "directions"))?;
                let chunks = parallel::map_chunks(n, ROWS_PER_TASK, |rows| {
                    let reach = (rows.end - 1) * in_stride + 3;
                    sh::encode_batch(&dirs[rows.start * in_stride..reach], rows.len(), in_stride, p.degree)
                });
                let out = b.write::<f32>(1)?;
                for (s, row) in chunks.iter().flatten().enumerate() {
                    let at = s * out_stride + offset;
                    let dst = out.get_mut(at..at + row.len()).ok_or_else(|| short(kernel, "outputs"))?;
                    for (o, v) in dst.iter_mut().zip(row) {
                        *o = v.value as f32;
                    }
                }
            }
            ShLossAdamPlan::Loss { params: p, kind } => {
                let shape = Shape {
                    n_rows: p.n_rows as usize,
                    channels: p.channels as usize,
                    pred_stride: p.pred_stride as usize,
                };
                let (pred, target) = (b.read::<f32>(0)?, b.read::<f32>(1)?);
                let weight = if p.weighted != 0 { Some(b.read::<f32>(2)?) } else { None };
                let total = shape.n_rows * shape.channels;
                if total > 0
                    && (pred.len() < (shape.n_rows - 1) * shape.pred_stride + shape.channels
                        || target.len() < total
                        || weight.is_some_and(|w| w.len() < shape.n_rows))
                {
                    return Err(short(kernel, "pred, target or weight"));
                }
                let eval = if total > 0 {
                    Some(loss::evaluate(kind, shape, pred, target, weight))
                } else {
                    None
                };
                let grad = b.write::<f32>(3)?;
                if let Some(eval) = &eval {
                    let gs = p.grad_stride as usize;
                    if grad.len() < (shape.n_rows - 1) * gs + shape.channels {
                        return Err(short(kernel, "grad"));
                    }
                    for (e, &g) in eval.grad.iter().enumerate() {
                        let (r, c) = (e / shape.channels, e % shape.channels);
                        grad[r * gs + c] = g as f32;
                    }
                }
                let out = b.write::<f32>(4)?;
                let first = out.first_mut().ok_or_else(|| short(kernel, "loss"))?;
                // Added to, as the kernel's atomics do.
                *first = (f64::from(*first) + eval.map_or(0.0, |e| e.loss)) as f32;
            }
            ShLossAdamPlan::Adam { params: p, half, range: (lo, hi) } => {
                let n = p.n as usize;
                let param = b.write::<f32>(0)?;
                let grad = b.write::<f32>(1)?;
                let m = b.write::<f32>(2)?;
                let r = b.write::<f32>(3)?;
                // The elements the dispatch steps (all n but for update_quads,
                // which leaves the last n % 4 to `update`).
                if [param.len(), grad.len(), m.len(), r.len()].iter().any(|&l| l < hi) {
                    return Err(short(kernel, "params, grads or moments"));
                }
                // The elements the step changes (a sparse group skips exact
                // zeros; NaN is not zero), before the gradients are cleared.
                let changed: Vec<bool> = if half { grad[lo..hi].iter().map(|&g| p.sparse == 0 || g != 0.0).collect() } else { Vec::new() };
                // Element by element (no per-element record kept: groups
                // have millions of parameters), in chunks over the cores.
                const E: usize = ELEMENTS_PER_TASK;
                let (params, grads) = (param[lo..hi].par_chunks_mut(E), grad[lo..hi].par_chunks_mut(E));
                let (ms, rs) = (m[lo..hi].par_chunks_mut(E), r[lo..hi].par_chunks_mut(E));
                params.zip(grads).zip(ms).zip(rs).for_each(|(((param, grad), m), r)| {
                    for i in 0..param.len() {
                        let u = adam::step(&p, adam::Element { param: param[i], grad: grad[i], m: m[i], r: r[i] });
                        if u.skipped {
                            continue;
                        }
                        param[i] = u.param as f32;
                        m[i] = u.m as f32;
                        r[i] = u.r as f32;
                        if grad[i] != 0.0 || grad[i].is_nan() {
                            grad[i] = 0.0;
                        }
                    }
                });
                if half {
                    // The pairs of [lo, hi): lo is even (checked when planned).
                    let words = b.write::<u32>(4)?;
                    let words = words.get_mut(lo / 2..hi.div_ceil(2)).ok_or_else(|| short(kernel, "the binary16 copy"))?;
                    for (j, word) in words.iter_mut().enumerate() {
                        let (e, k) = (2 * j, lo + 2 * j);
                        if changed[e] || changed.get(e + 1).copied().unwrap_or(false) {
                            let hi_value = if k + 1 < n { param[k + 1] } else { 0.0 };
                            *word = yamata_reference::primitives::half_word(param[k], hi_value);
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
