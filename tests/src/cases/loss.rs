//! Losses against the f64 oracle: gradient and reduced loss for L2 and
//! Huber (with and without weights, in the renderer's strided layout), the
//! device's gradient against central differences, and the stress set
//! (residuals at and around delta, huge, tiny and subnormal ones).

use rand::Rng;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_nerf::model::loss::{Loss, LossBatch, LossConfig};
use yamata_reference::loss::{self as oracle, Kind, Shape};

use super::{CaseResult, Outcome};
use crate::compare::Comparison;
use crate::tolerance::{self, LossElement};
use crate::inputs;

/// A batch as uploaded: `pred` rows of `pred_stride` floats (the unused
/// floats are NaN, so reading one shows), packed targets, weights.
pub(crate) struct Batch {
    pub(crate) n_rows: usize,
    pub(crate) channels: usize,
    pub(crate) pred_stride: usize,
    pub(crate) grad_stride: usize,
    pub(crate) pred: Vec<f32>,
    pub(crate) target: Vec<f32>,
    pub(crate) weight: Option<Vec<f32>>,
}

impl Batch {
    fn from_residuals(residuals: &[f32], targets: &[f32], channels: usize, pred_stride: usize, grad_stride: usize) -> Self {
        let n_rows = residuals.len() / channels;
        let mut pred = vec![f32::NAN; n_rows * pred_stride];
        for (e, (&d, &t)) in residuals.iter().zip(targets).enumerate() {
            pred[(e / channels) * pred_stride + e % channels] = t + d;
        }
        Self { n_rows, channels, pred_stride, grad_stride, pred, target: targets.to_vec(), weight: None }
    }

    pub(crate) fn random(rng: &mut impl Rng, n_rows: usize, channels: usize, spread: f32) -> Self {
        let target: Vec<f32> = (0..n_rows * channels).map(|_| rng.random()).collect();
        let residuals: Vec<f32> = (0..n_rows * channels).map(|_| rng.random_range(-spread..spread)).collect();
        Self::from_residuals(&residuals, &target, channels, 8, 4)
    }

    fn shape(&self) -> Shape {
        Shape { n_rows: self.n_rows, channels: self.channels, pred_stride: self.pred_stride }
    }
}

fn kind_of(config: LossConfig) -> (Kind, tolerance::HuberDelta) {
    match config {
        LossConfig::L2 => (Kind::L2, None),
        LossConfig::Huber { delta } => (Kind::Huber { delta: f64::from(delta) }, Some(f64::from(delta))),
    }
}

pub(crate) struct DeviceRun {
    /// The whole gradient buffer (rows of grad_stride; poisoned with NaN).
    pub(crate) grad: Vec<f32>,
    pub(crate) loss: f32,
    pub(crate) groups: u32,
    pub(crate) workgroup: u32,
}

pub(crate) fn run_device(device: &dyn Device, config: LossConfig, b: &Batch) -> Result<DeviceRun, yamata::Error> {
    let loss = Loss::new(device, config)?;
    let pred = TypedBuffer::from_slice(device, &b.pred)?;
    let target = TypedBuffer::from_slice(device, &b.target)?;
    let weight = match &b.weight {
        Some(w) => Some(TypedBuffer::from_slice(device, w)?),
        None => None,
    };
    let grad = TypedBuffer::from_slice(device, &vec![f32::NAN; b.n_rows * b.grad_stride])?;
    // Poisoned: the wrapper must zero it.
    let out = TypedBuffer::from_slice(device, &[f32::NAN])?;
    let batch = LossBatch {
        pred: pred.buffer(),
        pred_stride: b.pred_stride as u32,
        target: target.buffer(),
        weight: weight.as_ref().map(|w| w.buffer()),
        grad: grad.buffer(),
        grad_stride: b.grad_stride as u32,
        n_rows: b.n_rows as u32,
        channels: b.channels as u32,
    };
    let mut rec = Recording::new();
    loss.record(&mut rec, &batch, out.buffer())?;
    rec.submit(device, SubmitOptions::default())?;
    let elements = (b.n_rows * b.channels) as u32;
    Ok(DeviceRun { grad: grad.read(device)?, loss: out.read(device)?[0], groups: loss.groups(elements), workgroup: loss.workgroup_size() })
}

fn elements(eval: &oracle::Evaluation) -> Vec<LossElement> {
    eval.elements
        .iter()
        .map(|e| LossElement { residual: e.residual, loss: e.loss, slope: e.slope, weight: e.weight })
        .collect()
}

/// (gradient, loss value, grad floats outside the channels untouched).
pub(crate) fn compare(config: LossConfig, b: &Batch, run: &DeviceRun) -> (Comparison, Comparison, Comparison) {
    let (kind, delta) = kind_of(config);
    let eval = oracle::evaluate(kind, b.shape(), &b.pred, &b.target, b.weight.as_deref());
    let els = elements(&eval);
    let (mut got, mut bound) = (Vec::new(), Vec::new());
    for (e, el) in els.iter().enumerate() {
        let (r, c) = (e / b.channels, e % b.channels);
        got.push(f64::from(run.grad[r * b.grad_stride + c]));
        bound.push(tolerance::loss_grad(delta, eval.norm, el));
    }
    let grad = Comparison::new(&got, &eval.grad, &bound);
    let value_bound = tolerance::loss_value(delta, eval.norm, &els, run.groups, run.workgroup);
    let value = Comparison::new(&[f64::from(run.loss)], &[eval.loss], &[value_bound]);
    let mut untouched = Comparison { elements: b.n_rows * (b.grad_stride - b.channels), ..Default::default() };
    for r in 0..b.n_rows {
        for c in b.channels..b.grad_stride {
            let v = run.grad[r * b.grad_stride + c];
            if !v.is_nan() {
                untouched.failures += 1;
                untouched.first_failure.get_or_insert(format!("row {r} float {c} was written: {v}"));
            }
        }
    }
    (grad, value, untouched)
}

fn label(config: LossConfig) -> &'static str {
    match config {
        LossConfig::L2 => "L2",
        LossConfig::Huber { .. } => "Huber",
    }
}

fn batches(case: &str, config: LossConfig, device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng(case);
    let name = label(config);
    let mut rows = Vec::new();
    for weighted in [false, true] {
        // Residuals spread over both Huber branches (delta = 0.1).
        let mut b = Batch::random(&mut rng, 3001, 3, 0.4);
        if weighted {
            b.weight = Some((0..b.n_rows).map(|_| rng.random_range(0.0..2.0)).collect());
        }
        let run = run_device(device, config, &b)?;
        let (grad, value, untouched) = compare(config, &b, &run);
        let w = if weighted { "weighted" } else { "unweighted" };
        rows.push(
            Outcome::new(format!("loss.{} dL/dpred ({w})", name.to_lowercase()), grad)
                .with_note(format!("{} rows x 3, pred stride 8, grad stride 4", b.n_rows)),
        );
        rows.push(Outcome::new(format!("loss.{} loss ({w})", name.to_lowercase()), value).with_note("reduced on the device"));
        rows.push(Outcome::new(format!("loss.{} untouched grad floats ({w})", name.to_lowercase()), untouched).with_note("exact"));
    }
    Ok(rows)
}

pub fn l2(device: &dyn Device) -> CaseResult {
    batches("loss.l2", LossConfig::L2, device)
}

pub fn huber(device: &dyn Device) -> CaseResult {
    batches("loss.huber", LossConfig::Huber { delta: 0.1 }, device)
}

/// The device's gradient against central differences of the f64 loss on
/// small batches: checks the formula (normalisation, weights, branch
/// slopes), not just its f32 evaluation. Bound: the device's f32 error
/// against the exact gradient plus the quotient's own error.
pub fn gradient_fd(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("loss.gradient_fd");
    let mut rows = Vec::new();
    for config in [LossConfig::L2, LossConfig::Huber { delta: 0.1 }, LossConfig::Huber { delta: 1.5 }] {
        let (kind, delta) = kind_of(config);
        let mut all = Comparison::default();
        for weighted in [false, true] {
            let mut b = Batch::random(&mut rng, 17, 3, 0.5);
            if weighted {
                b.weight = Some((0..b.n_rows).map(|_| rng.random_range(0.0..2.0)).collect());
            }
            let run = run_device(device, config, &b)?;
            let eval = oracle::evaluate(kind, b.shape(), &b.pred, &b.target, b.weight.as_deref());
            let (numeric, steps) = oracle::numeric_gradient(kind, b.shape(), &b.pred, &b.target, b.weight.as_deref(), 1e-6);
            let els = elements(&eval);
            let terms_abs_norm: f64 = els.iter().map(|e| (e.weight * e.loss).abs()).sum::<f64>() * eval.norm;
            let (mut got, mut bound) = (Vec::new(), Vec::new());
            for (e, el) in els.iter().enumerate() {
                let (r, c) = (e / b.channels, e % b.channels);
                let pred = f64::from(b.pred[r * b.pred_stride + c]);
                got.push(f64::from(run.grad[r * b.grad_stride + c]));
                bound.push(
                    tolerance::loss_grad(delta, eval.norm, el)
                        + tolerance::loss_finite_difference(delta, steps[e], pred, el, eval.norm, eval.loss, terms_abs_norm),
                );
            }
            all = all.merge(Comparison::new(&got, &numeric, &bound));
        }
        let note = match config {
            LossConfig::L2 => "17 rows x 3, f64 central differences".to_string(),
            LossConfig::Huber { delta } => format!("delta {delta}"),
        };
        rows.push(Outcome::new(format!("loss.gradient_fd {} vs central diff", label(config)), all).with_note(note));
    }
    Ok(rows)
}

/// Residuals exactly at delta, a few ulp to 2^-k either side of it, huge,
/// tiny and subnormal ones, zeros; targets 0 so pred - target is the
/// residual exactly.
pub fn stress(device: &dyn Device) -> CaseResult {
    let mut rows = Vec::new();
    for config in [LossConfig::Huber { delta: 0.1 }, LossConfig::L2] {
        let delta = 0.1f32;
        let mut residuals = vec![0.0f32, -0.0, delta, -delta];
        for k in 1..=24 {
            let f = 2f32.powi(-k);
            residuals.extend([delta * (1.0 + f), delta * (1.0 - f), -delta * (1.0 + f), -delta * (1.0 - f)]);
        }
        for ulps in 1..=3u32 {
            let up = f32::from_bits(delta.to_bits() + ulps);
            let down = f32::from_bits(delta.to_bits() - ulps);
            residuals.extend([up, down, -up, -down]);
        }
        // Huge, with the (weighted) loss still inside f32's range: L2 up to
        // 1e18^2 = 1e36, Huber up to 1e38, each weighted at most 2.
        let huge: &[f32] = match config {
            LossConfig::Huber { .. } => &[1e30, -1e30, 1e38, -1e20, 1e10],
            LossConfig::L2 => &[1e15, -1e15, 1e18, -1e12, 1e10],
        };
        residuals.extend_from_slice(huge);
        residuals.extend([1e-30, -1e-30, 1e-38, -1e-40, 1.4e-45, 1e-20]);
        while residuals.len() % 3 != 0 {
            residuals.push(0.5);
        }
        let targets = vec![0.0f32; residuals.len()];
        for weighted in [false, true] {
            let mut b = Batch::from_residuals(&residuals, &targets, 3, 3, 3);
            if weighted {
                b.weight = Some((0..b.n_rows).map(|r| [1.0, 0.5, 2.0, 0.0][r % 4]).collect());
            }
            let run = run_device(device, config, &b)?;
            let (grad, value, _) = compare(config, &b, &run);
            let w = if weighted { ", weighted" } else { "" };
            rows.push(
                Outcome::new(format!("loss.stress {} dL/dpred{w}", label(config)), grad)
                    .with_note(format!("{} residuals: at/around delta, huge, tiny, subnormal", residuals.len())),
            );
            rows.push(Outcome::new(format!("loss.stress {} loss{w}", label(config)), value));
        }
    }
    Ok(rows)
}
