//! Adam against the f64 oracle: one step of a dense (weight-decayed) and a
//! sparse group from random state; many steps recorded into one submission
//! (each compared from the device's own previous state, captured by copies
//! after every step); and the stress set: 10^4 steps of zero gradients
//! (parameters and moments bit-exactly unchanged), gradients from 1e-38 to
//! 3e38 (finite parameters and moments, steps as the oracle's); and the
//! step that keeps a binary16 copy of the parameters (`update_half`, the
//! f16 storage). Every case runs in the step's three shapes
//! ([`UpdateShape`]): guarded (rows `adam.step ...`), in whole blocks,
//! straight-line with a guarded rest (rows `adam.step_blocks ...`, the
//! group sizes leave a rest), and in quads with a guarded rest (rows
//! `adam.step_quads ...`; the buffers are whole quads, as the optimizer's
//! moments are, with group sizes not a multiple of 4). The half-copy case
//! has no quads kernel: its quads rows run the guarded one.

use rand::Rng;
use yamata::kernels::adam::{AdamParams, Update};
use yamata::kernels::EntryPoint;
use yamata::{Buffer, Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::adam::{Adam, AdamConfig, ParamGroup, UpdateShape};
use yamata_reference::adam::{self as oracle, Element};

use super::{CaseResult, Outcome};
use crate::compare::{to_f64, u32_to_f64, Comparison};
use crate::{inputs, tolerance};

/// One group's four buffers as host vectors.
#[derive(Clone, Debug)]
pub(crate) struct State {
    pub(crate) param: Vec<f32>,
    pub(crate) grad: Vec<f32>,
    pub(crate) m: Vec<f32>,
    pub(crate) r: Vec<f32>,
}

fn signed(rng: &mut impl Rng, v: f32) -> f32 {
    if rng.random_bool(0.5) { v } else { -v }
}

/// Random state: gradients over eight decades with a third exact zeros (a
/// few -0.0); moments over seven decades with |m| <= r, a tenth fresh (0).
pub(crate) fn random_state(rng: &mut impl Rng, n: usize) -> State {
    let mut s = State { param: Vec::new(), grad: Vec::new(), m: Vec::new(), r: Vec::new() };
    for _ in 0..n {
        s.param.push(rng.random_range(-1.0..1.0));
        let g = match rng.random_range(0..10) {
            0..=2 => 0.0,
            3 => -0.0,
            _ => {
                let g = inputs::log_uniform(rng, 1e-6, 1e2);
                signed(rng, g)
            }
        };
        s.grad.push(g);
        // As in a real run, |m| <= r (r = 0 only with m = 0: fresh moments).
        let scale = if rng.random_bool(0.1) { 0.0 } else { inputs::log_uniform(rng, 1e-6, 1e1) };
        let m = scale * rng.random_range(0.0..1.0f32);
        s.m.push(signed(rng, m));
        s.r.push(scale);
    }
    s
}

fn reference_params(p: yamata_nerf::model::adam::AdamParams) -> AdamParams {
    bytemuck::cast(p)
}

/// Compare one group's step: (param + moments, gradient buffer after).
pub(crate) fn compare_step(p: &AdamParams, before: &State, after: &State) -> (Comparison, Comparison) {
    let (b1, b2) = (f64::from(p.beta1), f64::from(p.beta2));
    let (mut got, mut want, mut bound) = (Vec::new(), Vec::new(), Vec::new());
    let (mut got_g, mut want_g) = (Vec::new(), Vec::new());
    for i in 0..p.n as usize {
        let u = oracle::step(p, Element { param: before.param[i], grad: before.grad[i], m: before.m[i], r: before.r[i] });
        let (e_p, e_m, e_r) = tolerance::adam_step(&u, b1, b2);
        got.extend([after.param[i], after.m[i], after.r[i]].map(f64::from));
        want.extend([u.param, u.m, u.r]);
        bound.extend([e_p, e_m, e_r]);
        got_g.push(f64::from(after.grad[i]));
        want_g.push(u.grad_after);
    }
    (Comparison::new(&got, &want, &bound), Comparison::uniform(&got_g, &want_g, tolerance::EXACT))
}

/// Device buffers of a group, owned here and shared with the optimizer.
pub(crate) struct Buffers {
    pub(crate) param: TypedBuffer<f32>,
    pub(crate) grad: TypedBuffer<f32>,
}

/// The group's values in buffers of whole 16-byte quads (the quads
/// shape's view binds whole buffers; the spare floats are never touched).
fn upload(device: &dyn Device, s: &State) -> Result<Buffers, yamata::Error> {
    let padded = |v: &[f32]| -> Result<TypedBuffer<f32>, yamata::Error> {
        let b = TypedBuffer::with_spare(device, v.len(), v.len().next_multiple_of(4) - v.len())?;
        b.write(device, v)?;
        Ok(b)
    };
    Ok(Buffers { param: padded(&s.param)?, grad: padded(&s.grad)? })
}

fn optimizer(device: &dyn Device, groups: Vec<ParamGroup>, shape: UpdateShape) -> Result<Adam, yamata::Error> {
    Adam::with_shape(device, AdamConfig::default(), groups, shape).map_err(|e| invalid(e.to_string()))
}

/// The three shapes, each case's rows once per shape.
const SHAPES: [UpdateShape; 3] = [UpdateShape::Guarded, UpdateShape::WholeBlocks, UpdateShape::Quads];

/// The rows' kernel name of case `case` (`adam.step`) in `shape`.
fn kernel_name(case: &str, shape: UpdateShape) -> String {
    match shape {
        UpdateShape::Guarded => case.to_string(),
        UpdateShape::WholeBlocks => format!("{case}_blocks"),
        UpdateShape::Quads => format!("{case}_quads"),
    }
}

/// A case run once per shape, rows concatenated.
fn per_shape(device: &dyn Device, case: fn(&dyn Device, UpdateShape) -> CaseResult) -> CaseResult {
    let mut rows = Vec::new();
    for shape in SHAPES {
        rows.extend(case(device, shape)?);
    }
    Ok(rows)
}

/// A failure of the case itself, reported as one of the kernel's launches.
fn invalid(reason: String) -> yamata::Error {
    yamata::Error::InvalidLaunch { kernel: format!("{}::{}", Update::FAMILY.family, Update::NAME), reason }
}

pub(crate) fn read_state(device: &dyn Device, adam: &Adam, index: usize, b: &Buffers) -> Result<State, yamata::Error> {
    let (m, r) = moments(adam, index)?;
    Ok(State { param: b.param.read(device)?, grad: b.grad.read(device)?, m: m.read(device)?, r: r.read(device)? })
}

fn moments(adam: &Adam, index: usize) -> Result<(&TypedBuffer<f32>, &TypedBuffer<f32>), yamata::Error> {
    adam.moments(index).ok_or_else(|| invalid(format!("no group {index}")))
}

pub(crate) fn set_moments(device: &dyn Device, adam: &Adam, index: usize, s: &State) -> Result<(), yamata::Error> {
    let (m, r) = moments(adam, index)?;
    m.write(device, &s.m)?;
    r.write(device, &s.r)
}

pub(crate) fn params_at(adam: &Adam, index: usize, t: u64, lr: f32) -> Result<AdamParams, yamata::Error> {
    adam.params_for(index, t, lr)
        .map(reference_params)
        .ok_or_else(|| invalid(format!("no group {index}")))
}

/// The two groups every case uses: MLP weights (dense, weight decay) and a
/// hash table (sparse, none).
pub(crate) fn two_groups(device: &dyn Device, states: &[State; 2], shape: UpdateShape) -> Result<(Adam, [Buffers; 2]), yamata::Error> {
    two_groups_with(device, states, [None, None], shape)
}

/// The same, a group with `Some(copy)` keeping that binary16 copy of its
/// parameters (`update_half`).
pub(crate) fn two_groups_with(
    device: &dyn Device,
    states: &[State; 2],
    copies: [Option<&TypedBuffer<u32>>; 2],
    shape: UpdateShape,
) -> Result<(Adam, [Buffers; 2]), yamata::Error> {
    let bufs = [upload(device, &states[0])?, upload(device, &states[1])?];
    let len = |i: usize| states[i].param.len() as u32;
    let copy = |i: usize| copies[i].map(|c| c.buffer().clone());
    let groups = vec![
        ParamGroup::mlp("mlp", bufs[0].param.buffer().clone(), bufs[0].grad.buffer().clone(), len(0)).with_half_copy(copy(0)),
        ParamGroup::hash_table("hash", bufs[1].param.buffer().clone(), bufs[1].grad.buffer().clone(), len(1)).with_half_copy(copy(1)),
    ];
    let adam = optimizer(device, groups, shape)?;
    for (i, s) in states.iter().enumerate() {
        set_moments(device, &adam, i, s)?;
    }
    Ok((adam, bufs))
}

const GROUPS: [&str; 2] = ["dense+decay", "sparse"];

pub fn step(device: &dyn Device) -> CaseResult {
    per_shape(device, step_as)
}

fn step_as(device: &dyn Device, shape: UpdateShape) -> CaseResult {
    let k = kernel_name("adam.step", shape);
    let mut rng = inputs::rng("adam.step");
    let states = [random_state(&mut rng, 4099), random_state(&mut rng, 5003)];
    let (adam, bufs) = two_groups(device, &states, shape)?;
    adam.set_step(2);
    let mut rec = Recording::new();
    let t = adam.record_step(&mut rec, device);
    rec.submit(device, SubmitOptions::default())?;
    let mut rows = Vec::new();
    let mut cleared = Comparison::default();
    for (i, name) in GROUPS.iter().enumerate() {
        let after = read_state(device, &adam, i, &bufs[i])?;
        let p = params_at(&adam, i, t, adam.learning_rate())?;
        let (values, grads) = compare_step(&p, &states[i], &after);
        rows.push(
            Outcome::new(format!("{k} {name}: params, m, sqrt(v)"), values)
                .with_note(format!("{} elements, t = {t}, a third zero gradients", p.n)),
        );
        cleared = cleared.merge(grads);
    }
    rows.push(Outcome::new(format!("{k} gradients cleared"), cleared).with_note("exact"));
    Ok(rows)
}

/// `update_half` (a group with a `half_copy`, the f16 hash table's): the
/// same step as `update` within the same bounds, and the copy's every word
/// the halves of the updated parameters (within one f16 ulp,
/// `tolerance::half_storage`); the words of pairs the sparse group skips
/// entirely keep their bits.
pub fn step_half(device: &dyn Device) -> CaseResult {
    per_shape(device, step_half_as)
}

fn step_half_as(device: &dyn Device, shape: UpdateShape) -> CaseResult {
    let k = kernel_name("adam.step_half", shape);
    let mut rng = inputs::rng("adam.step_half");
    let states = [random_state(&mut rng, 4099), random_state(&mut rng, 5003)];
    let initial: Vec<Vec<u32>> = states.iter().map(|s| yamata_reference::primitives::pack_half(&s.param)).collect();
    let copies = [TypedBuffer::from_slice(device, &initial[0])?, TypedBuffer::from_slice(device, &initial[1])?];
    let (adam, bufs) = two_groups_with(device, &states, [Some(&copies[0]), Some(&copies[1])], shape)?;
    adam.set_step(2);
    let mut rec = Recording::new();
    let t = adam.record_step(&mut rec, device);
    rec.submit(device, SubmitOptions::default())?;
    let mut rows = Vec::new();
    let (mut cleared, mut copy, mut kept) = (Comparison::default(), Comparison::default(), Comparison::default());
    let mut skipped_pairs = 0;
    for (i, name) in GROUPS.iter().enumerate() {
        let after = read_state(device, &adam, i, &bufs[i])?;
        let p = params_at(&adam, i, t, adam.learning_rate())?;
        let (values, grads) = compare_step(&p, &states[i], &after);
        rows.push(
            Outcome::new(format!("{k} {name}: params, m, sqrt(v)"), values)
                .with_note(format!("{} elements, t = {t}, a third zero gradients", p.n)),
        );
        cleared = cleared.merge(grads);
        let words = copies[i].read(device)?;
        let halves = yamata_reference::primitives::unpack_half(&words, after.param.len());
        let bound: Vec<f64> = after.param.iter().map(|&v| tolerance::half_storage(v)).collect();
        copy = copy.merge(Comparison::new(&to_f64(&halves), &to_f64(&after.param), &bound));
        // A pair the sparse group skips whole: its word is not rewritten.
        let skipped: Vec<usize> = (0..words.len())
            .filter(|&k| p.sparse != 0 && states[i].grad[2 * k] == 0.0 && states[i].grad.get(2 * k + 1).is_none_or(|&g| g == 0.0))
            .collect();
        skipped_pairs += skipped.len();
        let got: Vec<f64> = skipped.iter().map(|&k| f64::from(words[k])).collect();
        let want: Vec<f64> = skipped.iter().map(|&k| f64::from(initial[i][k])).collect();
        kept = kept.merge(Comparison::uniform(&got, &want, tolerance::EXACT));
    }
    rows.push(Outcome::new(format!("{k} gradients cleared"), cleared).with_note("exact"));
    rows.push(Outcome::new(format!("{k} binary16 copy"), copy).with_note("every word = the halves of the updated parameters"));
    rows.push(Outcome::new(format!("{k} skipped pairs kept"), kept).with_note(format!("{skipped_pairs} pairs; bit-exact")));
    Ok(rows)
}

/// Per step: both groups' state after it, and the parameter blocks it used.
type History = (Vec<[State; 2]>, Vec<[AdamParams; 2]>);

/// Record `steps` steps into one submission: before step k the gradients
/// are copied in from `grads[k]` and the learning rate set to `lrs[k]`;
/// after it params and moments are copied out. Returns, per step and group,
/// the state after it (with the gradient buffer as the next copy overwrote
/// it unknown, except after the last step).
fn run_history(
    device: &dyn Device,
    adam: &Adam,
    bufs: &[Buffers; 2],
    grads: &[[TypedBuffer<f32>; 2]],
    lrs: &[f32],
) -> Result<History, yamata::Error> {
    let steps = grads.len();
    let len = |i: usize| bufs[i].param.len();
    let mut history: Vec<[[TypedBuffer<f32>; 3]; 2]> = Vec::with_capacity(steps);
    for _ in 0..steps {
        let mut per_group = Vec::new();
        for i in 0..2 {
            per_group.push([TypedBuffer::new(device, len(i))?, TypedBuffer::new(device, len(i))?, TypedBuffer::new(device, len(i))?]);
        }
        let [a, b]: [[TypedBuffer<f32>; 3]; 2] = per_group.try_into().map_err(|_| invalid("history buffers".into()))?;
        history.push([a, b]);
    }
    let moment_bufs: Vec<(&TypedBuffer<f32>, &TypedBuffer<f32>)> = (0..2).map(|i| moments(adam, i)).collect::<Result<_, _>>()?;
    let mut params = Vec::with_capacity(steps);
    let mut rec = Recording::new();
    for k in 0..steps {
        for i in 0..2 {
            // The elements (the buffers may hold spare floats past them).
            rec.copy(grads[k][i].buffer(), bufs[i].grad.buffer(), 4 * len(i) as u64);
        }
        adam.set_learning_rate(lrs[k]).map_err(|e| invalid(e.to_string()))?;
        let t = adam.record_step(&mut rec, device);
        params.push([params_at(adam, 0, t, lrs[k])?, params_at(adam, 1, t, lrs[k])?]);
        for i in 0..2 {
            let sources: [&Buffer; 3] = [bufs[i].param.buffer(), moment_bufs[i].0.buffer(), moment_bufs[i].1.buffer()];
            for (src, dst) in sources.iter().zip(&history[k][i]) {
                rec.copy(src, dst.buffer(), 4 * len(i) as u64);
            }
        }
    }
    rec.submit(device, SubmitOptions::default())?;
    let mut out = Vec::with_capacity(steps);
    for (k, h) in history.iter().enumerate() {
        let mut states = Vec::new();
        for i in 0..2 {
            let grad = if k + 1 == steps { bufs[i].grad.read(device)? } else { Vec::new() };
            states.push(State { param: h[i][0].read(device)?, grad, m: h[i][1].read(device)?, r: h[i][2].read(device)? });
        }
        out.push([states[0].clone(), states[1].clone()]);
    }
    Ok((out, params))
}

/// Compare every step of a history against the oracle applied to the
/// device's own previous state. Returns per group (values, finite) and the
/// final gradient check.
fn compare_history(
    initial: &[State; 2],
    grads: &[[Vec<f32>; 2]],
    history: &[[State; 2]],
    params: &[[AdamParams; 2]],
) -> ([Comparison; 2], [Comparison; 2], Comparison) {
    let mut values = [Comparison::default(), Comparison::default()];
    let mut finite = [Comparison::default(), Comparison::default()];
    let mut cleared = Comparison::default();
    for (k, after) in history.iter().enumerate() {
        for i in 0..2 {
            let prev = if k == 0 { &initial[i] } else { &history[k - 1][i] };
            let before = State { grad: grads[k][i].clone(), ..prev.clone() };
            let mut after_i = after[i].clone();
            let last = k + 1 == history.len();
            if !last {
                // The gradient buffer is overwritten before it is seen; the
                // final one is checked.
                after_i.grad = before.grad.clone();
            }
            let (v, g) = compare_step(&params[k][i], &before, &after_i);
            values[i] = std::mem::take(&mut values[i]).merge(v);
            if last {
                cleared = cleared.merge(g);
            }
            let mut f = Comparison { elements: 3 * after_i.param.len(), ..Default::default() };
            for (j, v) in after_i.param.iter().chain(&after_i.m).chain(&after_i.r).enumerate() {
                if !v.is_finite() {
                    f.failures += 1;
                    f.first_failure.get_or_insert(format!("step {} value {j}: {v}", k + 1));
                }
            }
            finite[i] = std::mem::take(&mut finite[i]).merge(f);
        }
    }
    (values, finite, cleared)
}

pub fn multi_step(device: &dyn Device) -> CaseResult {
    per_shape(device, multi_step_as)
}

fn multi_step_as(device: &dyn Device, shape: UpdateShape) -> CaseResult {
    const STEPS: usize = 8;
    let k = kernel_name("adam.multi_step", shape);
    let mut rng = inputs::rng("adam.multi_step");
    let states = [random_state(&mut rng, 1031), random_state(&mut rng, 2053)];
    let (adam, bufs) = two_groups(device, &states, shape)?;
    let grads: Vec<[Vec<f32>; 2]> =
        (0..STEPS).map(|_| [random_state(&mut rng, 1031).grad, random_state(&mut rng, 2053).grad]).collect();
    let grad_bufs: Vec<[TypedBuffer<f32>; 2]> = grads
        .iter()
        .map(|g| Ok([TypedBuffer::from_slice(device, &g[0])?, TypedBuffer::from_slice(device, &g[1])?]))
        .collect::<Result<_, yamata::Error>>()?;
    // A decaying schedule, set per step through the optimizer's hook.
    let lrs: Vec<f32> = (0..STEPS).map(|k| 1e-2 * 0.8f32.powi(k as i32)).collect();
    let (history, params) = run_history(device, &adam, &bufs, &grad_bufs, &lrs)?;
    let (values, _, cleared) = compare_history(&states, &grads, &history, &params);
    let [dense, sparse] = values;
    Ok(vec![
        Outcome::new(format!("{k} {}", GROUPS[0]), dense)
            .with_note(format!("{STEPS} steps in one submission, lr decayed per step")),
        Outcome::new(format!("{k} {}", GROUPS[1]), sparse).with_note("each step vs the oracle from the device's state"),
        Outcome::new(format!("{k} gradients cleared"), cleared).with_note("exact"),
    ])
}

/// Bits of a state's params and moments, for exact comparison.
fn bits(s: &State) -> Vec<f64> {
    let b: Vec<u32> = s.param.iter().chain(&s.m).chain(&s.r).chain(&s.grad).map(|v| v.to_bits()).collect();
    u32_to_f64(&b)
}

pub fn stress(device: &dyn Device) -> CaseResult {
    per_shape(device, stress_as)
}

fn stress_as(device: &dyn Device, shape: UpdateShape) -> CaseResult {
    const N: usize = 1000;
    let k = kernel_name("adam.stress", shape);
    const SUBMISSIONS: usize = 10;
    const STEPS_PER_SUBMISSION: usize = 1000;
    let mut rng = inputs::rng("adam.stress");
    let mut rows = Vec::new();

    // 10^4 steps of zero gradients. Dense group from fresh moments without
    // weight decay: m = r = 0 and p - lr_t 0 / (0 + eps) = p, exactly.
    // Sparse group with weight decay on and non-zero moments: every element
    // skipped, nothing written.
    let fresh = State { param: random_state(&mut rng, N).param, grad: vec![0.0; N], m: vec![0.0; N], r: vec![0.0; N] };
    let mut busy = random_state(&mut rng, N);
    busy.grad = (0..N).map(|i| if i % 7 == 0 { -0.0 } else { 0.0 }).collect();
    let bufs = [upload(device, &fresh)?, upload(device, &busy)?];
    let groups = vec![
        ParamGroup { l2_reg: false, ..ParamGroup::mlp("dense", bufs[0].param.buffer().clone(), bufs[0].grad.buffer().clone(), N as u32) },
        ParamGroup { l2_reg: true, ..ParamGroup::hash_table("sparse", bufs[1].param.buffer().clone(), bufs[1].grad.buffer().clone(), N as u32) },
    ];
    let adam = optimizer(device, groups, shape)?;
    set_moments(device, &adam, 1, &busy)?;
    for _ in 0..SUBMISSIONS {
        let mut rec = Recording::new();
        for _ in 0..STEPS_PER_SUBMISSION {
            adam.record_step(&mut rec, device);
        }
        rec.submit(device, SubmitOptions::default())?;
    }
    for (i, (name, before)) in [("dense, fresh moments", &fresh), ("sparse, weight decay on", &busy)].into_iter().enumerate() {
        let after = read_state(device, &adam, i, &bufs[i])?;
        rows.push(
            Outcome::new(format!("{k} zero gradients x 10^4: {name}"), Comparison::uniform(&bits(&after), &bits(before), tolerance::EXACT))
                .with_note(format!("{} steps in {SUBMISSIONS} submissions; bit-exact", adam.step())),
        );
    }

    // Gradients from 1e-38 to 3e38, constant over 16 steps recorded into one
    // submission, each step compared from the device's own state; every
    // parameter and moment must stay finite.
    const STEPS: usize = 16;
    let scales = [1e-30f32, -1e-30, 1e30, -1e30, 3e38, -3e38, 1e-38, 1.0, 0.0];
    let extreme = |rng: &mut rand_pcg::Pcg64, n: usize| {
        let mut s = random_state(rng, n);
        s.grad = (0..n).map(|i| scales[i % scales.len()]).collect();
        s.m = vec![0.0; n];
        s.r = vec![0.0; n];
        s
    };
    let states = [extreme(&mut rng, 999), extreme(&mut rng, 1001)];
    let (adam, bufs) = two_groups(device, &states, shape)?;
    let grads: Vec<[Vec<f32>; 2]> = (0..STEPS).map(|_| [states[0].grad.clone(), states[1].grad.clone()]).collect();
    let grad_bufs: Vec<[TypedBuffer<f32>; 2]> = grads
        .iter()
        .map(|g| Ok([TypedBuffer::from_slice(device, &g[0])?, TypedBuffer::from_slice(device, &g[1])?]))
        .collect::<Result<_, yamata::Error>>()?;
    let (history, params) = run_history(device, &adam, &bufs, &grad_bufs, &[1e-2; STEPS])?;
    let (values, finite, cleared) = compare_history(&states, &grads, &history, &params);
    for i in 0..2 {
        rows.push(
            Outcome::new(format!("{k} |g| 1e-38..3e38 {}", GROUPS[i]), values[i].clone())
                .with_note(format!("{STEPS} steps, each vs the oracle")),
        );
        rows.push(Outcome::new(format!("{k} |g| 1e-38..3e38 {} finite", GROUPS[i]), finite[i].clone()).with_note("no NaN/Inf"));
    }
    rows.push(Outcome::new(format!("{k} gradients cleared"), cleared).with_note("exact"));
    Ok(rows)
}
