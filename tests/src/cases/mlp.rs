//! The fully fused MLP (`kernels/mlp.wgsl`, host side
//! `yamata_nerf::model::mlp`): forward (inference and training record) and
//! backward of the tiled and the naive kernels against the f64 oracle, with
//! the bounds of `tolerance.rs` (section "MLP"); the device's gradient
//! against central differences; stress inputs.

use rand::Rng;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::mlp::{
    backward_shared_bytes, xavier_uniform, Activation, Mlp, MlpVariant, TileShape, MlpConfig, MlpKind, OutputActivation as HostActivation,
    StoragePrecision, WeightGradReduction, TILE_ROWS,
};
use yamata_nerf::model::adam::{Adam, AdamConfig, ParamGroup};
use yamata_nerf::model::ModelError;
use yamata_reference::mlp::{self as oracle, finite_difference, MlpShape, OutputActivation};

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::{inputs, tolerance};

/// Every width, every output activation, inputs and outputs narrower and
/// wider than the hidden layers (the first: I and O > W, so layers wrap over
/// the workgroup's invocations), one and several hidden layers. Few shapes on
/// purpose: each is a kernel build, and a cold PoCL build costs ~0.5 s per
/// entry point.
const SHAPES: [MlpShape; 4] = [
    MlpShape { input: 20, width: 16, hidden_layers: 3, output: 24, activation: OutputActivation::None },
    MlpShape { input: 3, width: 32, hidden_layers: 1, output: 3, activation: OutputActivation::Sigmoid },
    MlpShape { input: 32, width: 64, hidden_layers: 2, output: 16, activation: OutputActivation::Exp },
    MlpShape { input: 32, width: 128, hidden_layers: 2, output: 3, activation: OutputActivation::Sigmoid },
];

/// W = 16 with the exp output: the central-difference check and the
/// exp-logit stress.
const EXP16: MlpShape =
    MlpShape { input: 16, width: 16, hidden_layers: 1, output: 16, activation: OutputActivation::Exp };

/// The smallest shape whose wide backward forms its workgroup gradients
/// in 16-weight blocks (W >= 64, widths multiples of 16): one input block,
/// an output layer narrower than a block. Its 40 KB of workgroup memory
/// is more than lavapipe's 32 KiB, as any such shape's: these rows run on
/// PoCL and the cpu device, and lavapipe never gets this reduction for
/// them.
const BLOCKS16: MlpShape =
    MlpShape { input: 16, width: 64, hidden_layers: 1, output: 3, activation: OutputActivation::Sigmoid };

/// The naive kernel runs the narrowest and the widest shape (it holds a
/// layer in private memory, up to 128).
const NAIVE_SHAPES: [usize; 2] = [0, 3];

/// Not a multiple of the 16-row tile: two full tiles and a partial one.
const BATCH: usize = 45;

fn label(shape: &MlpShape) -> String {
    format!(
        "I={} W={} H={} O={} {}",
        shape.input,
        shape.width,
        shape.hidden_layers,
        shape.output,
        shape.activation.name()
    )
}

pub fn config(shape: &MlpShape, otype: MlpKind) -> MlpConfig {
    MlpConfig {
        otype,
        n_input_dims: shape.input as u32,
        n_output_dims: shape.output as u32,
        n_neurons: shape.width as u32,
        n_hidden_layers: shape.hidden_layers as u32,
        activation: Activation::ReLU,
        output_activation: match shape.activation {
            OutputActivation::None => HostActivation::None,
            OutputActivation::Sigmoid => HostActivation::Sigmoid,
            OutputActivation::Exp => HostActivation::Exponential,
        },
        weight_precision: StoragePrecision::F32,
    }
}

pub(crate) fn device_error(e: ModelError) -> yamata::Error {
    match e {
        ModelError::Device(e) => e,
        other => yamata::Error::InvalidLaunch { kernel: "mlp".into(), reason: other.to_string() },
    }
}

/// One batch: weights, inputs and output gradients.
pub(crate) struct Problem {
    pub(crate) shape: MlpShape,
    pub(crate) weights: Vec<f32>,
    pub(crate) x: Vec<f32>,
    pub(crate) dy: Vec<f32>,
    pub(crate) n: usize,
}

impl Problem {
    /// Xavier weights, inputs uniform in +-`x_scale`, dL/dy uniform in +-1.
    pub(crate) fn random(case: &str, shape: MlpShape, n: usize, x_scale: f32) -> Self {
        let mut rng = inputs::rng(&format!("{case} {}", label(&shape)));
        let weights = xavier_uniform(&config(&shape, MlpKind::FullyFusedMLP), rng.random());
        let x = inputs::uniform_f32(&mut rng, n * shape.input, -x_scale, x_scale);
        let dy = inputs::uniform_f32(&mut rng, n * shape.output, -1.0, 1.0);
        Self { shape, weights, x, dy, n }
    }
}

/// How a run is launched.
#[derive(Clone, Copy)]
struct Variant {
    otype: MlpKind,
    /// Set explicitly: the device's default differs per driver.
    tile_shape: TileShape,
    /// The forward's shape where it differs from `tile_shape` (a wide
    /// forward's record into the lanes backward).
    forward_shape: Option<TileShape>,
    reduction: WeightGradReduction,
    max_groups: Option<u32>,
    want_d_input: bool,
    /// How the kernels read the weights.
    weights: StoragePrecision,
}

impl Variant {
    const TILED: Variant =
        Variant {
            otype: MlpKind::FullyFusedMLP,
            tile_shape: TileShape::Lanes,
            forward_shape: None,
            reduction: WeightGradReduction::Atomic,
            max_groups: None,
            want_d_input: true,
            weights: StoragePrecision::F32,
        };
    const NAIVE: Variant = Variant { otype: MlpKind::NaiveMLP, ..Variant::TILED };
    /// The wide forward before the lanes backward.
    const WIDE: Variant = Variant { forward_shape: Some(TileShape::Wide), ..Variant::TILED };

    fn name(&self) -> String {
        let mut s = match self.otype {
            MlpKind::FullyFusedMLP => "tiled".to_string(),
            MlpKind::NaiveMLP => "naive".to_string(),
        };
        match self.tile_shape {
            TileShape::Blocked => s += ", blocked",
            TileShape::Wide => s += ", wide",
            TileShape::Lanes => {}
        }
        if self.forward_shape == Some(TileShape::Wide) {
            s += ", wide forward";
        }
        match self.reduction {
            WeightGradReduction::Slices(k) => s += &format!(", {k} slices"),
            WeightGradReduction::Workgroup(k) => s += &format!(", dW in workgroup memory, {k} groups"),
            WeightGradReduction::Split(k) => s += &format!(", split dW pass, {k} slices"),
            WeightGradReduction::Atomic => {}
        }
        if let Some(g) = self.max_groups {
            s += &format!(", {g} groups");
        }
        if !self.want_d_input {
            s += ", no dL/dx";
        }
        if !self.weights.is_f32() {
            s += ", f16 weights";
        }
        s
    }

    /// Gradient slices the backward adds into (for the summation depth).
    fn slices(&self, n: usize) -> usize {
        match self.reduction {
            WeightGradReduction::Atomic => 1,
            WeightGradReduction::Slices(k) | WeightGradReduction::Workgroup(k) | WeightGradReduction::Split(k) => {
                (k as usize).min(n.div_ceil(TILE_ROWS as usize)).max(1)
            }
        }
    }
}

/// What the device produced: inference output, training output, record,
/// weight gradients and dL/dx (empty when not asked for).
pub(crate) struct Run {
    pub(crate) y_inference: Vec<f32>,
    pub(crate) y_train: Vec<f32>,
    pub(crate) record: Vec<f32>,
    pub(crate) grads: Vec<f32>,
    pub(crate) d_input: Vec<f32>,
    /// The kernels read the weights' f16 copy (the bounds add its rounding).
    pub(crate) half_weights: bool,
}

fn run_device(device: &dyn Device, p: &Problem, v: Variant) -> Result<Run, yamata::Error> {
    let n = p.n as u32;
    let variant = MlpVariant { forward: v.forward_shape.unwrap_or(v.tile_shape), backward: v.tile_shape, reduction: v.reduction };
    let config = MlpConfig { weight_precision: v.weights, ..config(&p.shape, v.otype) };
    let mut mlp = Mlp::with_variant(device, &config, n, variant).map_err(device_error)?;
    mlp.set_params(device, &p.weights).map_err(device_error)?;
    mlp.set_max_workgroups(v.max_groups);
    let x = TypedBuffer::from_slice(device, &p.x)?;
    let dy = TypedBuffer::from_slice(device, &p.dy)?;
    // Poisoned, so anything the kernels forget to write shows up.
    let y_inf = TypedBuffer::from_slice(device, &vec![f32::NAN; p.n * p.shape.output])?;
    let y_train = TypedBuffer::from_slice(device, &vec![f32::NAN; p.n * p.shape.output])?;
    let d_x = TypedBuffer::from_slice(device, &vec![f32::NAN; p.n * p.shape.input])?;
    let mut rec = Recording::new();
    mlp.record_zero_grads(&mut rec);
    mlp.record_inference(&mut rec, device, x.buffer(), n, y_inf.buffer()).map_err(device_error)?;
    mlp.record_forward(&mut rec, device, x.buffer(), n, y_train.buffer()).map_err(device_error)?;
    let d_x_arg = if v.want_d_input { Some(d_x.buffer()) } else { None };
    mlp.record_backward(&mut rec, device, x.buffer(), n, dy.buffer(), d_x_arg).map_err(device_error)?;
    rec.submit(device, SubmitOptions::default())?;
    let record = mlp.read_record(device, p.n).map_err(device_error)?;
    Ok(Run {
        y_inference: y_inf.read(device)?,
        y_train: y_train.read(device)?,
        record,
        grads: mlp.grads(device).map_err(device_error)?,
        d_input: if v.want_d_input { d_x.read(device)? } else { Vec::new() },
        half_weights: !v.weights.is_f32(),
    })
}

fn abs(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.abs()).collect()
}

/// ln of f32's largest finite value (88.72): exp overflows to +inf above it.
fn ln_f32_max() -> f64 {
    f64::from(f32::MAX).ln()
}

/// Growing (got, want, bound) lists.
#[derive(Default)]
struct Rows {
    got: Vec<f64>,
    want: Vec<f64>,
    bound: Vec<f64>,
}

impl Rows {
    fn push(&mut self, got: f32, want: f64, bound: f64) {
        self.got.push(f64::from(got));
        self.want.push(want);
        self.bound.push(bound);
    }
    fn comparison(&self) -> Comparison {
        Comparison::new(&self.got, &self.want, &self.bound)
    }
}

/// The forward against the f64 oracle: (outputs of both passes, training
/// record), and how many outputs sat on exp's overflow threshold within
/// their error bound (either inf or the finite value is right there). An
/// empty `y_train` or `record` is not compared (a pass that did not run).
pub(crate) fn compare_forward(p: &Problem, run: &Run) -> (Comparison, Comparison, usize) {
    let shape = &p.shape;
    let w = oracle::to_f64(&p.weights);
    let abs_w = abs(&w);
    let act = shape.activation.id();
    let (mut ys, mut recs) = (Rows::default(), Rows::default());
    let mut at_threshold = 0;
    for s in 0..p.n {
        let xs = oracle::to_f64(&p.x[s * shape.input..(s + 1) * shape.input]);
        let f = oracle::forward_sample(shape, &w, &xs);
        let mut abs_a = abs(&xs);
        let mut e = vec![0.0; shape.input];
        let rec = run.record.get(s * shape.record()..(s + 1) * shape.record());
        for l in 0..shape.n_layers() {
            let (n_out, n_in) = (shape.layer_out(l), shape.layer_in(l));
            let e_z = tolerance::mlp_layer(shape.layer(&abs_w, l), run.half_weights, n_out, n_in, &abs_a, &e);
            if l < shape.hidden_layers {
                if let Some(r) = rec {
                    for j in 0..n_out {
                        recs.push(r[l * shape.width + j], f.hidden[l][j], e_z[j]);
                    }
                }
                abs_a = abs(&f.hidden[l]);
                e = e_z;
            } else {
                let z = f.z();
                for j in 0..n_out {
                    if let Some(r) = rec {
                        recs.push(r[shape.hidden_layers * shape.width + j], z[j], e_z[j]);
                    }
                    let bound = tolerance::mlp_output(act, z[j], e_z[j]);
                    for y in [&run.y_inference, &run.y_train].into_iter().filter(|y| !y.is_empty()) {
                        let got = y[s * shape.output + j];
                        let mut want = f.y[j];
                        if shape.activation == OutputActivation::Exp {
                            if (z[j] - ln_f32_max()).abs() <= e_z[j] {
                                at_threshold += 1;
                                if got.is_infinite() {
                                    want = f64::INFINITY;
                                }
                            } else if z[j] > ln_f32_max() {
                                want = f64::INFINITY; // the f32 result of exp(z)
                            }
                        }
                        ys.push(got, want, bound);
                    }
                }
            }
        }
    }
    (ys.comparison(), recs.comparison(), at_threshold)
}

/// The backward's comparisons with the oracle, and their per-element bounds.
pub(crate) struct BackwardCheck {
    pub(crate) dw: Comparison,
    pub(crate) dx: Comparison,
    dw_bounds: Vec<f64>,
    /// Empty when dL/dx was not asked for.
    dx_bounds: Vec<f64>,
}

/// The backward against the oracle evaluated on the device's record.
#[allow(clippy::needless_range_loop)] // sample, layer and neuron index several arrays at once
pub(crate) fn compare_backward(p: &Problem, run: &Run, slices: usize) -> BackwardCheck {
    let shape = &p.shape;
    let w = oracle::to_f64(&p.weights);
    let abs_w = abs(&w);
    let act = shape.activation.id();
    let b = oracle::backward(shape, &p.weights, &p.x, &run.record, &p.dy, p.n);
    // Per sample and layer: |d| and its error bound.
    let mut errs: Vec<Vec<Vec<f64>>> = Vec::with_capacity(p.n);
    let mut dx = Rows::default();
    for s in 0..p.n {
        let (hidden, z) = oracle::split_record(shape, &oracle::to_f64(&run.record[s * shape.record()..(s + 1) * shape.record()]));
        let sb = &b.samples[s];
        let mut e = vec![Vec::new(); shape.n_layers()];
        let h = shape.hidden_layers;
        e[h] = (0..shape.output)
            .map(|j| tolerance::mlp_output_gradient(act, z[j], sb.deltas[h][j], f64::from(p.dy[s * shape.output + j])))
            .collect();
        for l in (0..shape.n_layers()).rev() {
            let pe = tolerance::mlp_layer_transposed(
                shape.layer(&abs_w, l),
                run.half_weights,
                shape.layer_out(l),
                shape.layer_in(l),
                &abs(&sb.deltas[l]),
                &e[l],
            );
            if l > 0 {
                // The mask [a > 0] is exact (the same record on both sides).
                e[l - 1] = pe.iter().zip(&hidden[l - 1]).map(|(&v, &a)| if a > 0.0 { v } else { 0.0 }).collect();
            } else if !run.d_input.is_empty() {
                for k in 0..shape.input {
                    dx.push(run.d_input[s * shape.input + k], sb.d_input[k], pe[k]);
                }
            }
        }
        errs.push(e);
    }
    let depth = tolerance::mlp_weight_grad_depth(p.n, TILE_ROWS as usize, slices);
    let mut dw = Rows::default();
    let mut bounds = Vec::with_capacity(shape.n_params());
    for l in 0..shape.n_layers() {
        let (n_out, n_in, off) = (shape.layer_out(l), shape.layer_in(l), shape.layer_offset(l));
        for j in 0..n_out {
            for k in 0..n_in {
                let terms = (0..p.n).map(|s| {
                    let a = if l == 0 {
                        f64::from(p.x[s * shape.input + k])
                    } else {
                        f64::from(run.record[s * shape.record() + (l - 1) * shape.width + k])
                    };
                    (b.samples[s].deltas[l][j].abs(), errs[s][l][j], a.abs())
                });
                let bound = tolerance::mlp_weight_grad(terms, depth);
                let i = off + j * n_in + k;
                dw.push(run.grads[i], b.d_weights[i], bound);
                bounds.push(bound);
            }
        }
    }
    BackwardCheck { dw: dw.comparison(), dx: dx.comparison(), dw_bounds: bounds, dx_bounds: dx.bound }
}

/// Every value finite.
fn all_finite(what: &str, values: &[f32]) -> Comparison {
    let mut c = Comparison { elements: values.len(), ..Default::default() };
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        c.failures = values.iter().filter(|v| !v.is_finite()).count();
        c.first_failure = Some(format!("{what}[{i}] = {v}"));
    }
    c
}

pub fn forward(device: &dyn Device) -> CaseResult {
    let mut out = Vec::new();
    let mut runs: Vec<(MlpShape, usize, Variant)> = Vec::new();
    for shape in SHAPES {
        runs.push((shape, BATCH, Variant::TILED));
    }
    for i in NAIVE_SHAPES {
        runs.push((SHAPES[i], BATCH, Variant::NAIVE));
    }
    // The grid-stride loop over tiles: 13 tiles on 2 workgroups.
    runs.push((SHAPES[2], 200, Variant { max_groups: Some(2), ..Variant::TILED }));
    // The blocked shape (SIMD CPU drivers) on every shape, and its grid loop.
    let blocked = Variant { tile_shape: TileShape::Blocked, ..Variant::TILED };
    for shape in SHAPES {
        runs.push((shape, BATCH, blocked));
    }
    runs.push((SHAPES[2], 200, Variant { max_groups: Some(2), ..blocked }));
    // The wide forward (PoCL's), the same.
    for shape in SHAPES {
        runs.push((shape, BATCH, Variant::WIDE));
    }
    runs.push((SHAPES[2], 200, Variant { max_groups: Some(2), ..Variant::WIDE }));
    for (shape, n, v) in runs {
        let p = Problem::random("mlp.forward", shape, n, 1.0);
        let run = run_device(device, &p, v)?;
        let (y, rec, at) = compare_forward(&p, &run);
        let note = format!("n={n}; inference and training outputs{}", if at > 0 { format!("; {at} at exp overflow") } else { String::new() });
        out.push(Outcome::new(format!("mlp.forward {} {}", label(&shape), v.name()), y).with_note(note));
        out.push(Outcome::new(format!("mlp.forward record {} {}", label(&shape), v.name()), rec));
    }
    Ok(out)
}

pub fn backward(device: &dyn Device) -> CaseResult {
    let mut out = Vec::new();
    let mut runs: Vec<(MlpShape, usize, Variant)> = Vec::new();
    for shape in SHAPES {
        runs.push((shape, BATCH, Variant::TILED));
    }
    for i in NAIVE_SHAPES {
        runs.push((SHAPES[i], BATCH, Variant::NAIVE));
    }
    // The second-pass reduction, with workgroups looping over several tiles,
    // and without dL/dx.
    let slices = Variant { reduction: WeightGradReduction::Slices(3), ..Variant::TILED };
    runs.push((SHAPES[0], 200, slices));
    runs.push((SHAPES[3], 200, Variant { want_d_input: false, ..slices }));
    runs.push((SHAPES[2], 200, Variant { max_groups: Some(3), want_d_input: false, ..Variant::TILED }));
    // The blocked shape (SIMD CPU drivers) on every shape, with slices and
    // without dL/dx.
    let blocked = Variant { tile_shape: TileShape::Blocked, ..Variant::TILED };
    for shape in SHAPES {
        runs.push((shape, BATCH, blocked));
    }
    runs.push((SHAPES[0], 200, Variant { reduction: WeightGradReduction::Slices(3), want_d_input: false, ..blocked }));
    // The wide shape (PoCL) alike.
    let wide = Variant { tile_shape: TileShape::Wide, ..Variant::TILED };
    for shape in SHAPES {
        runs.push((shape, BATCH, wide));
    }
    runs.push((SHAPES[0], 200, Variant { reduction: WeightGradReduction::Slices(3), want_d_input: false, ..wide }));
    // The CPU-driver shape: weight gradients accumulated over each group's
    // tiles in workgroup memory, every shape the device's workgroup memory
    // holds (3 groups over 13 tiles; one without dL/dx). A shape that does
    // not fit must be refused with the sizes, never run.
    let accumulate = Variant { reduction: WeightGradReduction::Workgroup(3), ..Variant::TILED };
    let have = device.info().caps.shared_memory_bytes;
    let mut too_large = Vec::new();
    for (i, shape) in SHAPES.into_iter().enumerate() {
        let need = backward_shared_bytes(&config(&shape, MlpKind::FullyFusedMLP), accumulate.reduction);
        if need <= have {
            runs.push((shape, 200, Variant { want_d_input: i != 1, ..accumulate }));
        } else {
            too_large.push((shape, need));
        }
    }
    if backward_shared_bytes(&config(&SHAPES[0], MlpKind::FullyFusedMLP), accumulate.reduction) <= have {
        runs.push((SHAPES[0], 200, Variant { tile_shape: TileShape::Blocked, ..accumulate }));
        // The wide shape, and the wide forward's record into the lanes backward.
        runs.push((SHAPES[0], 200, Variant { tile_shape: TileShape::Wide, ..accumulate }));
        runs.push((SHAPES[0], 200, Variant { forward_shape: Some(TileShape::Wide), ..accumulate }));
    }
    // The wide shape forms its workgroup gradients by input on SHAPES[0]
    // (I = 20) and EXP16 (W = 16), in 16-weight blocks where every width
    // is a multiple of 16 and W >= 64 (WB_DW_BLOCKS16 in
    // kernels/mlp.wgsl): BLOCKS16, SHAPES[2] and [3], with and without
    // dL/dx (without it, layer 0 has no pass over j at all).
    let wide_dw = [(EXP16, true), (BLOCKS16, true), (SHAPES[2], false), (SHAPES[2], true), (SHAPES[3], true)];
    for (shape, want_d_input) in wide_dw {
        if backward_shared_bytes(&config(&shape, MlpKind::FullyFusedMLP), accumulate.reduction) <= have {
            runs.push((shape, 200, Variant { tile_shape: TileShape::Wide, want_d_input, ..accumulate }));
        }
    }
    runs.push((SHAPES[2], BATCH, Variant::WIDE));
    // The split shape (the data-gradient backward writes the delta record,
    // weight_grad sums it in row slices): every shape, both tile shapes, 3
    // slices over 200 rows (and 1 slice over the whole batch), one without
    // dL/dx.
    let split = Variant { reduction: WeightGradReduction::Split(3), ..Variant::TILED };
    for (i, shape) in SHAPES.into_iter().enumerate() {
        runs.push((shape, 200, Variant { want_d_input: i != 1, ..split }));
    }
    runs.push((SHAPES[2], BATCH, Variant { tile_shape: TileShape::Blocked, ..split }));
    runs.push((SHAPES[0], 200, Variant { tile_shape: TileShape::Blocked, reduction: WeightGradReduction::Split(1), ..split }));
    // The wide shape has no split backward: asked for one, refused.
    {
        let asked = MlpVariant { forward: TileShape::Wide, backward: TileShape::Wide, reduction: WeightGradReduction::Split(3) };
        let refused = match Mlp::with_variant(device, &config(&SHAPES[0], MlpKind::FullyFusedMLP), 16, asked) {
            Err(e) => e.to_string().contains("no split backward kernel"),
            Ok(_) => false,
        };
        let mut rows = Rows::default();
        rows.push(f32::from(u8::from(refused)), 1.0, 0.0);
        out.push(
            Outcome::new(format!("mlp.backward {} wide, split dW pass", label(&SHAPES[0])), rows.comparison())
                .with_note("refused: the wide shape has no split backward".to_string()),
        );
    }
    for (shape, need) in too_large {
        let lanes = MlpVariant::uniform(TileShape::Lanes, WeightGradReduction::Atomic);
        let mut mlp = Mlp::with_variant(device, &config(&shape, MlpKind::FullyFusedMLP), 16, lanes).map_err(device_error)?;
        let refused = match mlp.set_weight_grad_reduction(device, accumulate.reduction) {
            Err(e) => e.to_string().contains(&format!("need {need} bytes")),
            Ok(()) => false,
        };
        let mut rows = Rows::default();
        rows.push(f32::from(u8::from(refused)), 1.0, 0.0);
        out.push(
            Outcome::new(format!("mlp.backward {} {}", label(&shape), accumulate.name()), rows.comparison())
                .with_note(format!("refused: needs {need} bytes of workgroup memory, the device has {have}")),
        );
    }
    for (shape, n, v) in runs {
        let p = Problem::random("mlp.backward", shape, n, 1.0);
        let run = run_device(device, &p, v)?;
        let BackwardCheck { dw, dx, .. } = compare_backward(&p, &run, v.slices(n));
        let what = if v.want_d_input { "dL/dW, dL/dx" } else { "dL/dW" };
        out.push(
            Outcome::new(format!("mlp.backward {} {}", label(&shape), v.name()), dw.merge(dx))
                .with_note(format!("n={n}; {what}; oracle on the device's record")),
        );
    }
    Ok(out)
}

/// The f16 weights (`weight_precision: f16`): forward and backward of every
/// kernel shape reading the weights' binary16 copy, against the f64 oracle
/// on the f32 weights, within the f32 bounds plus the storage's rounding
/// (tolerance.rs, "MLP"); the outputs or the record must also lie outside the f32 bound
/// somewhere (else the kernels did not read the copy). Then a backward, an
/// Adam step and a forward in one submission: the forward reads the
/// updated weights (the optimizer refreshed the copy).
pub fn f16_weights(device: &dyn Device) -> CaseResult {
    let half = |v: Variant| Variant { weights: StoragePrecision::F16, ..v };
    let blocked = Variant { tile_shape: TileShape::Blocked, ..Variant::TILED };
    let mut runs: Vec<(MlpShape, usize, Variant)> = SHAPES.into_iter().map(|s| (s, BATCH, half(Variant::TILED))).collect();
    runs.push((SHAPES[2], BATCH, half(blocked)));
    runs.push((SHAPES[2], BATCH, half(Variant::WIDE)));
    runs.push((SHAPES[2], BATCH, half(Variant { tile_shape: TileShape::Wide, ..Variant::TILED })));
    runs.push((SHAPES[0], BATCH, half(Variant::NAIVE)));
    runs.push((SHAPES[0], 200, half(Variant { reduction: WeightGradReduction::Slices(3), ..blocked })));
    let mut out = Vec::new();
    for (shape, n, v) in runs {
        let p = Problem::random("mlp.f16_weights", shape, n, 1.0);
        let mut run = run_device(device, &p, v)?;
        let (y, rec, _) = compare_forward(&p, &run);
        let BackwardCheck { dw, dx, .. } = compare_backward(&p, &run, v.slices(n));
        run.half_weights = false;
        let (y32, rec32, _) = compare_forward(&p, &run);
        let as_f32 = y32.merge(rec32);
        if as_f32.failures == 0 {
            return Err(yamata::Error::BufferRange(format!(
                "mlp {} {}: outputs and record are within the f32 weights' bound everywhere: the kernels did not read the f16 copy",
                label(&shape),
                v.name()
            )));
        }
        out.push(Outcome::new(format!("mlp.forward {} {}", label(&shape), v.name()), y.merge(rec)).with_note(format!(
            "n={n}; outputs and record; {} of {} values outside the f32 bound (the storage shows)",
            as_f32.failures, as_f32.elements
        )));
        out.push(
            Outcome::new(format!("mlp.backward {} {}", label(&shape), v.name()), dw.merge(dx))
                .with_note(format!("n={n}; dL/dW, dL/dx; oracle on the device's record")),
        );
    }

    // backward -> Adam step -> forward, in one submission.
    let shape = SHAPES[2];
    let p = Problem::random("mlp.f16_weights adam", shape, BATCH, 1.0);
    let config = MlpConfig { weight_precision: StoragePrecision::F16, ..config(&shape, MlpKind::FullyFusedMLP) };
    let lanes = MlpVariant::uniform(TileShape::Lanes, WeightGradReduction::Atomic);
    let mlp = Mlp::with_variant(device, &config, p.n as u32, lanes).map_err(device_error)?;
    mlp.set_params(device, &p.weights).map_err(device_error)?;
    let group = ParamGroup::mlp("weights", mlp.params_buffer().clone(), mlp.grads_buffer().clone(), mlp.n_params() as u32)
        .with_half_copy(mlp.half_params().cloned());
    let adam = Adam::new(device, AdamConfig::default(), vec![group]).map_err(device_error)?;
    let x = TypedBuffer::from_slice(device, &p.x)?;
    let dy = TypedBuffer::from_slice(device, &p.dy)?;
    let y = TypedBuffer::from_slice(device, &vec![f32::NAN; p.n * shape.output])?;
    let y_train = TypedBuffer::from_slice(device, &vec![f32::NAN; p.n * shape.output])?;
    let n = p.n as u32;
    let mut rec = Recording::new();
    mlp.record_zero_grads(&mut rec);
    mlp.record_forward(&mut rec, device, x.buffer(), n, y_train.buffer()).map_err(device_error)?;
    mlp.record_backward(&mut rec, device, x.buffer(), n, dy.buffer(), None).map_err(device_error)?;
    adam.record_step(&mut rec, device);
    mlp.record_forward(&mut rec, device, x.buffer(), n, y.buffer()).map_err(device_error)?;
    rec.submit(device, SubmitOptions::default())?;
    let updated = mlp.params(device).map_err(device_error)?;
    let moved = updated.iter().zip(&p.weights).filter(|(a, b)| a != b).count();
    if moved == 0 {
        return Err(yamata::Error::BufferRange("the Adam step changed no weight".into()));
    }
    let record = mlp.read_record(device, p.n).map_err(device_error)?;
    let y = y.read(device)?;
    let after = Run {
        y_inference: y.clone(),
        y_train: y,
        record,
        grads: Vec::new(),
        d_input: Vec::new(),
        half_weights: true,
    };
    let (ys, recs, _) = compare_forward(&Problem { weights: updated, ..p }, &after);
    out.push(
        Outcome::new(format!("mlp.forward {} f16 weights after an Adam step", label(&shape)), ys.merge(recs))
            .with_note(format!("against the updated f32 weights ({moved} of them moved by ~lr = 1e-2)")),
    );
    Ok(out)
}

/// The device's gradient against central differences of the f64 network
/// (W = 16 with none and exp, W = 32 with sigmoid): |device - FD| <= |device - A(record)| (the
/// model bound) + |A(record) - A(exact)| (the f32 record's effect, computed
/// in f64) + the difference quotient's error (tolerance::finite_difference).
pub fn finite_differences(device: &dyn Device) -> CaseResult {
    let mut out = Vec::new();
    for shape in [SHAPES[0], EXP16, SHAPES[1]] {
        let p = Problem::random("mlp.finite_difference", shape, 5, 1.0);
        let run = run_device(device, &p, Variant::TILED)?;
        let BackwardCheck { dw_bounds, dx_bounds, .. } = compare_backward(&p, &run, 1);
        let at_record = oracle::backward(&shape, &p.weights, &p.x, &run.record, &p.dy, p.n);
        let exact = oracle::backward_exact(&shape, &p.weights, &p.x, &p.dy, p.n);
        let (w, x, dy) = (oracle::to_f64(&p.weights), oracle::to_f64(&p.x), oracle::to_f64(&p.dy));
        let fd_w = finite_difference::weight_gradient(&shape, &w, &x, p.n, &dy);
        let fd_x = finite_difference::input_gradient(&shape, &w, &x, p.n, &dy);
        let mut rows = Rows::default();
        let mut kinks = 0;
        for (i, fd) in fd_w.iter().enumerate() {
            let Some(fd) = fd else {
                kinks += 1;
                continue;
            };
            let shift = (at_record.d_weights[i] - exact.d_weights[i]).abs();
            rows.push(run.grads[i], *fd, dw_bounds[i] + shift + tolerance::finite_difference(exact.d_weights[i]));
        }
        for (i, fd) in fd_x.iter().enumerate() {
            let Some(fd) = fd else {
                kinks += 1;
                continue;
            };
            let (s, k) = (i / shape.input, i % shape.input);
            let shift = (at_record.samples[s].d_input[k] - exact.samples[s].d_input[k]).abs();
            rows.push(run.d_input[i], *fd, dx_bounds[i] + shift + tolerance::finite_difference(exact.samples[s].d_input[k]));
        }
        out.push(
            Outcome::new(format!("mlp.backward vs central diff {}", label(&shape)), rows.comparison())
                .with_note(format!("f64 central differences, n={}; {kinks} at a ReLU kink skipped", p.n)),
        );
    }
    Ok(out)
}

pub fn stress(device: &dyn Device) -> CaseResult {
    let mut out = Vec::new();
    // Inputs of magnitude 1e3: logits in the thousands (sigmoid saturates,
    // exp overflows to +inf), gradients scaled up alike.
    for (shape, v) in [(SHAPES[0], Variant::TILED), (SHAPES[1], Variant::TILED), (SHAPES[2], Variant::TILED), (SHAPES[3], Variant::NAIVE)] {
        {
            let p = Problem::random("mlp.stress", shape, BATCH, 1e3);
            let run = run_device(device, &p, v)?;
            let (y, rec, at) = compare_forward(&p, &run);
            let BackwardCheck { dw, dx, .. } = compare_backward(&p, &run, 1);
            let finite = all_finite("dL/dW", &run.grads).merge(all_finite("dL/dx", &run.d_input));
            out.push(
                Outcome::new(format!("mlp.stress inputs 1e3 {} {}", label(&shape), v.name()), y.merge(rec).merge(dw).merge(dx).merge(finite))
                    .with_note(format!("forward, record, backward; finite gradients{}", if at > 0 { format!("; {at} at exp overflow") } else { String::new() })),
            );
        }
    }
    // All weights 0: y = act(0), every gradient exactly 0.
    for shape in [SHAPES[0], SHAPES[1], EXP16] {
        let activation = shape.activation;
        let mut p = Problem::random("mlp.stress zero", shape, BATCH, 1.0);
        p.weights.iter_mut().for_each(|w| *w = 0.0);
        let run = run_device(device, &p, Variant::TILED)?;
        let (y, rec, _) = compare_forward(&p, &run);
        let BackwardCheck { dw, dx, .. } = compare_backward(&p, &run, 1);
        let zero = Comparison::uniform(
            &run.grads.iter().chain(&run.d_input).map(|&g| f64::from(g)).collect::<Vec<_>>(),
            &vec![0.0; run.grads.len() + run.d_input.len()],
            tolerance::EXACT,
        );
        out.push(
            Outcome::new(format!("mlp.stress zero weights {}", activation.name()), y.merge(rec).merge(dw).merge(dx).merge(zero))
                .with_note("y = act(0); gradients exactly 0"),
        );
    }
    // Exp output at logits +-100, +-50, +-15 (exact: the products are exact
    // in f32): the forward overflows to +inf / underflows, the clamped
    // backward stays finite.
    let shape = EXP16;
    let mut weights = vec![0.0f32; shape.n_params()];
    for j in 0..shape.width {
        weights[j * shape.input] = 1.0; // a_1 = x_0 for every neuron
    }
    let off = shape.layer_offset(1);
    for o in 0..shape.output {
        for k in 0..shape.width {
            weights[off + o * shape.width + k] = if o % 2 == 0 { 6.25 } else { -6.25 }; // z = +-100 x_0
        }
    }
    let mut x = vec![0.0f32; 3 * shape.input];
    for (s, x0) in [1.0f32, 0.5, 0.15].into_iter().enumerate() {
        x[s * shape.input] = x0;
    }
    let mut rng = inputs::rng("mlp.stress exp");
    let dy = inputs::uniform_f32(&mut rng, 3 * shape.output, -1.0, 1.0);
    let p = Problem { shape, weights, x, dy, n: 3 };
    let run = run_device(device, &p, Variant::TILED)?;
    let naive = run_device(device, &p, Variant::NAIVE)?;
    let mut c = Comparison::default();
    for r in [&run, &naive] {
        let (y, rec, _) = compare_forward(&p, r);
        let BackwardCheck { dw, dx, .. } = compare_backward(&p, r, 1);
        c = c.merge(y).merge(rec).merge(dw).merge(dx).merge(all_finite("dL/dW", &r.grads)).merge(all_finite("dL/dx", &r.d_input));
    }
    let infinite = run.y_train.iter().filter(|v| v.is_infinite()).count();
    out.push(
        Outcome::new("mlp.stress exp logits +-100", c)
            .with_note(format!("tiled and naive; {infinite} outputs +inf (exp(100)); gradients finite (clamp 15)")),
    );
    Ok(out)
}
