//! The fully fused MLP (`kernels/mlp.wgsl`): tiny-cuda-nn's `FullyFusedMLP`
//! on every backend, plus the naive one-sample-per-invocation baseline.
//!
//! Network: `n_input_dims` -> `n_hidden_layers` x (`n_neurons`, ReLU) ->
//! `n_output_dims` with the output activation; no biases. Shapes are
//! compile-time (WGSL overrides), so one [`Mlp`] builds its own kernels.
//!
//! Data layouts (every buffer is `f32`, row-major per sample):
//! - input `x[s * n_input_dims + k]`, output `y[s * n_output_dims + j]`,
//!   dL/dy like y, dL/dx like x;
//! - parameters ([`Mlp::params_buffer`]) and their gradients
//!   ([`Mlp::grads_buffer`]): the layers one after another, layer `l` a
//!   row-major `[out_l x in_l]` matrix (`y = W x`): `[W x I]`, then
//!   `n_hidden_layers - 1` of `[W x W]`, then `[O x W]` with the real O (no
//!   padding); [`Mlp::n_params`] floats;
//! - the training record ([`Mlp::record_buffer`], written by
//!   [`Mlp::record_forward`], read by [`Mlp::record_backward`]):
//!   [`Mlp::record_len`] = `H W + O` columns per sample: the post-ReLU
//!   activations of each hidden layer, then the output's pre-activation;
//!   stored in tiles of [`TILE_ROWS`] samples, each column-major, so that
//!   the wide kernels move a tile's column as one 16-float struct
//!   ([`Mlp::read_record`] gives it row-major).
//!
//! Output activations: `None`, `Sigmoid`, `Exponential` (tiny-cuda-nn's
//! names). `Exponential` is instant-ngp's `trunc_exp`: the forward is the
//! plain exp (overflowing to +inf above z = 88.7), the backward uses
//! `exp(clamp(z, -15, 15))` as nerfacc / redpill do, so logits of +-100 give
//! finite gradients (it is the true derivative for |z| <= 15 only).
//!
//! `weight_precision: f16` ([`StoragePrecision`]) stores a binary16 copy
//! of the weights beside the f32 master ([`Mlp::half_params`], which the
//! optimizer keeps in step): every kernel reads the copy and computes in
//! f32 (tiny-cuda-nn's half-precision weights); gradients stay f32.
//!
//! The backward *adds* dL/dW to the gradient buffer (clear it with
//! [`Mlp::record_zero_grads`] or the optimizer's pass) and writes dL/dx when
//! asked for. How the per-tile weight gradients are combined is
//! [`WeightGradReduction`].

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::config::{self, config_names, ConfigError};
use super::error::{check_floats, Component, ModelError};
pub use super::precision::StoragePrecision;
use super::precision::HalfCopy;
use yamata_compute::{groups_for, Buffer, Device, Recording, Specialization, TypedBuffer};
use super::autotune;
use yamata_kernels::mlp::{
    Backward, BackwardBlocked, BackwardNaive, BackwardWide, Forward, ForwardBlocked, ForwardNaive, ForwardWide, ReduceSlices, ColumnQuad, Rows16,
    WeightGrad,
};
use yamata_kernels::{ArrayOf, ArrayView, EntryPoint, TypedKernel};

/// The kernel's parameter block: one Rust type per WGSL struct, shared with
/// the cpu device that decodes it.
pub use yamata_kernels::mlp::MlpParams;

/// Hidden widths the kernels support.
pub const WIDTHS: [u32; 4] = [16, 32, 64, 128];
/// Largest input or output width (the tiles live in workgroup memory:
/// 3 x 16 x max(I, W, O) floats in the backward, 24 KiB at 128).
pub const MAX_IO_DIMS: u32 = 128;
/// Largest number of hidden layers accepted (a sanity bound, not a kernel limit).
pub const MAX_HIDDEN_LAYERS: u32 = 64;
/// Samples per tile of the tiled kernels (`ROWS` in the WGSL), and of the
/// training record's layout (tiles of this many samples, column-major).
pub const TILE_ROWS: u32 = 16;
/// Invocations per workgroup of the naive kernels.
pub const NAIVE_WORKGROUP_SIZE: u32 = 64;
/// `|z|` beyond which the exponential output's gradient is clamped.
pub const EXP_GRAD_CLAMP: f32 = 15.0;


config_names! {
    /// `otype`: which kernels run the network.
    pub enum MlpKind {
        /// The tiled kernels (tiny-cuda-nn's name).
        FullyFusedMLP,
        /// The one-sample-per-invocation baseline (same results, for benches).
        NaiveMLP,
    }
}

config_names! {
    /// Hidden-layer activation. Only ReLU is implemented.
    pub enum Activation { ReLU }
}

config_names! {
    /// Output activation (tiny-cuda-nn's names).
    pub enum OutputActivation {
        None,
        Sigmoid,
        /// `trunc_exp` (see the module docs).
        Exponential,
    }
}

impl OutputActivation {
    pub const ALL: [OutputActivation; 3] =
        [OutputActivation::None, OutputActivation::Sigmoid, OutputActivation::Exponential];

    /// The `OUTPUT_ACTIVATION` override value.
    pub fn id(self) -> u32 {
        match self {
            OutputActivation::None => 0,
            OutputActivation::Sigmoid => 1,
            OutputActivation::Exponential => 2,
        }
    }
}

/// The network's JSON configuration, tiny-cuda-nn style, plus the input and
/// output widths (which tiny-cuda-nn passes separately):
///
/// ```json
/// {"otype": "FullyFusedMLP", "n_input_dims": 32, "n_output_dims": 16,
///  "n_neurons": 64, "n_hidden_layers": 1,
///  "activation": "ReLU", "output_activation": "None"}
/// ```
///
/// `otype`: `FullyFusedMLP` or `NaiveMLP`; `n_neurons`: 16, 32, 64 or 128;
/// `n_hidden_layers`: 1..=64; `n_input_dims`, `n_output_dims`: 1..=128;
/// `activation`: `ReLU` (the default); `output_activation`: `None` (the
/// default), `Sigmoid` or `Exponential`; `weight_precision`: `f32` (the
/// default) or `f16` (how the kernels read the weights, see the module
/// docs; not tiny-cuda-nn's, which picks it at compile time). The kinds'
/// names are matched case-insensitively, as tiny-cuda-nn does; the
/// precision is lowercase, as the hash grid's `table_precision`. Unknown
/// fields are errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields, into = "Value")]
pub struct MlpConfig {
    pub otype: MlpKind,
    #[serde(deserialize_with = "checks::n_input_dims")]
    pub n_input_dims: u32,
    #[serde(deserialize_with = "checks::n_output_dims")]
    pub n_output_dims: u32,
    #[serde(deserialize_with = "checks::n_neurons")]
    pub n_neurons: u32,
    #[serde(deserialize_with = "checks::n_hidden_layers")]
    pub n_hidden_layers: u32,
    #[serde(default = "checks::relu")]
    pub activation: Activation,
    #[serde(default = "checks::no_activation")]
    pub output_activation: OutputActivation,
    #[serde(default)]
    pub weight_precision: StoragePrecision,
}

/// The ranges of [`MlpConfig::validate`], one per field.
mod checks {
    use super::{Activation, OutputActivation, MAX_HIDDEN_LAYERS, MAX_IO_DIMS, WIDTHS};

    pub const IO_DIMS: &str = "an integer in 1..=128";
    pub const NEURONS: &str = "16, 32, 64 or 128";
    pub const HIDDEN_LAYERS: &str = "an integer in 1..=64";

    pub fn io_dims_ok(n: u32) -> bool {
        (1..=MAX_IO_DIMS).contains(&n)
    }
    pub fn neurons_ok(n: u32) -> bool {
        WIDTHS.contains(&n)
    }
    pub fn hidden_layers_ok(n: u32) -> bool {
        (1..=MAX_HIDDEN_LAYERS).contains(&n)
    }

    crate::model::config::field_readers! {
        n_input_dims: u32_where -> u32, io_dims_ok, IO_DIMS;
        n_output_dims: u32_where -> u32, io_dims_ok, IO_DIMS;
        n_neurons: u32_where -> u32, neurons_ok, NEURONS;
        n_hidden_layers: u32_where -> u32, hidden_layers_ok, HIDDEN_LAYERS;
    }
    pub fn relu() -> Activation {
        Activation::ReLU
    }
    pub fn no_activation() -> OutputActivation {
        OutputActivation::None
    }
}

impl MlpConfig {
    /// A tiled network with ReLU hidden layers.
    pub fn new(
        n_input_dims: u32,
        n_output_dims: u32,
        n_neurons: u32,
        n_hidden_layers: u32,
        output_activation: OutputActivation,
    ) -> Self {
        Self {
            otype: MlpKind::FullyFusedMLP,
            n_input_dims,
            n_output_dims,
            n_neurons,
            n_hidden_layers,
            activation: Activation::ReLU,
            output_activation,
            weight_precision: StoragePrecision::F32,
        }
    }

    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(text)
    }

    pub fn from_value(v: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value(v)
    }

    /// Check the values (for configs built in code).
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        use checks::*;
        use config::check;
        check("n_neurons", self.n_neurons, neurons_ok, NEURONS)?;
        check("n_hidden_layers", self.n_hidden_layers, hidden_layers_ok, HIDDEN_LAYERS)?;
        check("n_input_dims", self.n_input_dims, io_dims_ok, IO_DIMS)?;
        check("n_output_dims", self.n_output_dims, io_dims_ok, IO_DIMS)
    }

    /// The JSON form (what [`MlpConfig::from_value`] reads back).
    pub fn to_value(&self) -> Value {
        let mut v = serde_json::json!({
            "otype": self.otype.name(),
            "n_input_dims": self.n_input_dims,
            "n_output_dims": self.n_output_dims,
            "n_neurons": self.n_neurons,
            "n_hidden_layers": self.n_hidden_layers,
            "activation": "ReLU",
            "output_activation": self.output_activation.name(),
        });
        // f32's JSON is what it was before the field existed.
        if !self.weight_precision.is_f32() {
            v["weight_precision"] = self.weight_precision.name().into();
        }
        v
    }

    /// Floats of parameters: `W I + (H - 1) W W + O W`.
    pub fn n_params(&self) -> usize {
        let (i, w, h, o) = self.dims();
        w * i + (h - 1) * w * w + o * w
    }

    /// Floats of training record per sample: `H W + O`.
    pub fn record_len(&self) -> usize {
        let (_, w, h, o) = self.dims();
        h * w + o
    }

    /// Forward flops per sample, counting a multiply-add as 2: `2 n_params`.
    pub fn forward_flops_per_row(&self) -> u64 {
        2 * self.n_params() as u64
    }

    /// (I, W, H, O).
    fn dims(&self) -> (usize, usize, usize, usize) {
        (
            self.n_input_dims as usize,
            self.n_neurons as usize,
            self.n_hidden_layers.max(1) as usize,
            self.n_output_dims as usize,
        )
    }

    /// `(out, in)` of each weight matrix.
    pub fn layer_shapes(&self) -> Vec<(usize, usize)> {
        let (i, w, h, o) = self.dims();
        (0..=h).map(|l| (if l == h { o } else { w }, if l == 0 { i } else { w })).collect()
    }

    /// The kernel build's override values.
    pub fn specialization(&self) -> Specialization {
        let mut s = BTreeMap::new();
        s.insert("IN_DIM".to_string(), f64::from(self.n_input_dims));
        s.insert("WIDTH".to_string(), f64::from(self.n_neurons));
        s.insert("HIDDEN_LAYERS".to_string(), f64::from(self.n_hidden_layers));
        s.insert("OUT_DIM".to_string(), f64::from(self.n_output_dims));
        s.insert("OUTPUT_ACTIVATION".to_string(), f64::from(self.output_activation.id()));
        s.insert("HALF_WEIGHTS".to_string(), f64::from(u32::from(!self.weight_precision.is_f32())));
        s
    }
}

impl From<MlpConfig> for Value {
    fn from(c: MlpConfig) -> Value {
        c.to_value()
    }
}

/// Weights as tiny-cuda-nn initialises them: each layer's matrix Xavier
/// (Glorot) uniform, `U(-s, s)` with `s = sqrt(6 / (fan_in + fan_out))`
/// (tiny-cuda-nn uses its padded widths for fan-in/out; this uses the real
/// ones), from a PCG64 stream seeded with `seed`. Deterministic per seed.
pub fn xavier_uniform(config: &MlpConfig, seed: u64) -> Vec<f32> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Vec::with_capacity(config.n_params());
    for (n_out, n_in) in config.layer_shapes() {
        let s = (6.0 / (n_in + n_out) as f64).sqrt() as f32;
        out.extend((0..n_out * n_in).map(|_| rng.random_range(-s..=s)));
    }
    out
}

/// How the backward combines the weight gradients of its tiles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightGradReduction {
    /// Each tile reduces its rows in registers, then one float atomic per
    /// weight per tile adds into the gradient buffer (contended).
    Atomic,
    /// At most this many workgroups, each with its own zeroed slice of a
    /// scratch buffer (uncontended atomics), then a second pass
    /// (`reduce_slices`) adds the slices into the gradients.
    Slices(u32),
    /// At most this many workgroups, each accumulating its tiles' weight
    /// gradients in workgroup memory and writing them at its end into its
    /// own slice, which `reduce_slices` adds in slice order: deterministic
    /// (except past a driver's loop limit, where more groups share the
    /// slices: see `Mlp::groups`) (the kernel's DW_IN_WORKGROUP shape: for devices whose float atomics
    /// are a compare-exchange loop and whose workgroups each run on one
    /// core; needs N_PARAMS vec4s of workgroup memory).
    Workgroup(u32),
    /// The split shape: the backward computes only the data gradients and
    /// writes every layer's deltas and inputs (rows of vec4s of four
    /// columns, `max_batch` rounded up to a tile); `weight_grad` then sums
    /// each weight over a slice of the batch's rows in registers, at most
    /// this many slices, which `reduce_slices` adds in slice order
    /// (deterministic). As tiny-cuda-nn, whose fused kernel computes the
    /// data gradients and whose weight gradients are separate GEMMs.
    Split(u32),
}

/// How the tiled kernels map a tile onto a workgroup's invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TileShape {
    /// WIDTH invocations, one output neuron (forward) or input (backward)
    /// each (`forward`, `backward`): the GPU shape.
    Lanes,
    /// WIDTH / 4 invocations of four neurons each (`forward_blocked`,
    /// `backward_blocked`): about four times fewer loads per multiply-add,
    /// for drivers where every load is a per-lane access dearer than the
    /// arithmetic (llvmpipe).
    Blocked,
    /// The blocked shape's work on tiles of 16 scalar rows
    /// (`forward_wide`, `backward_wide`), which LLVM's SLP vectoriser turns
    /// into 8- or 16-wide multiply-adds where the other shapes run 4-wide
    /// ones (PoCL). No split backward ([`WeightGradReduction::Split`]).
    Wide,
}

impl TileShape {
    /// A pass's shape from which of its optional kernels is built (none:
    /// the lanes kernel).
    fn built(blocked: bool, wide: bool) -> Self {
        match (blocked, wide) {
            (true, _) => TileShape::Blocked,
            (false, true) => TileShape::Wide,
            (false, false) => TileShape::Lanes,
        }
    }

    /// Measured (the `cpu_time` bench, 2^14 rows, CPU milliseconds per run):
    /// llvmpipe under Vulkan, `mlp forward w64 tiled` 1050 lanes / 525
    /// blocked, `mlp train w64 tiled` 3060 / 1090; PoCL, forward 9.5 / 12.5,
    /// train 35 / 38. So `Blocked` on Vulkan and wgpu CPU devices (llvmpipe).
    /// On PoCL `Wide` (wall ms per run, I=32 H=2 O=16, the same runs):
    /// `mlp forward w64` 3.92 lanes / 2.18 wide, w32 1.39 / 1.00, w128
    /// 11.9 / 6.7; `mlp train w64` 16.8 / 13.1 and 21.9 / 18.4 (the machine
    /// slower), w128 87.7 / 37.8. `Lanes` everywhere else, GPUs included
    /// (not measured on one).
    pub fn for_device(device: &dyn Device) -> Self {
        let info = device.info();
        let cpu = info.device_type == yamata_compute::DeviceType::Cpu;
        match info.backend {
            yamata_compute::BackendKind::Vulkan | yamata_compute::BackendKind::Wgpu if cpu => TileShape::Blocked,
            yamata_compute::BackendKind::OpenCl if cpu => TileShape::Wide,
            _ => TileShape::Lanes,
        }
    }
}

/// Workgroups of [`WeightGradReduction::Workgroup`] on a CPU device. Measured
/// (the `cpu_time` bench, `mlp train w64 tiled`, 2^14 rows, PoCL on 2 cores):
/// 2, 8 and 32 groups within 2% of each other (42.0-42.9 ms of CPU per run),
/// 128 groups 18% slower (the zeroing and the flush of every group's
/// gradients); 16 leaves slack for more cores. Against [`DEFAULT_REDUCTION`]
/// (one CAS-loop atomic per weight per tile) the same run took 61-63 ms.
pub const CPU_WORKGROUPS: u32 = 16;

/// Row slices of [`WeightGradReduction::Split`] (at most; a batch gets one
/// per 16 rows below that), for invocations enough to fill a GPU: the
/// density MLP (I=32 W=64 H=1 O=16) has 96 weight blocks, so 3072. On PoCL (`cpu_time`, `mlp train w64 tiled`,
/// 2^14 rows) 32 and 64 slices ran the same (69-71 ms CPU).
pub const SPLIT_SLICES: u32 = 32;

impl WeightGradReduction {
    /// The reduction a device gets by default: [`WeightGradReduction::Workgroup`]
    /// on CPU devices whose float atomics are emulated (PoCL) when the
    /// network's gradients fit their workgroup memory, else [`DEFAULT_REDUCTION`].
    pub fn for_device(device: &dyn Device, config: &MlpConfig) -> Self {
        let info = device.info();
        let mode = WeightGradReduction::Workgroup(CPU_WORKGROUPS);
        let cpu = info.device_type == yamata_compute::DeviceType::Cpu;
        let emulated = device.float_atomics() == yamata_compute::FloatAtomics::Emulated;
        let fits = backward_shared_bytes(config, mode) <= info.caps.shared_memory_bytes;
        if cpu && emulated && fits && config.otype == MlpKind::FullyFusedMLP {
            mode
        } else {
            DEFAULT_REDUCTION
        }
    }
}

/// The backward's candidates for the autotune: (name, shape, reduction).
fn backward_candidates(device: &dyn Device, config: &MlpConfig) -> Vec<(&'static str, TileShape, WeightGradReduction)> {
    let workgroup = WeightGradReduction::Workgroup(CPU_WORKGROUPS);
    let fits = backward_shared_bytes(config, workgroup) <= device.info().caps.shared_memory_bytes;
    let mut out = vec![
        ("lanes/atomic", TileShape::Lanes, DEFAULT_REDUCTION),
        ("blocked/atomic", TileShape::Blocked, DEFAULT_REDUCTION),
        ("wide/atomic", TileShape::Wide, DEFAULT_REDUCTION),
    ];
    // The split shape lost on both CPU drivers in alternating A/B runs
    // (docs/design.md, "The split backward"), and the autotune (then a best
    // of 3 per candidate, not interleaved) on a busy 2-core machine picked
    // it anyway once (colour net: 3.2 ms timed, slower than the fused shape
    // in training), so it is a
    // candidate only where it was not measured: GPUs.
    if device.info().device_type != yamata_compute::DeviceType::Cpu {
        let split = WeightGradReduction::Split(SPLIT_SLICES);
        out.push(("lanes/split", TileShape::Lanes, split));
        out.push(("blocked/split", TileShape::Blocked, split));
    }
    if fits {
        out.push(("lanes/workgroup", TileShape::Lanes, workgroup));
        out.push(("blocked/workgroup", TileShape::Blocked, workgroup));
        out.push(("wide/workgroup", TileShape::Wide, workgroup));
    }
    out
}

const FORWARD_CANDIDATES: [(&str, TileShape); 3] =
    [("lanes", TileShape::Lanes), ("blocked", TileShape::Blocked), ("wide", TileShape::Wide)];

/// Rows the autotune times a candidate on (at most the network's batch).
pub const TUNE_ROWS: u32 = 4096;

/// The cache key of a network's choice for `pass`: the pass and the shape.
pub fn tune_key(pass: &str, config: &MlpConfig) -> String {
    let half = if config.weight_precision.is_f32() { "" } else { " f16" };
    format!(
        "mlp {pass} I={} W={} H={} O={} {}{half}",
        config.n_input_dims,
        config.n_neurons,
        config.n_hidden_layers,
        config.n_output_dims,
        config.output_activation.name()
    )
}

/// The variant [`Mlp::new`] builds: the device's defaults, or (autotune on,
/// the tiled kernels, a device with variants: not the reference cpu
/// backend, whose kernels are one Rust implementation) the cached choices,
/// timing every candidate of a pass when there is none: the training
/// forward's shape, then the backward's shape and reduction.
fn tuned_variant(device: &dyn Device, config: &MlpConfig, max_batch: u32) -> Result<MlpVariant> {
    let defaults = MlpVariant::for_device(device, config);
    let info = device.info();
    if !autotune::enabled() || config.otype != MlpKind::FullyFusedMLP || info.backend == yamata_compute::BackendKind::Cpu {
        return Ok(defaults);
    }
    let rows = TUNE_ROWS.min(max_batch.max(1));
    let workload = format!("{rows} rows");
    let mut timers: Vec<Option<PassTimer>> = (0..FORWARD_CANDIDATES.len()).map(|_| None).collect();
    let forward = autotune::tune(info, &tune_key("forward", config), &FORWARD_CANDIDATES, &workload, |i, &f| {
        PassTimer::run(&mut timers[i], device, config, rows, MlpVariant { forward: f, ..defaults }, Pass::Forward)
    })
    .unwrap_or(defaults.forward);
    let backward = backward_candidates(device, config);
    let named: Vec<(&str, (TileShape, WeightGradReduction))> = backward.iter().map(|&(n, b, r)| (n, (b, r))).collect();
    let mut timers: Vec<Option<PassTimer>> = (0..named.len()).map(|_| None).collect();
    let (b, reduction) = autotune::tune(info, &tune_key("backward", config), &named, &workload, |i, &(b, r)| {
        let variant = MlpVariant { forward, backward: b, reduction: r };
        PassTimer::run(&mut timers[i], device, config, rows, variant, Pass::Backward)
    })
    .unwrap_or((defaults.backward, defaults.reduction));
    Ok(MlpVariant { forward, backward: b, reduction })
}

/// What a [`PassTimer`] times.
#[derive(Clone, Copy)]
enum Pass {
    /// The training forward (with the record).
    Forward,
    /// The backward with dL/dx (after an untimed training forward).
    Backward,
}

/// One candidate of the autotune, set up once: an MLP of the variant on
/// `rows` rows with its inputs and output gradients (a fixed pattern in
/// [-1, 1]), after one training forward (the backward's record).
struct PassTimer {
    mlp: Mlp,
    pass: Pass,
    rows: u32,
    x: TypedBuffer<f32>,
    dy: TypedBuffer<f32>,
    y: TypedBuffer<f32>,
    dx: TypedBuffer<f32>,
}

impl PassTimer {
    fn new(device: &dyn Device, config: &MlpConfig, rows: u32, variant: MlpVariant, pass: Pass) -> Result<Self> {
        let mlp = Mlp::with_variant(device, config, rows, variant)?;
        mlp.init(device, 1)?;
        let n = rows as usize;
        let pattern = |len: usize, phase: f32| (0..len).map(|i| (i as f32 * 0.618 + phase).sin()).collect::<Vec<f32>>();
        let t = Self {
            x: TypedBuffer::from_slice(device, &pattern(n * config.n_input_dims as usize, 0.0))?,
            dy: TypedBuffer::from_slice(device, &pattern(n * config.n_output_dims as usize, 1.0))?,
            y: TypedBuffer::<f32>::new(device, n * config.n_output_dims as usize)?,
            dx: TypedBuffer::<f32>::new(device, n * config.n_input_dims as usize)?,
            mlp,
            pass,
            rows,
        };
        let mut forward = Recording::new();
        t.mlp.record_forward(&mut forward, device, t.x.buffer(), rows, t.y.buffer())?;
        forward.submit(device, Default::default())?;
        Ok(t)
    }

    /// Wall milliseconds of one run of the pass (the submission), the timer
    /// in `slot` made on the first call.
    fn run(slot: &mut Option<Self>, device: &dyn Device, config: &MlpConfig, rows: u32, variant: MlpVariant, pass: Pass) -> Result<f64> {
        let t = match slot {
            Some(t) => t,
            None => slot.insert(Self::new(device, config, rows, variant, pass)?),
        };
        let mut rec = Recording::new();
        match t.pass {
            Pass::Forward => t.mlp.record_forward(&mut rec, device, t.x.buffer(), t.rows, t.y.buffer())?,
            Pass::Backward => {
                t.mlp.record_zero_grads(&mut rec);
                t.mlp.record_backward(&mut rec, device, t.x.buffer(), t.rows, t.dy.buffer(), Some(t.dx.buffer()))?
            }
        }
        let start = std::time::Instant::now();
        rec.submit(device, Default::default())?;
        Ok(start.elapsed().as_secs_f64() * 1e3)
    }
}

/// Workgroup memory the tiled backward uses, in bytes (its widest shape's):
/// three tiles of activations (`4 MAX_DIM` vec4s each) and, for
/// [`WeightGradReduction::Workgroup`], every weight's gradient (a vec4 each)
/// and, where the wide backward forms them in 16-weight blocks, its
/// row-major copy of the input tile (16 rows of `MAX_DIM` rounded up to 16
/// floats) and its float per weight. `blocks16` below restates the gate of
/// `WB_DW_BLOCKS16` in kernels/mlp.wgsl (the host cannot read an override's
/// value): keep the two alike.
pub fn backward_shared_bytes(config: &MlpConfig, reduction: WeightGradReduction) -> u64 {
    let max_dim = config.n_input_dims.max(config.n_neurons).max(config.n_output_dims) as u64;
    let tiles = 3 * 4 * max_dim * 16;
    let workgroup = matches!(reduction, WeightGradReduction::Workgroup(_));
    // A vec4 per weight (the four row quads' partial sums).
    let dw = if workgroup { config.n_params() as u64 } else { 1 };
    let blocks16 = workgroup && config.n_input_dims % 16 == 0 && config.n_neurons % 16 == 0 && config.n_neurons >= 64;
    // Unused, each is the WGSL's `max(1u, ...)`: one 16-float element.
    let (by_row, dw16) = if blocks16 { (16 * max_dim.next_multiple_of(16), dw) } else { (16, 16) };
    tiles + 16 * dw + 4 * (by_row + dw16)
}

/// The default between `Atomic` and `Slices` (where
/// [`WeightGradReduction::for_device`] does not pick `Workgroup`). Measured
/// (the MLP criterion bench as of commit a767fb8, width 64, 2^16 rows,
/// training step, 64 slices) on this project's CPU machine: PoCL 7.65e4
/// rows/s atomic vs 7.01e4 slices, lavapipe (Vulkan) 2.18e4 vs 2.08e4, wgpu
/// on lavapipe 1.45e4 vs 1.52e4 (within run-to-run noise), cpu 4.20e4 vs
/// 3.89e4: `Atomic` everywhere measured. Not measured on a GPU, where
/// contention on the atomics could change the answer.
pub const DEFAULT_REDUCTION: WeightGradReduction = WeightGradReduction::Atomic;

type Result<T> = std::result::Result<T, ModelError>;

/// The forward and backward entry points an [`MlpKind`] runs: the tiled
/// ones or their naive baselines (same bindings, so one binding struct is
/// filled in and converted).
enum Passes {
    Fused {
        forward: TypedKernel<Forward<'static>>,
        backward: TypedKernel<Backward<'static>>,
        /// Built when [`MlpVariant::forward`] is [`TileShape::Blocked`].
        forward_blocked: Option<TypedKernel<ForwardBlocked<'static>>>,
        /// Built when [`MlpVariant::backward`] is [`TileShape::Blocked`].
        backward_blocked: Option<TypedKernel<BackwardBlocked<'static>>>,
        /// Built when [`MlpVariant::forward`] is [`TileShape::Wide`].
        forward_wide: Option<TypedKernel<ForwardWide<'static>>>,
        /// Built when [`MlpVariant::backward`] is [`TileShape::Wide`].
        backward_wide: Option<TypedKernel<BackwardWide<'static>>>,
    },
    Naive { forward: TypedKernel<ForwardNaive<'static>>, backward: TypedKernel<BackwardNaive<'static>> },
}

/// Which of the tiled kernels' variants a network runs; the forward's and
/// the backward's shapes are chosen apart (the naive kernels ignore them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MlpVariant {
    pub forward: TileShape,
    pub backward: TileShape,
    pub reduction: WeightGradReduction,
}

impl MlpVariant {
    /// Both passes in `shape`.
    pub fn uniform(shape: TileShape, reduction: WeightGradReduction) -> Self {
        Self { forward: shape, backward: shape, reduction }
    }
    /// The device's defaults without tuning.
    pub fn for_device(device: &dyn Device, config: &MlpConfig) -> Self {
        Self::uniform(TileShape::for_device(device), WeightGradReduction::for_device(device, config))
    }
}

/// The backward's bindings without the split shape's records (the naive
/// backward binds none).
fn without_split(b: Backward<'_>) -> BackwardNaive<'_> {
    BackwardNaive {
        bw_input: b.bw_input,
        bw_weights: b.bw_weights,
        bw_record: b.bw_record,
        bw_d_output: b.bw_d_output,
        bw_d_weights: b.bw_d_weights,
        bw_d_input: b.bw_d_input,
    }
}

/// The backward's overrides: the network's and the reduction's shape.
fn backward_spec(config: &MlpConfig, reduction: WeightGradReduction) -> Specialization {
    let mut spec = config.specialization();
    let workgroup = matches!(reduction, WeightGradReduction::Workgroup(_));
    let split = matches!(reduction, WeightGradReduction::Split(_));
    spec.insert("DW_IN_WORKGROUP".to_string(), f64::from(u32::from(workgroup)));
    spec.insert("STORE_DELTAS".to_string(), f64::from(u32::from(split)));
    spec
}

impl Passes {
    fn new(device: &dyn Device, kind: MlpKind, spec: &Specialization) -> Result<Self> {
        Ok(match kind {
            MlpKind::FullyFusedMLP => {
                Passes::Fused {
                    forward: Forward::kernel(device, spec)?,
                    backward: Backward::kernel(device, spec)?,
                    forward_blocked: None,
                    backward_blocked: None,
                    forward_wide: None,
                    backward_wide: None,
                }
            }
            MlpKind::NaiveMLP => {
                Passes::Naive { forward: ForwardNaive::kernel(device, spec)?, backward: BackwardNaive::kernel(device, spec)? }
            }
        })
    }

    /// The backward built again with `spec` (another reduction).
    fn rebuild_backward(&mut self, device: &dyn Device, spec: &Specialization) -> Result<()> {
        match self {
            Passes::Fused { backward, backward_blocked, backward_wide, .. } => {
                *backward = Backward::kernel(device, spec)?;
                if let Some(b) = backward_blocked {
                    *b = BackwardBlocked::kernel(device, spec)?;
                }
                if let Some(w) = backward_wide {
                    *w = BackwardWide::kernel(device, spec)?;
                }
            }
            Passes::Naive { backward, .. } => *backward = BackwardNaive::kernel(device, spec)?,
        }
        Ok(())
    }

    /// Build (or drop) the blocked kernels; the naive kernels have one shape.
    fn set_shapes(
        &mut self,
        device: &dyn Device,
        forward: TileShape,
        backward: TileShape,
        spec: &Specialization,
        backward_spec: &Specialization,
    ) -> Result<()> {
        if let Passes::Fused { forward_blocked, backward_blocked, forward_wide, backward_wide, .. } = self {
            *forward_blocked = match forward {
                TileShape::Blocked => Some(ForwardBlocked::kernel(device, spec)?),
                TileShape::Lanes | TileShape::Wide => None,
            };
            *forward_wide = match forward {
                TileShape::Wide => Some(ForwardWide::kernel(device, spec)?),
                TileShape::Lanes | TileShape::Blocked => None,
            };
            *backward_blocked = match backward {
                TileShape::Blocked => Some(BackwardBlocked::kernel(device, backward_spec)?),
                TileShape::Lanes | TileShape::Wide => None,
            };
            *backward_wide = match backward {
                TileShape::Wide => Some(BackwardWide::kernel(device, backward_spec)?),
                TileShape::Lanes | TileShape::Blocked => None,
            };
        }
        Ok(())
    }

    fn forward<'a>(&'a self, rec: &mut Recording<'a>, bindings: Forward<'a>, params: &MlpParams, groups: u32) {
        match self {
            Passes::Fused { forward_blocked: Some(b), .. } => b.dispatch(rec, &ForwardBlocked::from(bindings), params, [groups, 1, 1]),
            Passes::Fused { forward_wide: Some(w), .. } => {
                let b = ForwardWide {
                    fw_input: bindings.fw_input,
                    fw_weights: bindings.fw_weights,
                    fw_output: bindings.fw_output,
                    fw_record_rows: ArrayView::<Rows16>::assume(bindings.fw_record.buffer()),
                };
                w.dispatch(rec, &b, params, [groups, 1, 1])
            }
            Passes::Fused { forward, .. } => forward.dispatch(rec, &bindings, params, [groups, 1, 1]),
            Passes::Naive { forward, .. } => forward.dispatch(rec, &ForwardNaive::from(bindings), params, [groups, 1, 1]),
        }
    }

    fn backward<'a>(&'a self, rec: &mut Recording<'a>, bindings: Backward<'a>, params: &MlpParams, groups: u32) {
        match self {
            Passes::Fused { backward_blocked: Some(b), .. } => b.dispatch(rec, &BackwardBlocked::from(bindings), params, [groups, 1, 1]),
            Passes::Fused { backward_wide: Some(w), .. } => {
                let b = BackwardWide {
                    bw_input: bindings.bw_input,
                    bw_weights: bindings.bw_weights,
                    bw_record_rows: ArrayView::<Rows16>::assume(bindings.bw_record.buffer()),
                    bw_d_output: bindings.bw_d_output,
                    bw_d_weights: bindings.bw_d_weights,
                    bw_d_input: bindings.bw_d_input,
                };
                w.dispatch(rec, &b, params, [groups, 1, 1])
            }
            Passes::Fused { backward, .. } => backward.dispatch(rec, &bindings, params, [groups, 1, 1]),
            Passes::Naive { backward, .. } => backward.dispatch(rec, &without_split(bindings), params, [groups, 1, 1]),
        }
    }
}

/// A network on one device: its kernels, parameters, gradients and the
/// training record for up to `max_batch` samples.
pub struct Mlp {
    config: MlpConfig,
    max_batch: u32,
    passes: Passes,
    reduce: TypedKernel<ReduceSlices<'static>>,
    params: TypedBuffer<f32>,
    grads: TypedBuffer<f32>,
    record: TypedBuffer<f32>,
    /// Bound as dL/dx when none is asked for (never written).
    unused_d_input: TypedBuffer<f32>,
    /// Bound as the split records outside the split shape (never written).
    unused_quads: [TypedBuffer<ColumnQuad>; 2],
    reduction: WeightGradReduction,
    slices: Option<TypedBuffer<f32>>,
    /// [`WeightGradReduction::Split`]: the delta and activation records,
    /// and their pass.
    split: Option<Split>,
    max_groups: Option<u32>,
    /// `weight_precision: f16`: the weights as binary16 pairs.
    half: Option<HalfCopy>,
}

/// vec4s per row of the split shape's activation and delta records: x
/// (padded to 4 columns) then a_1..a_H; d_1..d_{H+1} (the last padded to 4).
fn split_row_quads(c: &MlpConfig) -> (usize, usize) {
    let hidden = (c.n_hidden_layers * c.n_neurons) as usize;
    ((c.n_input_dims as usize).div_ceil(4) + hidden / 4, hidden / 4 + (c.n_output_dims as usize).div_ceil(4))
}

/// The split shape's records and its weight-gradient pass.
struct Split {
    deltas: TypedBuffer<ColumnQuad>,
    acts: TypedBuffer<ColumnQuad>,
    weight_grad: TypedKernel<WeightGrad<'static>>,
}

/// `buffer` must hold `n` rows of `width` floats.
fn check_rows(buffer_name: &'static str, buffer: &Buffer, n: u32, width: u32) -> Result<()> {
    let floats = u64::from(n) * u64::from(width);
    check_floats(Component::Mlp, buffer_name, buffer.size(), floats, || format!("{n} rows x {width} floats"))
}

impl Mlp {
    /// Build the kernels and allocate (zeroed parameters and gradients; call
    /// [`Mlp::init`] or [`Mlp::set_params`]).
    ///
    /// The tile shape and the weight-gradient reduction are the device's
    /// tuned ones when [`autotune`] is on, else [`TileShape::for_device`] and
    /// [`WeightGradReduction::for_device`].
    pub fn new(device: &dyn Device, config: &MlpConfig, max_batch: u32) -> Result<Self> {
        config.validate().map_err(ModelError::config(Component::Mlp))?;
        let variant = tuned_variant(device, config, max_batch)?;
        Self::with_variant(device, config, max_batch, variant)
    }

    /// [`Mlp::new`] with the variant given (no tuning).
    pub fn with_variant(
        device: &dyn Device,
        config: &MlpConfig,
        max_batch: u32,
        variant: MlpVariant,
    ) -> Result<Self> {
        config.validate().map_err(ModelError::config(Component::Mlp))?;
        let spec = config.specialization();
        let n_params = config.n_params();
        Self {
            config: *config,
            max_batch,
            passes: Passes::new(device, config.otype, &spec)?,
            reduce: ReduceSlices::kernel(device, &spec)?,
            params: TypedBuffer::zeroed(device, n_params)?,
            grads: TypedBuffer::zeroed(device, n_params)?,
            record: TypedBuffer::new(device, max_batch.div_ceil(TILE_ROWS) as usize * TILE_ROWS as usize * config.record_len())?,
            unused_d_input: TypedBuffer::new(device, 1)?,
            unused_quads: [TypedBuffer::new(device, 1)?, TypedBuffer::new(device, 1)?],
            reduction: WeightGradReduction::Atomic,
            slices: None,
            split: None,
            max_groups: None,
            half: HalfCopy::for_precision(device, Component::Mlp, config.weight_precision, n_params)?,
        }
        .with(device, variant)
    }

    fn with(mut self, device: &dyn Device, variant: MlpVariant) -> Result<Self> {
        self.set_weight_grad_reduction(device, variant.reduction)?;
        self.set_shapes(device, variant.forward, variant.backward)?;
        Ok(self)
    }

    /// The variant the network runs.
    pub fn variant(&self) -> MlpVariant {
        let (forward, backward) = match &self.passes {
            Passes::Fused { forward_blocked, backward_blocked, forward_wide, backward_wide, .. } => (
                TileShape::built(forward_blocked.is_some(), forward_wide.is_some()),
                TileShape::built(backward_blocked.is_some(), backward_wide.is_some()),
            ),
            Passes::Naive { .. } => (TileShape::Lanes, TileShape::Lanes),
        };
        MlpVariant { forward, backward, reduction: self.reduction }
    }

    /// Choose the tiled kernels' shapes (builds the blocked or wide ones when asked;
    /// the naive kernels ignore them).
    pub fn set_shapes(&mut self, device: &dyn Device, forward: TileShape, backward: TileShape) -> Result<()> {
        if backward == TileShape::Wide && matches!(self.reduction, WeightGradReduction::Split(_)) {
            return Err(ModelError::NoShapeKernel { shape: "wide", pass: "split backward" });
        }
        let spec = self.config.specialization();
        self.passes.set_shapes(device, forward, backward, &spec, &backward_spec(&self.config, self.reduction))
    }

    pub fn config(&self) -> &MlpConfig {
        &self.config
    }
    pub fn max_batch(&self) -> u32 {
        self.max_batch
    }
    pub fn n_params(&self) -> usize {
        self.config.n_params()
    }
    /// Floats of training record per sample.
    pub fn record_len(&self) -> usize {
        self.config.record_len()
    }
    /// The parameters (for the optimizer), layout in the module docs.
    pub fn params_buffer(&self) -> &Buffer {
        self.params.buffer()
    }
    /// dL/dparameters, same layout (the backward adds into it).
    pub fn grads_buffer(&self) -> &Buffer {
        self.grads.buffer()
    }
    /// The training record of the last [`Mlp::record_forward`], in tiles of
    /// [`TILE_ROWS`] samples, each column-major: column c of sample s at
    /// `(s / 16) 16 R + 16 c + s % 16` (R = [`Mlp::record_len`]);
    /// [`Mlp::read_record`] gives it row-major.
    pub fn record_buffer(&self) -> &Buffer {
        self.record.buffer()
    }
    /// The first `n` samples' training record, row-major (`n` x
    /// [`Mlp::record_len`]), read back from the device.
    pub fn read_record(&self, device: &dyn Device, n: usize) -> Result<Vec<f32>> {
        self.check_batch(u32::try_from(n).unwrap_or(u32::MAX))?;
        let width = self.record_len();
        let tile = TILE_ROWS as usize;
        let floats = n.div_ceil(tile) * tile * width;
        if floats == 0 {
            return Ok(Vec::new());
        }
        let mut bytes = vec![0u8; 4 * floats];
        device.read(self.record.buffer(), 0, &mut bytes)?;
        let tiled: &[f32] = bytemuck::cast_slice(&bytes);
        let mut out = vec![0.0; n * width];
        for (s, row) in out.chunks_mut(width).enumerate() {
            let block = &tiled[s / tile * tile * width..];
            for (c, v) in row.iter_mut().enumerate() {
                *v = block[c * tile + s % tile];
            }
        }
        Ok(out)
    }
    pub fn weight_grad_reduction(&self) -> WeightGradReduction {
        self.reduction
    }

    /// Choose how the backward combines weight gradients (allocates the
    /// slices for [`WeightGradReduction::Slices`]).
    pub fn set_weight_grad_reduction(&mut self, device: &dyn Device, mode: WeightGradReduction) -> Result<()> {
        if matches!(mode, WeightGradReduction::Split(_)) && self.variant().backward == TileShape::Wide {
            return Err(ModelError::NoShapeKernel { shape: "wide", pass: "split backward" });
        }
        self.slices = match mode {
            WeightGradReduction::Atomic => None,
            WeightGradReduction::Slices(0) | WeightGradReduction::Workgroup(0) | WeightGradReduction::Split(0) => {
                return Err(ModelError::NoSlices)
            }
            WeightGradReduction::Slices(s) | WeightGradReduction::Split(s) => {
                Some(TypedBuffer::new(device, s as usize * self.n_params())?)
            }
            // Each group's sums into its own slice, added in slice order by
            // the second pass: the gradients do not depend on which group
            // finishes first, so a step is the same bits on every run
            // (unless a loop limit makes groups share slices).
            WeightGradReduction::Workgroup(g) => Some(TypedBuffer::new(device, g as usize * self.n_params())?),
        };
        self.split = match mode {
            WeightGradReduction::Split(_) if self.config.otype == MlpKind::FullyFusedMLP => {
                // Rows of vec4s (kernels/mlp.wgsl, `bw_deltas`), the batch
                // rounded up to tiles.
                let rows = (self.max_batch.div_ceil(TILE_ROWS) * TILE_ROWS).max(1) as usize;
                let (act4, delta4) = split_row_quads(&self.config);
                Some(Split {
                    deltas: TypedBuffer::new(device, rows * delta4)?,
                    acts: TypedBuffer::new(device, rows * act4)?,
                    weight_grad: WeightGrad::kernel(device, &self.config.specialization())?,
                })
            }
            _ => None,
        };
        // The backward's shape follows the reduction (a kernel build; cached).
        let workgroup = matches!(mode, WeightGradReduction::Workgroup(_));
        let respecialised = |m: WeightGradReduction| matches!(m, WeightGradReduction::Workgroup(_) | WeightGradReduction::Split(_));
        if respecialised(mode) || respecialised(self.reduction) {
            let need = backward_shared_bytes(&self.config, mode);
            let have = device.info().caps.shared_memory_bytes;
            if workgroup && need > have {
                return Err(ModelError::Device(yamata_compute::Error::InvalidLaunch {
                    kernel: "mlp::backward".into(),
                    reason: format!("weight gradients in workgroup memory need {need} bytes, the device has {have}"),
                }));
            }
            self.passes.rebuild_backward(device, &backward_spec(&self.config, mode))?;
        }
        self.reduction = mode;
        Ok(())
    }

    /// Cap the workgroups of every dispatch (`None`: as many as cover the
    /// batch, up to the device's limit). The kernels loop over the grid, so
    /// results do not depend on it; tests use it to exercise that loop.
    /// Under a driver's loop limit a dispatch still gets the groups that
    /// keep its loops under it (see `groups`), past the cap.
    pub fn set_max_workgroups(&mut self, cap: Option<u32>) {
        self.max_groups = cap.map(|c| c.max(1));
    }

    /// Initialise the parameters ([`xavier_uniform`] with `seed`).
    pub fn init(&self, device: &dyn Device, seed: u64) -> Result<()> {
        self.set_params(device, &xavier_uniform(&self.config, seed))
    }

    pub fn set_params(&self, device: &dyn Device, params: &[f32]) -> Result<()> {
        if params.len() != self.n_params() {
            return Err(ModelError::ParamCount { component: Component::Mlp, got: params.len(), want: self.n_params() });
        }
        self.params.write(device, params)?;
        match &self.half {
            Some(h) => h.refresh(device, &self.params),
            None => Ok(()),
        }
    }

    /// The weights as binary16 pairs (`ceil(n_params / 2)` u32), which the
    /// kernels read, with `weight_precision: f16`; `None` with f32.
    pub fn half_params(&self) -> Option<&Buffer> {
        self.half.as_ref().map(|h| h.pairs().buffer())
    }

    /// Record refreshing the f16 copy from the f32 weights (nothing with
    /// f32): after anything but the optimizer that writes
    /// [`Self::params_buffer`] on the device.
    pub fn record_refresh_half<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device) {
        if let Some(h) = &self.half {
            h.record_refresh(rec, device, &self.params);
        }
    }

    /// What the kernels read as the weights: the f16 pairs, or the f32s' bits.
    fn weight_words(&self) -> &dyn ArrayOf<u32> {
        match &self.half {
            Some(h) => h.pairs(),
            None => ArrayView::assume(self.params.buffer()),
        }
    }

    pub fn params(&self, device: &dyn Device) -> Result<Vec<f32>> {
        Ok(self.params.read(device)?)
    }

    pub fn grads(&self, device: &dyn Device) -> Result<Vec<f32>> {
        Ok(self.grads.read(device)?)
    }

    /// Record clearing the weight gradients.
    pub fn record_zero_grads<'a>(&'a self, rec: &mut Recording<'a>) {
        rec.fill(self.grads.buffer(), 0);
    }

    /// Workgroups for `n` samples, at most `cap` (before the device limit),
    /// and at least as many as keep every invocation's loops under the
    /// driver's loop limit ([`yamata_compute::DeviceInfo::max_loop_iterations`]):
    /// the kernels grid-stride, so a capped grid (the reductions' 16
    /// groups, [`Self::set_max_workgroups`]) loops over more tiles per
    /// invocation, and llvmpipe ends those loops early without a word
    /// (measured: `Slices(16)` at 2^18 rows, 1024 tiles a group, summed a
    /// prefix; 2^17 was right). Past the cap only there.
    fn groups(&self, device: &dyn Device, n: u32, cap: Option<u32>) -> Result<u32> {
        // Samples a workgroup covers at a time; what one invocation loops
        // over (tiles, or samples) and how many of those a workgroup takes
        // at a time; its loop iterations per unit and once per launch.
        let (per_group, units, per_step, (per_unit, fixed)) = match self.config.otype {
            MlpKind::FullyFusedMLP => (TILE_ROWS, n.div_ceil(TILE_ROWS), 1, self.tile_loop_iterations()),
            MlpKind::NaiveMLP => (NAIVE_WORKGROUP_SIZE, n, NAIVE_WORKGROUP_SIZE, (self.sample_loop_iterations(), 0)),
        };
        let info = device.info();
        let limit = info.caps.max_workgroups[0];
        let cap = [cap, self.max_groups].into_iter().flatten().fold(limit, u32::min);
        let groups = groups_for(u64::from(n), per_group, cap);
        let Some(max_loops) = info.max_loop_iterations().filter(|_| units > 0) else { return Ok(groups) };
        let refused = |need: u64| ModelError::LoopLimit {
            component: Component::Mlp,
            variant: match self.config.otype {
                MlpKind::FullyFusedMLP => "tiled kernels",
                MlpKind::NaiveMLP => "naive kernels",
            },
            n,
            need,
            limit: max_loops,
            driver: info.name.clone(),
        };
        // Refused, never truncated: one tile or sample alone passes the limit,
        let per_invocation = max_loops.saturating_sub(fixed) / per_unit.max(1);
        if per_invocation == 0 {
            return Err(refused(per_unit.saturating_add(fixed)));
        }
        // or even the widest grid leaves an invocation too many of them.
        let need = u64::from(units).div_ceil(per_invocation * u64::from(per_step));
        if need > u64::from(limit) {
            let widest = u64::from(units).div_ceil(u64::from(limit) * u64::from(per_step));
            return Err(refused(per_unit.saturating_mul(widest).saturating_add(fixed)));
        }
        Ok(groups.max(need as u32))
    }

    /// Loop iterations one invocation of the tiled kernels runs per tile,
    /// and once per launch (the `Workgroup` reduction's zeroing and flush
    /// of its gradients, 0 with another reduction): an upper bound over the three shapes and both passes,
    /// counted from the loops of kernels/mlp.wgsl with at least WIDTH / 4
    /// lanes (the blocked shape's), none of them unrolled: per tile the
    /// tile and layer loops, the tile loads (dim x 4 quads over the lanes),
    /// the forward's outputs x inputs (ceil(n_out / W) (n_in + 1)) and the
    /// backward's inputs x outputs, twice (weight gradients and deltas:
    /// 2 ceil(n_in / W) (n_out + 1)).
    fn tile_loop_iterations(&self) -> (u64, u64) {
        let width = u64::from(self.config.n_neurons).max(1);
        let loads = |dims: usize| dims as u64 * 16 / width + 1;
        let (i, o) = (self.config.n_input_dims as usize, self.config.n_output_dims as usize);
        let per_tile = 2 + loads(i) + loads(o)
            + self
                .config
                .layer_shapes()
                .iter()
                .map(|&(n_out, n_in)| {
                    let (n_in, n_out) = (n_in as u64, n_out as u64);
                    // The layer loop, the activation load, the split records.
                    1 + loads(n_in as usize) + loads(n_in as usize + n_out as usize + 8) + 1
                        + n_out.div_ceil(width) * (n_in + 1)
                        + 2 * n_in.div_ceil(width) * (n_out + 1)
                })
                .sum::<u64>();
        // Only the Workgroup reduction zeroes and flushes its gradients.
        let fixed = match self.reduction {
            WeightGradReduction::Workgroup(_) => 2 * (self.n_params() as u64 * 4 / width + 1),
            _ => 0,
        };
        (per_tile, fixed)
    }

    /// Loop iterations of the naive kernels per sample, the larger pass's:
    /// the forward visits every weight once, the backward twice (weight
    /// gradient and W^T d), plus each layer's input and output loops
    /// (kernels/mlp.wgsl). W = 128 with H = 2 is ~47k; H = 3 passes
    /// llvmpipe's 65535 and is refused there.
    fn sample_loop_iterations(&self) -> u64 {
        let (i, o) = (self.config.n_input_dims as u64, self.config.n_output_dims as u64);
        let layers = self.config.layer_shapes().into_iter().map(|(n_out, n_in)| {
            let (n_out, n_in) = (n_out as u64, n_in as u64);
            2 * (n_in + 1) * (n_out + 1) + n_in + n_out + 2
        });
        2 + i + o + layers.sum::<u64>()
    }

    fn check_io(&self, input: &Buffer, n: u32, output: &Buffer, output_what: &'static str) -> Result<()> {
        check_rows("input", input, n, self.config.n_input_dims)?;
        check_rows(output_what, output, n, self.config.n_output_dims)
    }

    fn check_batch(&self, n: u32) -> Result<()> {
        if n > self.max_batch {
            return Err(ModelError::BatchTooLarge { component: Component::Mlp, n, max: self.max_batch });
        }
        Ok(())
    }

    fn record_forward_pass<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        input: &'a Buffer,
        n: u32,
        output: &'a Buffer,
        store: bool,
    ) -> Result<()> {
        self.check_io(input, n, output, "output")?;
        let params = MlpParams { n_rows: n, store_activations: u32::from(store), ..Default::default() };
        let groups = self.groups(device, n, None)?;
        let bindings = Forward {
            fw_input: ArrayView::assume(input),
            fw_weights: self.weight_words(),
            fw_output: ArrayView::assume(output),
            fw_record: &self.record,
        };
        self.passes.forward(rec, bindings, &params, groups);
        Ok(())
    }

    /// Record the inference forward: `output` (n x O) from `input` (n x I).
    /// Any batch size; the training record is not touched.
    pub fn record_inference<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        input: &'a Buffer,
        n: u32,
        output: &'a Buffer,
    ) -> Result<()> {
        self.record_forward_pass(rec, device, input, n, output, false)
    }

    /// Record the training forward: `output` as inference, and the training
    /// record the backward reads (`n <= max_batch`).
    pub fn record_forward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        input: &'a Buffer,
        n: u32,
        output: &'a Buffer,
    ) -> Result<()> {
        self.check_batch(n)?;
        self.record_forward_pass(rec, device, input, n, output, true)
    }

    /// Record the backward of the last training forward over the same
    /// `input` and `n`: adds dL/dW to the gradients, and writes dL/dx
    /// (n x I) into `d_input` when given. `d_output` is dL/dy (n x O).
    pub fn record_backward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        input: &'a Buffer,
        n: u32,
        d_output: &'a Buffer,
        d_input: Option<&'a Buffer>,
    ) -> Result<()> {
        self.check_batch(n)?;
        self.check_io(input, n, d_output, "dL/doutput")?;
        if let Some(d) = d_input {
            check_rows("dL/dinput", d, n, self.config.n_input_dims)?;
        }
        let d_in: &'a dyn ArrayOf<f32> = match d_input {
            Some(d) => ArrayView::assume(d),
            None => &self.unused_d_input,
        };
        let mut params = MlpParams { n_rows: n, want_d_input: u32::from(d_input.is_some()), n_slices: 1, ..Default::default() };
        let bindings = |d_weights: &'a dyn ArrayOf<f32>, [deltas, acts]: [&'a dyn ArrayOf<ColumnQuad>; 2]| Backward {
            bw_input: ArrayView::assume(input),
            bw_weights: self.weight_words(),
            bw_record: &self.record,
            bw_d_output: ArrayView::assume(d_output),
            bw_d_weights: d_weights,
            bw_d_input: d_in,
            bw_deltas: deltas,
            bw_acts: acts,
        };
        let [u0, u1] = &self.unused_quads;
        let no_deltas: [&'a dyn ArrayOf<ColumnQuad>; 2] = [u0, u1];
        match (&self.reduction, &self.slices, &self.split) {
            (WeightGradReduction::Split(s), Some(slices), Some(split)) => {
                let groups = self.groups(device, n, None)?;
                // At least 16 rows a slice; every slice entry is written.
                let n_slices = (*s).min(n.div_ceil(TILE_ROWS)).max(1);
                // weight_grad loops over a slice's rows in one invocation
                // (checked before anything is recorded).
                let rows_per_slice = u64::from(n.div_ceil(TILE_ROWS) * TILE_ROWS).div_ceil(u64::from(n_slices));
                if let Some(limit) = device.info().max_loop_iterations() {
                    let need = rows_per_slice + u64::from(self.config.n_hidden_layers) + 2;
                    if need > limit {
                        return Err(ModelError::LoopLimit {
                            component: Component::Mlp,
                            variant: "split weight gradients",
                            n,
                            need,
                            limit,
                            driver: device.info().name.clone(),
                        });
                    }
                }
                self.passes.backward(rec, bindings(&self.grads, [&split.deltas, &split.acts]), &params, groups);
                params.n_slices = n_slices;
                // Blocks of 4 outputs x 8 inputs (kernels/mlp.wgsl).
                let blocks: u32 = self.config.layer_shapes().iter().map(|&(o, i)| (o.div_ceil(4) * i.div_ceil(8)) as u32).sum();
                let wg = WeightGrad { wg_acts: &split.acts, wg_deltas: &split.deltas, wg_slices: slices };
                let x_groups = blocks.div_ceil(split.weight_grad.workgroup_size()[0]);
                split.weight_grad.dispatch(rec, &wg, &params, [x_groups, params.n_slices, 1]);
                let reduce = ReduceSlices { rd_slices: slices, rd_d_weights: &self.grads };
                self.reduce.dispatch_items(rec, device, &reduce, &params, self.n_params() as u64);
            }
            (WeightGradReduction::Slices(s) | WeightGradReduction::Workgroup(s), Some(slices), _) => {
                let groups = self.groups(device, n, Some(*s))?;
                // More groups than slices only under a loop limit: groups
                // then share slices (their adds are atomic), and the order
                // of a slice's adds, so its bits, follow the groups' timing.
                params.n_slices = groups.min(*s);
                rec.fill(slices.buffer(), 0);
                self.passes.backward(rec, bindings(slices, no_deltas), &params, groups);
                let reduce = ReduceSlices { rd_slices: slices, rd_d_weights: &self.grads };
                self.reduce.dispatch_items(rec, device, &reduce, &params, self.n_params() as u64);
            }
            _ => {
                let groups = self.groups(device, n, None)?;
                self.passes.backward(rec, bindings(&self.grads, no_deltas), &params, groups);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ConfigErrorKind;

    #[test]
    fn config_round_trips_and_names_bad_fields() {
        let text = r#"{"otype":"FullyFusedMLP","n_neurons":64,"n_hidden_layers":1,"activation":"ReLU",
                       "output_activation":"Exponential","n_input_dims":32,"n_output_dims":16}"#;
        let c = MlpConfig::from_json(text).unwrap();
        assert_eq!(c, MlpConfig::new(32, 16, 64, 1, OutputActivation::Exponential));
        assert_eq!(MlpConfig::from_value(&c.to_value()).unwrap(), c);
        let via_serde: MlpConfig = serde_json::from_str(text).unwrap();
        assert_eq!(via_serde, c);
        assert_eq!(serde_json::to_value(c).unwrap(), c.to_value());
        // Defaults and case-insensitive names.
        let c = MlpConfig::from_json(r#"{"otype":"fullyfusedmlp","n_neurons":16,"n_hidden_layers":2,"n_input_dims":3,"n_output_dims":3}"#).unwrap();
        assert_eq!(c.output_activation, OutputActivation::None);
        assert_eq!(c.activation, Activation::ReLU);

        let field_of = |text: &str| match MlpConfig::from_json(text) {
            Err(e) if e.kind != ConfigErrorKind::Syntax => e.path,
            other => panic!("{other:?}"),
        };
        let base = |k: &str, v: &str| {
            let mut m = serde_json::json!({"otype":"FullyFusedMLP","n_neurons":64,"n_hidden_layers":1,
                "n_input_dims":32,"n_output_dims":16});
            if v.is_empty() {
                m.as_object_mut().unwrap().remove(k);
            } else {
                m[k] = serde_json::from_str(v).unwrap();
            }
            m.to_string()
        };
        assert_eq!(field_of(&base("n_neurons", "48")), "n_neurons");
        assert_eq!(field_of(&base("n_neurons", "\"64\"")), "n_neurons");
        assert_eq!(field_of(&base("n_hidden_layers", "0")), "n_hidden_layers");
        assert_eq!(field_of(&base("n_input_dims", "129")), "n_input_dims");
        assert_eq!(field_of(&base("n_output_dims", "0")), "n_output_dims");
        assert_eq!(field_of(&base("activation", "\"Tanh\"")), "activation");
        assert_eq!(field_of(&base("output_activation", "\"Softplus\"")), "output_activation");
        assert_eq!(field_of(&base("otype", "\"CutlassMLP\"")), "otype");
        assert_eq!(field_of(&base("otype", "")), "otype");
        assert_eq!(field_of(&base("n_neurons", "")), "n_neurons");
        assert_eq!(field_of(&base("n_neuron", "64")), "n_neuron");
        assert_eq!(field_of(&base("weight_precision", "\"bf16\"")), "weight_precision");
        // The f16 weights: read, written back, and f32's JSON as before the field.
        let half = MlpConfig::from_json(&base("weight_precision", "\"f16\"")).unwrap();
        assert_eq!(half.weight_precision, StoragePrecision::F16);
        assert_eq!(MlpConfig::from_value(&half.to_value()).unwrap(), half);
        assert_eq!(half.to_value()["weight_precision"], "f16");
        let plain = MlpConfig::from_json(&base("weight_precision", "")).unwrap();
        assert!(plain.weight_precision.is_f32() && plain.to_value().get("weight_precision").is_none());
        assert_eq!(half.specialization()["HALF_WEIGHTS"], 1.0);
        assert_eq!(plain.specialization()["HALF_WEIGHTS"], 0.0);
        assert_ne!(tune_key("forward", &half), tune_key("forward", &plain));
        let e = MlpConfig::from_json(&base("n_neurons", "48")).unwrap_err().to_string();
        assert!(e.contains("n_neurons") && e.contains("48"), "{e}");
        assert!(serde_json::from_str::<MlpConfig>(&base("n_neurons", "48")).unwrap_err().to_string().contains("n_neurons"));
        assert!(MlpConfig::from_json("[1]").is_err());
        assert!(MlpConfig::from_json("{").is_err());
        assert!(MlpConfig::new(3, 3, 48, 1, OutputActivation::None).validate().is_err());
    }

    #[test]
    fn xavier_bounds_and_layout() {
        let c = MlpConfig::new(32, 16, 64, 2, OutputActivation::None);
        assert_eq!(c.n_params(), 64 * 32 + 64 * 64 + 16 * 64);
        assert_eq!(c.record_len(), 2 * 64 + 16);
        assert_eq!(c.layer_shapes(), vec![(64, 32), (64, 64), (16, 64)]);
        let w = xavier_uniform(&c, 7);
        assert_eq!(w.len(), c.n_params());
        assert_eq!(w, xavier_uniform(&c, 7));
        let mut off = 0;
        for (o, i) in c.layer_shapes() {
            let s = (6.0 / (o + i) as f64).sqrt() as f32;
            let layer = &w[off..off + o * i];
            assert!(layer.iter().all(|v| v.abs() <= s));
            assert!(layer.iter().any(|v| v.abs() > 0.5 * s));
            off += o * i;
        }
    }
}
