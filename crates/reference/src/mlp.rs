//! Oracle for `kernels/mlp.wgsl`: the fully fused MLP's forward and analytic
//! backward in f64, and central differences of that forward.
//!
//! Network (no biases): `a_0 = x`, `a_l = relu(W_{l-1} a_{l-1})` for
//! `l = 1..H`, `z = W_H a_H`, `y = act(z)` with `act` none, sigmoid or exp.
//! Layer `l` is a row-major `[out_l x in_l]` matrix; the layers lie one after
//! another in one parameter array: `[W x I]`, `H - 1` times `[W x W]`,
//! `[O x W]` ([`MlpShape::layer_offset`]).
//!
//! Backward for a loss with `dL/dy` given:
//!
//! ```text
//! d_{H+1} = dL/dy * act'(z)
//! dL/dW_l = sum_s d_{l+1} a_l^T
//! d_l     = (W_l^T d_{l+1}) * [a_l > 0]      (l = H..1)
//! dL/dx   = W_0^T d_1
//! ```
//!
//! `act'` is the kernel's, which for exp is *not* the derivative of the
//! forward everywhere: `exp(clamp(z, -15, 15))` (nerfacc's / redpill's
//! truncated exp), so logits of +-100 give finite gradients. It is the true
//! derivative for `|z| <= 15`, where [`finite_difference`] checks it.
//!
//! The ReLU derivative is taken from the stored post-activation (`a > 0`),
//! as the kernel does; [`backward`] is evaluated on a given training record
//! (a device's), so both follow the same ReLU masks.

use std::collections::BTreeMap;


/// Samples per tile of the tiled kernels (`ROWS` in the WGSL).
pub const ROWS: usize = 16;

/// `|z|` beyond which the exp output's gradient is clamped.
pub const EXP_GRAD_CLAMP: f64 = 15.0;

/// The widths the kernels are built for.
pub const WIDTHS: [usize; 4] = [16, 32, 64, 128];

/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::mlp::{MlpParams};

/// The output activation (`OUTPUT_ACTIVATION` override ids 0, 1, 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OutputActivation {
    None,
    Sigmoid,
    Exp,
}

impl OutputActivation {
    pub const ALL: [OutputActivation; 3] =
        [OutputActivation::None, OutputActivation::Sigmoid, OutputActivation::Exp];

    /// The `OUTPUT_ACTIVATION` override value.
    pub fn id(self) -> u32 {
        match self {
            OutputActivation::None => 0,
            OutputActivation::Sigmoid => 1,
            OutputActivation::Exp => 2,
        }
    }

    pub fn from_id(id: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.id() == id)
    }

    pub fn name(self) -> &'static str {
        match self {
            OutputActivation::None => "none",
            OutputActivation::Sigmoid => "sigmoid",
            OutputActivation::Exp => "exp",
        }
    }

    /// `y = act(z)`.
    pub fn apply(self, z: f64) -> f64 {
        match self {
            OutputActivation::None => z,
            OutputActivation::Sigmoid => sigmoid(z),
            OutputActivation::Exp => z.exp(),
        }
    }

    /// `act'(z)` as the backward uses it (exp: clamped, see the module docs).
    pub fn derivative(self, z: f64) -> f64 {
        match self {
            OutputActivation::None => 1.0,
            OutputActivation::Sigmoid => sigmoid(z) * sigmoid(-z),
            OutputActivation::Exp => z.clamp(-EXP_GRAD_CLAMP, EXP_GRAD_CLAMP).exp(),
        }
    }
}

pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// The compile-time shape of one MLP kernel build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MlpShape {
    /// I
    pub input: usize,
    /// W
    pub width: usize,
    /// H >= 1
    pub hidden_layers: usize,
    /// O
    pub output: usize,
    pub activation: OutputActivation,
}

impl MlpShape {
    /// Weight matrices: H + 1.
    pub fn n_layers(&self) -> usize {
        self.hidden_layers + 1
    }
    pub fn layer_in(&self, l: usize) -> usize {
        if l == 0 { self.input } else { self.width }
    }
    pub fn layer_out(&self, l: usize) -> usize {
        if l == self.hidden_layers { self.output } else { self.width }
    }
    /// First parameter of layer `l` (`l = n_layers()` gives the total).
    pub fn layer_offset(&self, l: usize) -> usize {
        (0..l).map(|i| self.layer_in(i) * self.layer_out(i)).sum()
    }
    pub fn n_params(&self) -> usize {
        self.layer_offset(self.n_layers())
    }
    /// Floats of training record per sample: H W hidden activations, then O pre-activations.
    pub fn record(&self) -> usize {
        self.hidden_layers * self.width + self.output
    }
    /// Multiply-adds per sample of the forward: sum over layers of in x out.
    pub fn macs_per_row(&self) -> usize {
        self.n_params()
    }

    /// The override values a kernel build takes (`IN_DIM`, `WIDTH`,
    /// `HIDDEN_LAYERS`, `OUT_DIM`, `OUTPUT_ACTIVATION`).
    pub fn overrides(&self) -> BTreeMap<String, f64> {
        [
            ("IN_DIM", self.input as f64),
            ("WIDTH", self.width as f64),
            ("HIDDEN_LAYERS", self.hidden_layers as f64),
            ("OUT_DIM", self.output as f64),
            ("OUTPUT_ACTIVATION", f64::from(self.activation.id())),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// The shape from a kernel build's override values. Every shape override
    /// must be given (the source's defaults are not known here).
    pub fn from_overrides(spec: &BTreeMap<String, f64>) -> Result<Self, String> {
        let get = |name: &str, min: f64| -> Result<usize, String> {
            let v = *spec
                .get(name)
                .ok_or_else(|| format!("override {name} must be given explicitly"))?;
            if v.fract() != 0.0 || !(min..=65536.0).contains(&v) {
                return Err(format!("override {name} = {v} is not an integer >= {min}"));
            }
            Ok(v as usize)
        };
        let act = get("OUTPUT_ACTIVATION", 0.0)?;
        let activation = OutputActivation::from_id(act as u32)
            .ok_or_else(|| format!("OUTPUT_ACTIVATION = {act} is not 0 (none), 1 (sigmoid) or 2 (exp)"))?;
        Ok(Self {
            input: get("IN_DIM", 1.0)?,
            width: get("WIDTH", 1.0)?,
            hidden_layers: get("HIDDEN_LAYERS", 1.0)?,
            output: get("OUT_DIM", 1.0)?,
            activation,
        })
    }

    /// Layer `l`'s matrix, `[out x in]` row-major.
    pub fn layer<'w, T>(&self, weights: &'w [T], l: usize) -> &'w [T] {
        let start = self.layer_offset(l);
        &weights[start..start + self.layer_in(l) * self.layer_out(l)]
    }
}

/// `W a` for a row-major `[out x in]` matrix.
fn matvec(w: &[f64], n_out: usize, n_in: usize, a: &[f64]) -> Vec<f64> {
    (0..n_out).map(|j| (0..n_in).map(|k| w[j * n_in + k] * a[k]).sum()).collect()
}

/// `W^T d`.
fn matvec_t(w: &[f64], n_out: usize, n_in: usize, d: &[f64]) -> Vec<f64> {
    (0..n_in).map(|k| (0..n_out).map(|j| w[j * n_in + k] * d[j]).sum()).collect()
}

/// One sample's forward in f64.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleForward {
    /// `a_1..a_H` (post-ReLU), `H` vectors of `W`.
    pub hidden: Vec<Vec<f64>>,
    /// Pre-activations of every layer: `z_1..z_H` (hidden, before ReLU), then the output's.
    pub pre: Vec<Vec<f64>>,
    /// `y = act(z)`.
    pub y: Vec<f64>,
}

impl SampleForward {
    /// The output's pre-activation `z`.
    pub fn z(&self) -> &[f64] {
        self.pre.last().map_or(&[], |v| v.as_slice())
    }

    /// The training record as the kernel stores it (`a_1..a_H`, then `z`).
    pub fn record(&self) -> Vec<f64> {
        self.hidden.iter().flatten().chain(self.z()).copied().collect()
    }
}

/// Forward of one sample with f64 weights and input.
pub fn forward_sample(shape: &MlpShape, weights: &[f64], x: &[f64]) -> SampleForward {
    let mut a = x.to_vec();
    let mut hidden = Vec::with_capacity(shape.hidden_layers);
    let mut pre = Vec::with_capacity(shape.n_layers());
    for l in 0..shape.n_layers() {
        let z = matvec(shape.layer(weights, l), shape.layer_out(l), shape.layer_in(l), &a);
        if l < shape.hidden_layers {
            a = z.iter().map(|&v| v.max(0.0)).collect();
            hidden.push(a.clone());
        }
        pre.push(z);
    }
    let y = pre.last().map_or_else(Vec::new, |z| z.iter().map(|&v| shape.activation.apply(v)).collect());
    SampleForward { hidden, pre, y }
}

pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// Forward of a batch of `n` samples (`x` is `n x I`) with the kernel's f32 inputs.
pub fn forward(shape: &MlpShape, weights: &[f32], x: &[f32], n: usize) -> Vec<SampleForward> {
    let w = to_f64(weights);
    (0..n)
        .map(|s| forward_sample(shape, &w, &to_f64(&x[s * shape.input..(s + 1) * shape.input])))
        .collect()
}

/// One sample's backward.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleBackward {
    /// `d_1..d_{H+1}`: `deltas[l]` is dL/d(pre-activation of layer l's output),
    /// i.e. the gradient layer `l`'s weights see (`dL/dW_l = deltas[l] a_l^T`).
    /// Hidden ones are already masked by `[a > 0]`.
    pub deltas: Vec<Vec<f64>>,
    /// `dL/dx = W_0^T d_1`.
    pub d_input: Vec<f64>,
}

/// Backward of one sample from its stored record: `hidden[l - 1] = a_l`
/// (post-ReLU), `z` the output pre-activation, `dy = dL/dy`.
pub fn backward_sample(
    shape: &MlpShape,
    weights: &[f64],
    hidden: &[Vec<f64>],
    z: &[f64],
    dy: &[f64],
) -> SampleBackward {
    let n = shape.n_layers();
    let mut deltas = vec![Vec::new(); n];
    let mut d: Vec<f64> = z.iter().zip(dy).map(|(&z, &g)| g * shape.activation.derivative(z)).collect();
    for l in (0..n).rev() {
        let prev = matvec_t(shape.layer(weights, l), shape.layer_out(l), shape.layer_in(l), &d);
        deltas[l] = d;
        d = if l > 0 {
            prev.iter().zip(&hidden[l - 1]).map(|(&g, &a)| if a > 0.0 { g } else { 0.0 }).collect()
        } else {
            prev
        };
    }
    SampleBackward { deltas, d_input: d }
}

/// A batch's backward.
#[derive(Clone, Debug, PartialEq)]
pub struct Backward {
    pub samples: Vec<SampleBackward>,
    /// `dL/dW` summed over the batch, in the parameter layout.
    pub d_weights: Vec<f64>,
}

/// The input of layer `l` for sample `s`: `x` for `l = 0`, else `a_l`.
pub fn layer_input<'a>(x: &'a [f64], hidden: &'a [Vec<f64>], l: usize) -> &'a [f64] {
    if l == 0 { x } else { &hidden[l - 1] }
}

/// Split a training record (`n x record()`) into per-sample `(a_1..a_H, z)`.
pub fn split_record(shape: &MlpShape, record: &[f64]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let w = shape.width;
    let hidden = (0..shape.hidden_layers).map(|l| record[l * w..(l + 1) * w].to_vec()).collect();
    let z = record[shape.hidden_layers * w..shape.record()].to_vec();
    (hidden, z)
}

/// Backward of `n` samples from the kernels' buffers: f32 weights, input
/// (`n x I`), training record (`n x record()`) and dL/dy (`n x O`).
pub fn backward(
    shape: &MlpShape,
    weights: &[f32],
    x: &[f32],
    record: &[f32],
    d_output: &[f32],
    n: usize,
) -> Backward {
    backward_f64(shape, &to_f64(weights), &to_f64(x), &to_f64(record), &to_f64(d_output), n)
}

/// Backward of `n` samples from the exact (f64) forward rather than a
/// stored record: the analytic gradient of the f64 network itself.
pub fn backward_exact(shape: &MlpShape, weights: &[f32], x: &[f32], d_output: &[f32], n: usize) -> Backward {
    let record: Vec<f64> = forward(shape, weights, x, n).iter().flat_map(|f| f.record()).collect();
    backward_f64(shape, &to_f64(weights), &to_f64(x), &record, &to_f64(d_output), n)
}

fn backward_f64(shape: &MlpShape, w: &[f64], x: &[f64], record: &[f64], d_output: &[f64], n: usize) -> Backward {
    let mut d_weights = vec![0.0; shape.n_params()];
    let mut samples = Vec::with_capacity(n);
    for s in 0..n {
        let xs = &x[s * shape.input..(s + 1) * shape.input];
        let (hidden, z) = split_record(shape, &record[s * shape.record()..(s + 1) * shape.record()]);
        let dy = &d_output[s * shape.output..(s + 1) * shape.output];
        let b = backward_sample(shape, w, &hidden, &z, dy);
        for l in 0..shape.n_layers() {
            let a = layer_input(xs, &hidden, l);
            let (n_in, off) = (shape.layer_in(l), shape.layer_offset(l));
            for (j, &dj) in b.deltas[l].iter().enumerate() {
                for (k, &ak) in a.iter().enumerate() {
                    d_weights[off + j * n_in + k] += dj * ak;
                }
            }
        }
        samples.push(b);
    }
    Backward { samples, d_weights }
}

/// Central differences of `L = sum_s dL/dy_s . y_s` (f64 forward), which has
/// `dL/dy` as its output gradient. ReLU kinks: a parameter whose +-h steps
/// change any ReLU's on/off state has no reliable difference quotient and is
/// reported as `None` (rare with random data; the caller counts them).
pub mod finite_difference {
    use super::{forward_sample, MlpShape};

    /// The step for a value `v`.
    pub fn step(v: f64) -> f64 {
        1e-6 * v.abs().max(1.0)
    }

    fn masks(shape: &MlpShape, w: &[f64], x: &[f64], n: usize) -> Vec<bool> {
        (0..n)
            .flat_map(|s| {
                let f = forward_sample(shape, w, &x[s * shape.input..(s + 1) * shape.input]);
                f.pre[..shape.hidden_layers].iter().flatten().map(|&z| z > 0.0).collect::<Vec<_>>()
            })
            .collect()
    }

    /// `L(w, x)`.
    pub fn loss(shape: &MlpShape, w: &[f64], x: &[f64], n: usize, dy: &[f64]) -> f64 {
        (0..n)
            .map(|s| {
                let f = forward_sample(shape, w, &x[s * shape.input..(s + 1) * shape.input]);
                f.y.iter().zip(&dy[s * shape.output..]).map(|(y, g)| y * g).sum::<f64>()
            })
            .sum()
    }

    fn central(
        shape: &MlpShape,
        n: usize,
        dy: &[f64],
        perturb: &dyn Fn(f64) -> (Vec<f64>, Vec<f64>, f64),
        v: f64,
    ) -> Option<f64> {
        let (plus_w, plus_x, h) = perturb(v + step(v));
        let (minus_w, minus_x, _) = perturb(v - step(v));
        if masks(shape, &plus_w, &plus_x, n) != masks(shape, &minus_w, &minus_x, n) {
            return None;
        }
        Some((loss(shape, &plus_w, &plus_x, n, dy) - loss(shape, &minus_w, &minus_x, n, dy)) / (2.0 * h))
    }

    /// dL/dW by central differences (`None` at a kink).
    pub fn weight_gradient(shape: &MlpShape, w: &[f64], x: &[f64], n: usize, dy: &[f64]) -> Vec<Option<f64>> {
        (0..w.len())
            .map(|p| {
                let perturb = |v: f64| {
                    let mut w2 = w.to_vec();
                    w2[p] = v;
                    (w2, x.to_vec(), step(w[p]))
                };
                central(shape, n, dy, &perturb, w[p])
            })
            .collect()
    }

    /// dL/dx by central differences (`None` at a kink).
    pub fn input_gradient(shape: &MlpShape, w: &[f64], x: &[f64], n: usize, dy: &[f64]) -> Vec<Option<f64>> {
        (0..x.len())
            .map(|i| {
                let perturb = |v: f64| {
                    let mut x2 = x.to_vec();
                    x2[i] = v;
                    (w.to_vec(), x2, step(x[i]))
                };
                central(shape, n, dy, &perturb, x[i])
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn random(rng: &mut Pcg64, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-scale..scale)).collect()
    }

    fn check_against_fd(shape: MlpShape, seed: u64) {
        let mut rng = Pcg64::seed_from_u64(seed);
        let n = 5;
        let w = random(&mut rng, shape.n_params(), 0.5);
        let x = random(&mut rng, n * shape.input, 1.0);
        let dy = random(&mut rng, n * shape.output, 1.0);
        // Analytic, through the f32 entry point's f64 core.
        let mut d_w = vec![0.0; shape.n_params()];
        let mut d_x = Vec::new();
        for s in 0..n {
            let xs = &x[s * shape.input..(s + 1) * shape.input];
            let f = forward_sample(&shape, &w, xs);
            let b = backward_sample(&shape, &w, &f.hidden, f.z(), &dy[s * shape.output..(s + 1) * shape.output]);
            for l in 0..shape.n_layers() {
                let a = layer_input(xs, &f.hidden, l);
                for (j, &dj) in b.deltas[l].iter().enumerate() {
                    for (k, &ak) in a.iter().enumerate() {
                        d_w[shape.layer_offset(l) + j * shape.layer_in(l) + k] += dj * ak;
                    }
                }
            }
            d_x.extend(b.d_input);
        }
        let fd_w = finite_difference::weight_gradient(&shape, &w, &x, n, &dy);
        let fd_x = finite_difference::input_gradient(&shape, &w, &x, n, &dy);
        let mut checked = 0;
        for (ana, num) in d_w.iter().chain(&d_x).zip(fd_w.iter().chain(&fd_x)) {
            if let Some(num) = num {
                assert!((ana - num).abs() <= 1e-7 + 1e-6 * ana.abs(), "{shape:?}: analytic {ana} vs fd {num}");
                checked += 1;
            }
        }
        assert!(checked * 10 >= 9 * (d_w.len() + d_x.len()), "too many kinks: {checked}");
    }

    #[test]
    fn backward_matches_central_differences() {
        for (i, activation) in OutputActivation::ALL.into_iter().enumerate() {
            check_against_fd(MlpShape { input: 5, width: 16, hidden_layers: 2, output: 3, activation }, 10 + i as u64);
        }
        check_against_fd(
            MlpShape { input: 20, width: 16, hidden_layers: 1, output: 24, activation: OutputActivation::Sigmoid },
            7,
        );
    }

    #[test]
    fn batch_backward_sums_samples_and_reads_the_record() {
        let shape = MlpShape { input: 3, width: 16, hidden_layers: 2, output: 4, activation: OutputActivation::Exp };
        let mut rng = Pcg64::seed_from_u64(3);
        let n = 7;
        let w: Vec<f32> = (0..shape.n_params()).map(|_| rng.random_range(-0.5..0.5)).collect();
        let x: Vec<f32> = (0..n * shape.input).map(|_| rng.random_range(-1.0..1.0)).collect();
        let dy: Vec<f32> = (0..n * shape.output).map(|_| rng.random_range(-1.0..1.0)).collect();
        let fwd = forward(&shape, &w, &x, n);
        let record: Vec<f32> = fwd.iter().flat_map(|f| f.record()).map(|v| v as f32).collect();
        assert_eq!(record.len(), n * shape.record());
        let b = backward(&shape, &w, &x, &record, &dy, n);
        let wf = to_f64(&w);
        let xf = to_f64(&x);
        let dyf = to_f64(&dy);
        let fd = finite_difference::weight_gradient(&shape, &wf, &xf, n, &dyf);
        for (ana, num) in b.d_weights.iter().zip(&fd) {
            if let Some(num) = num {
                // The record is rounded to f32: 1e-6 relative slack for that.
                assert!((ana - num).abs() <= 1e-6 + 1e-5 * ana.abs(), "analytic {ana} vs fd {num}");
            }
        }
    }

    #[test]
    fn exp_gradient_is_clamped_and_finite() {
        let a = OutputActivation::Exp;
        assert_eq!(a.derivative(100.0), 15f64.exp());
        assert_eq!(a.derivative(-100.0), (-15f64).exp());
        assert_eq!(a.derivative(2.0), 2f64.exp());
        assert!(OutputActivation::Sigmoid.derivative(-1000.0).is_finite());
        assert!(OutputActivation::Sigmoid.derivative(1000.0).is_finite());
    }

    #[test]
    fn layout_matches_the_kernel() {
        let s = MlpShape { input: 32, width: 64, hidden_layers: 2, output: 16, activation: OutputActivation::None };
        assert_eq!(s.layer_offset(1), 64 * 32);
        assert_eq!(s.layer_offset(2), 64 * 32 + 64 * 64);
        assert_eq!(s.n_params(), 64 * 32 + 64 * 64 + 16 * 64);
        assert_eq!(s.record(), 2 * 64 + 16);
        assert_eq!(MlpShape::from_overrides(&s.overrides()), Ok(s));
        let mut bad = s.overrides();
        bad.remove("WIDTH");
        assert!(MlpShape::from_overrides(&bad).is_err());
    }
}
