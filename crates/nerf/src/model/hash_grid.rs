//! The multiresolution hash encoding (instant-ngp) on the device: the host
//! side of `kernels/hash_grid.wgsl`.
//!
//! Configured like tiny-cuda-nn:
//!
//! ```json
//! {"otype": "HashGrid", "n_levels": 16, "n_features_per_level": 2,
//!  "log2_hashmap_size": 19, "base_resolution": 16, "max_resolution": 2048}
//! ```
//!
//! (`per_level_scale` instead of `max_resolution`; every field optional, the
//! defaults are instant-ngp's NeRF grid for `aabb_scale = 1`;
//! `"interpolation": "Linear"` is the only interpolation;
//! `"table_precision": "f16"` stores the table the forward reads in half
//! precision, see [`TablePrecision`].)
//!
//! Layouts (what composing code needs):
//! - positions: `f32 x 3` per point in the unit cube (normalise by the
//!   scene's box first); coordinates outside [0, 1] are clamped to it;
//! - encoding: `f32`, point-major, `out[p * L*F + level * F + f]`
//!   ([`HashGrid::output_width`] = `L*F` floats per point);
//! - parameters ([`HashGrid::params`]): one `f32` table, level-major: level
//!   `l` holds `size_l` entries from entry `offset_l`, entry `e`'s feature
//!   `f` at `(offset_l + e) * F + f` ([`HashGrid::levels`]);
//! - with `table_precision: f16`, a second copy of the table as binary16
//!   pairs ([`HashGrid::half_table`], `ceil(n_params / 2)` u32: float `i`
//!   is half `i % 2` of word `i / 2`), which the forward reads; the f32
//!   table stays the master copy the optimizer updates and checkpoints
//!   save, and the copy follows it: the optimizer's step rewrites the
//!   pairs it changes (`adam::update_half`, through the group's
//!   `half_copy`), and an upload repacks the whole table
//!   ([`HashGrid::record_refresh_half`]);
//! - gradients ([`HashGrid::grads`]): the same layout; every backward *adds*
//!   into it, so clear it between steps ([`HashGrid::record_zero_grads`] or
//!   the optimizer's fused clear).
//!
//! The level math (see `crates/reference/src/hash_grid.rs`, which checks
//! it): growth `b = exp(ln(Nmax/Nmin) / (L-1))`, `scale_l = Nmin b^l - 1`
//! (f64, rounded to f32), `V_l = ceil(scale_l) + 2` vertices per axis, a
//! level is dense (`size_l = V_l^3`, direct indexing) where `V_l^3 <= T`,
//! hashed (`size_l = T = 2^log2_hashmap_size`, instant-ngp's xor-of-primes
//! hash) otherwise. The per-level description goes to the kernels in a small
//! storage buffer ([`LevelInfo`]); `F` (`N_FEATURES`) is a kernel override,
//! the point and level counts are in the parameter block.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::config::{self, ConfigError};
use super::error::{check_floats, Component, ModelError};
use super::precision::HalfCopy;
use yamata_compute::{BackendKind, Buffer, Device, DeviceInfo, Recording, Specialization, TypedBuffer};
use yamata_kernels::hash_grid::{Backward, BackwardAtomic, BackwardLevel, Forward, ForwardHalf, ForwardQuads, ForwardQuadsReuse, ForwardReuse, TablePair};
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

/// The kernel's parameter block(s): one Rust type per WGSL struct, shared
/// with the cpu device that decodes them.
pub use yamata_kernels::hash_grid::{EncodeParams, LevelInfo};

/// Invocations per workgroup = points per tile.
pub const WORKGROUP_SIZE: u32 = 64;
/// Half-width of the uniform initialisation (instant-ngp: +-1e-4).
pub const INIT_RANGE: f32 = 1e-4;
/// instant-ngp's finest resolution per unit of `aabb_scale`.
pub const MAX_RESOLUTION_PER_AABB_SCALE: f64 = 2048.0;

pub type Result<T> = std::result::Result<T, ModelError>;

fn config_error(field: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::invalid(field, reason)
}

/// The hash grid's hyper-parameters (tiny-cuda-nn's `HashGrid` encoding
/// config). Exactly one of `max_resolution` and `per_level_scale` sets the
/// growth; neither means `max_resolution = 2048`.
///
/// Read through serde: every field optional (instant-ngp's values), unknown
/// fields refused, then [`HashGridConfig::validate`] (whose error names the
/// field it blames under the config's path).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(remote = "Self", deny_unknown_fields)]
pub struct HashGridConfig {
    #[serde(default = "defaults::otype")]
    pub otype: String,
    #[serde(default = "defaults::n_levels")]
    pub n_levels: u32,
    #[serde(default = "defaults::n_features_per_level")]
    pub n_features_per_level: u32,
    #[serde(default = "defaults::log2_hashmap_size")]
    pub log2_hashmap_size: u32,
    #[serde(default = "defaults::base_resolution")]
    pub base_resolution: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_resolution: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_level_scale: Option<f64>,
    #[serde(default = "defaults::interpolation")]
    pub interpolation: String,
    #[serde(default, skip_serializing_if = "TablePrecision::is_f32")]
    pub table_precision: TablePrecision,
}

/// How the table the forward reads is stored: [`StoragePrecision`] (f32 or
/// f16, `table_precision` in the config).
pub use super::precision::StoragePrecision as TablePrecision;

/// The fields' defaults: instant-ngp's NeRF grid.
mod defaults {
    use super::HashGridConfig;
    fn ngp() -> HashGridConfig {
        HashGridConfig::instant_ngp(1.0)
    }
    pub fn otype() -> String {
        ngp().otype
    }
    pub fn n_levels() -> u32 {
        ngp().n_levels
    }
    pub fn n_features_per_level() -> u32 {
        ngp().n_features_per_level
    }
    pub fn log2_hashmap_size() -> u32 {
        ngp().log2_hashmap_size
    }
    pub fn base_resolution() -> f64 {
        ngp().base_resolution
    }
    pub fn interpolation() -> String {
        ngp().interpolation
    }
}

impl Serialize for HashGridConfig {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        HashGridConfig::serialize(self, s)
    }
}

impl<'de> Deserialize<'de> for HashGridConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let mut c = HashGridConfig::deserialize(d)?;
        if c.max_resolution.is_none() && c.per_level_scale.is_none() {
            c.max_resolution = Some(MAX_RESOLUTION_PER_AABB_SCALE);
        }
        c.validate().map_err(|e| e.to_serde())?;
        Ok(c)
    }
}

impl Default for HashGridConfig {
    fn default() -> Self {
        Self::instant_ngp(1.0)
    }
}

impl HashGridConfig {
    /// instant-ngp's NeRF grid: 16 levels x 2 features, T = 2^19, from 16
    /// to `2048 aabb_scale`.
    pub fn instant_ngp(aabb_scale: f64) -> Self {
        Self {
            otype: "HashGrid".into(),
            n_levels: 16,
            n_features_per_level: 2,
            log2_hashmap_size: 19,
            base_resolution: 16.0,
            max_resolution: Some(MAX_RESOLUTION_PER_AABB_SCALE * aabb_scale),
            per_level_scale: None,
            interpolation: "Linear".into(),
            table_precision: TablePrecision::F32,
        }
    }

    /// Parse and validate a JSON config.
    pub fn from_json(json: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(json)
    }

    /// Read and validate a parsed JSON config.
    pub fn from_value(value: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value(value)
    }

    /// Check every field (the error names the first bad one).
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        if self.otype != "HashGrid" {
            return Err(config_error("otype", format!("\"{}\"; this encoding is \"HashGrid\"", self.otype)));
        }
        if !(1..=32).contains(&self.n_levels) {
            return Err(config_error("n_levels", format!("{}; takes 1..=32", self.n_levels)));
        }
        if ![1, 2, 4, 8].contains(&self.n_features_per_level) {
            return Err(config_error(
                "n_features_per_level",
                format!("{}; takes 1, 2, 4 or 8", self.n_features_per_level),
            ));
        }
        if !(1..=30).contains(&self.log2_hashmap_size) {
            return Err(config_error("log2_hashmap_size", format!("{}; takes 1..=30", self.log2_hashmap_size)));
        }
        if !(self.base_resolution.is_finite() && self.base_resolution >= 1.0) {
            return Err(config_error("base_resolution", format!("{}; must be a number >= 1", self.base_resolution)));
        }
        match (self.max_resolution, self.per_level_scale) {
            (Some(_), Some(_)) => {
                return Err(config_error(
                    "per_level_scale",
                    "given together with max_resolution; give one of them (the growth follows from either)",
                ))
            }
            (None, None) => return Err(config_error("max_resolution", "neither it nor per_level_scale is given")),
            (Some(m), None) => {
                if !(m.is_finite() && m >= self.base_resolution) {
                    return Err(config_error(
                        "max_resolution",
                        format!("{m}; must be a number >= base_resolution ({})", self.base_resolution),
                    ));
                }
            }
            (None, Some(b)) => {
                if !(b.is_finite() && b >= 1.0) {
                    return Err(config_error("per_level_scale", format!("{b}; must be a number >= 1")));
                }
            }
        }
        if self.interpolation != "Linear" {
            return Err(config_error(
                "interpolation",
                format!("\"{}\"; only \"Linear\" is implemented", self.interpolation),
            ));
        }
        // The finest level's scale must stay a finite f32.
        let finest = self.scale(self.n_levels - 1);
        if !finest.is_finite() {
            return Err(config_error(
                if self.per_level_scale.is_some() { "per_level_scale" } else { "max_resolution" },
                format!("the finest level's scale {finest} is not a finite f32"),
            ));
        }
        let entries = self.layout().1;
        let floats = entries * u64::from(self.n_features_per_level);
        if floats > u64::from(u32::MAX) {
            return Err(config_error(
                "log2_hashmap_size",
                format!("the table would hold {floats} floats, beyond the kernels' u32 indices"),
            ));
        }
        Ok(())
    }

    /// The growth factor between levels: `per_level_scale`, or
    /// `exp(ln(max_resolution / base_resolution) / (n_levels - 1))`.
    pub fn growth(&self) -> f64 {
        match (self.per_level_scale, self.max_resolution) {
            (Some(b), _) => b,
            (None, Some(m)) if self.n_levels > 1 => ((m / self.base_resolution).ln() / f64::from(self.n_levels - 1)).exp(),
            _ => 1.0,
        }
    }

    /// `scale_l = Nmin b^l - 1`, computed in f64 and rounded to f32.
    pub fn scale(&self, level: u32) -> f32 {
        (self.base_resolution * self.growth().powf(f64::from(level)) - 1.0) as f32
    }

    /// Levels and the total number of entries (u64: checked by [`Self::validate`]).
    fn layout(&self) -> (Vec<LevelInfo>, u64) {
        let t = 1u64 << self.log2_hashmap_size;
        let mut offset = 0u64;
        let levels = (0..self.n_levels)
            .map(|l| {
                let scale = self.scale(l);
                let side = f64::from(scale).ceil() as u64 + 2;
                let vertices = side.saturating_mul(side).saturating_mul(side);
                let (size, dense_side) = if vertices <= t { (vertices, side as u32) } else { (t, 0) };
                let level = LevelInfo { offset: offset as u32, size: size as u32, scale, dense_side };
                offset += size;
                level
            })
            .collect();
        (levels, offset)
    }

    /// The level table the kernels read.
    pub fn levels(&self) -> Vec<LevelInfo> {
        self.layout().0
    }

    /// Parameters (table floats): entries x features.
    pub fn n_params(&self) -> usize {
        (self.layout().1 * u64::from(self.n_features_per_level)) as usize
    }

    /// Encoding floats per point: `n_levels * n_features_per_level`.
    pub fn output_width(&self) -> u32 {
        self.n_levels * self.n_features_per_level
    }

    /// One line for the CLI: `16 levels x 2 features, T = 2^17, resolution
    /// 16..2048, f32 table`.
    pub fn describe(&self) -> String {
        let finest = self.base_resolution * self.growth().powf(f64::from(self.n_levels.saturating_sub(1)));
        format!(
            "{} levels x {} features, T = 2^{}, resolution {}..{:.0}, {} table",
            self.n_levels,
            self.n_features_per_level,
            self.log2_hashmap_size,
            self.base_resolution,
            finest,
            self.table_precision.name()
        )
    }
}

/// How the backward scatters into the gradient table. All give the same
/// sums up to the order of the f32 additions.
///
/// Measured (the hash-grid criterion bench as of commit a767fb8, 2^18
/// points, default grid, this repository's 2-core machine, interleaved
/// runs; now the `hash_grid backward` rows of `yamata bench`): with native float
/// atomics (lavapipe, through Vulkan and wgpu) the merge's barriers cost
/// more than the atomics it saves (merged runs at 0.35-0.6x atomic's speed);
/// where float atomics are a compare-exchange loop (PoCL) merging is 1.7x
/// faster on ray-ordered points and 1.16x on uniformly random ones. No GPU
/// was measured. [`BackwardMode::for_device`] picks by that.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackwardMode {
    /// Runs of consecutive points of a workgroup's tile in the same cell
    /// (samples along a ray, at coarse levels) are summed in workgroup
    /// memory first: one atomic per run, vertex and feature (`backward` in
    /// the kernel).
    Merged,
    /// One atomic per contribution (`backward_atomic`).
    Atomic,
    /// No atomics: one invocation per level walks every point in order and
    /// adds with plain read-modify-writes (`backward_level`; levels own
    /// disjoint parts of the table). Only `n_levels` invocations: for CPU
    /// devices.
    PerLevel,
}

impl BackwardMode {
    /// [`BackwardMode::Atomic`] where the device's kernels use native float
    /// atomics; where they are emulated (OpenCL, or Vulkan and wgpu without
    /// them or with `YAMATA_FLOAT_ATOMICS=emulated`),
    /// [`BackwardMode::PerLevel`] on a CPU device and
    /// [`BackwardMode::Merged`] on any other.
    ///
    /// Measured for PerLevel (the `hash_grid backward` rows of the kernel
    /// bench, 2^17 ray-ordered points, L=16 F=2, PoCL on this repository's
    /// 2-core machine while another build ran): 1.6-1.8x Merged's points/s
    /// at T=2^17 (the table CPU training uses: 85-106 ms against 151-162),
    /// about 1.05-1.2x at T=2^19, where the table's cache misses dominate.
    /// lavapipe (native atomics) was not measured with it and keeps Atomic.
    /// Never PerLevel where the driver caps loops (llvmpipe with emulated
    /// atomics gets Merged): its invocations loop over the whole batch.
    pub fn for_device(device: &dyn Device) -> Self {
        let info = device.info();
        if device.float_atomics() == yamata_compute::FloatAtomics::Native {
            BackwardMode::Atomic
        } else if info.device_type == yamata_compute::DeviceType::Cpu && info.max_loop_iterations().is_none() {
            BackwardMode::PerLevel
        } else {
            BackwardMode::Merged
        }
    }
}

/// How the forward (from the f32 table) lays points on invocations. Both
/// compute every point's encoding with the same operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForwardShape {
    /// One point per invocation (`forward`): the GPU shape.
    Points,
    /// Four consecutive points per invocation with vec4 arithmetic across
    /// them (`forward_quads`): the CPU shape, for drivers that run a
    /// workgroup's invocations in a loop and do not vectorise `forward`
    /// across them (PoCL).
    Quads,
}

impl ForwardShape {
    /// [`ForwardShape::Quads`] on a CPU device, [`ForwardShape::Points`]
    /// elsewhere (measured: docs/design.md, "The hash-grid forward in quads").
    pub fn for_device(device: &dyn Device) -> Self {
        if device.info().device_type == yamata_compute::DeviceType::Cpu {
            ForwardShape::Quads
        } else {
            ForwardShape::Points
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ForwardShape::Points => "points",
            ForwardShape::Quads => "quads",
        }
    }
}

/// Points the autotune times a backward mode on, in runs of
/// `TUNE_RAY_SAMPLES` along straight rays (the order a training batch has:
/// merging gains from it).
const TUNE_POINTS: u32 = 1 << 14;
const TUNE_RAY_SAMPLES: u32 = 16;

/// Ray-ordered positions in the unit cube and dL/dencoding in [-1, 1], a
/// fixed pattern.
fn tune_inputs(device: &dyn Device, width: u32) -> Result<(TypedBuffer<f32>, TypedBuffer<f32>)> {
    let mut rng = Pcg64::seed_from_u64(7);
    let mut positions = Vec::with_capacity(3 * TUNE_POINTS as usize);
    for _ in 0..TUNE_POINTS / TUNE_RAY_SAMPLES {
        let o: [f32; 3] = [rng.random(), rng.random(), rng.random()];
        let d: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        for s in 0..TUNE_RAY_SAMPLES {
            let t = 0.02 * s as f32;
            positions.extend((0..3).map(|a| (o[a] + t * d[a]).clamp(0.0, 1.0)));
        }
    }
    let d_out: Vec<f32> = (0..TUNE_POINTS * width).map(|_| rng.random_range(-1.0..1.0)).collect();
    Ok((TypedBuffer::from_slice(device, &positions)?, TypedBuffer::from_slice(device, &d_out)?))
}

/// An earlier forward's encodings to copy from
/// ([`HashGrid::record_forward_reusing`]).
#[derive(Clone, Copy)]
pub struct EncodingReuse<'a> {
    /// u32 per point: its row in `previous`, or [`NO_SOURCE`].
    pub sources: &'a Buffer,
    /// `output_width` floats per row.
    pub previous: &'a Buffer,
}

pub use yamata_kernels::hash_grid::NO_SOURCE;

/// The f16 storage: the table's binary16 copy and the forward that reads it.
struct HalfTable {
    forward: TypedKernel<ForwardHalf<'static>>,
    copy: HalfCopy,
}

/// The hash grid on one device: its kernels, the level table, the parameter
/// table and its gradient.
pub struct HashGrid {
    config: HashGridConfig,
    levels: Vec<LevelInfo>,
    forward: TypedKernel<Forward<'static>>,
    forward_quads: TypedKernel<ForwardQuads<'static>>,
    forward_reuse: TypedKernel<ForwardReuse<'static>>,
    forward_quads_reuse: TypedKernel<ForwardQuadsReuse<'static>>,
    shape: ForwardShape,
    backward: TypedKernel<Backward<'static>>,
    backward_atomic: TypedKernel<BackwardAtomic<'static>>,
    backward_level: TypedKernel<BackwardLevel<'static>>,
    mode: BackwardMode,
    level_buffer: TypedBuffer<LevelInfo>,
    params: TypedBuffer<f32>,
    grads: TypedBuffer<f32>,
    /// With `table_precision: f16` (its kernels are built only then).
    half: Option<HalfTable>,
}

impl HashGrid {
    /// Validate the config, build the kernels and allocate the tables (the
    /// parameters uninitialised: call [`Self::init`]; the gradient zeroed).
    /// The backward mode and the forward shape are the autotune's (when
    /// on), else [`BackwardMode::for_device`] and [`ForwardShape::for_device`].
    pub fn new(device: &dyn Device, config: HashGridConfig) -> Result<Self> {
        config.validate().map_err(ModelError::config(Component::HashGrid))?;
        let spec: Specialization = [
            ("N_FEATURES".to_string(), f64::from(config.n_features_per_level)),
            ("WORKGROUP_SIZE".to_string(), f64::from(WORKGROUP_SIZE)),
        ]
        .into();
        let levels = config.levels();
        let n = config.n_params();
        let half = match HalfCopy::for_precision(device, Component::HashGrid, config.table_precision, n)? {
            Some(copy) => Some(HalfTable { forward: ForwardHalf::kernel(device, &spec)?, copy }),
            None => None,
        };
        let grid = Self {
            forward: Forward::kernel(device, &spec)?,
            forward_quads: ForwardQuads::kernel(device, &spec)?,
            forward_reuse: ForwardReuse::kernel(device, &spec)?,
            forward_quads_reuse: ForwardQuadsReuse::kernel(device, &spec)?,
            shape: ForwardShape::for_device(device),
            backward: Backward::kernel(device, &spec)?,
            backward_atomic: BackwardAtomic::kernel(device, &spec)?,
            backward_level: BackwardLevel::kernel(device, &spec)?,
            mode: BackwardMode::for_device(device),
            level_buffer: TypedBuffer::from_slice(device, &levels)?,
            // Whole 16-byte quads: the forwards read the table in pairs,
            // the optimizer's quads shape (llvmpipe) in vec4s.
            params: TypedBuffer::with_spare(device, n, n.next_multiple_of(4) - n)?,
            grads: TypedBuffer::zeroed_with_spare(device, n, n.next_multiple_of(4) - n)?,
            half,
            levels,
            config,
        };
        grid.tuned(device)
    }

    /// The backward mode and the forward shape from the autotune (when on,
    /// and the device is not the reference cpu backend, whose variants are
    /// one implementation): every candidate timed on first use per device,
    /// driver and grid.
    fn tuned(mut self, device: &dyn Device) -> Result<Self> {
        let info = device.info();
        if !super::autotune::enabled() || info.backend == yamata_compute::BackendKind::Cpu {
            return Ok(self);
        }
        let c = &self.config;
        let grid = format!("L={} F={} T=2^{} base {}", c.n_levels, c.n_features_per_level, c.log2_hashmap_size, c.base_resolution);
        let key = format!("hash_grid backward {grid}");
        // Per-level only where loops are not capped: its invocations loop
        // over the whole batch, which a capped driver would cut short.
        let all = [("merged", BackwardMode::Merged), ("atomic", BackwardMode::Atomic), ("per-level", BackwardMode::PerLevel)];
        let candidates = if info.max_loop_iterations().is_some() { &all[..2] } else { &all[..] };
        let workload = format!("{TUNE_POINTS} points, {TUNE_RAY_SAMPLES} per ray");
        // Made on the first timing only: a cached choice uploads nothing.
        let mut inputs: Option<(TypedBuffer<f32>, TypedBuffer<f32>)> = None;
        if let Some(mode) = super::autotune::tune(info, &key, candidates, &workload, |_, &mode| {
            if inputs.is_none() {
                inputs = Some(tune_inputs(device, self.output_width())?);
            }
            let Some((positions, d_out)) = &inputs else { return Ok(f64::INFINITY) };
            self.mode = mode;
            self.time_backward(device, positions.buffer(), d_out.buffer())
        }) {
            self.mode = mode;
        } else {
            self.mode = BackwardMode::for_device(device);
        }
        // The forward's shape, from the f32 table (the f16 one has one).
        if self.half.is_none() {
            let key = format!("hash_grid forward {grid}");
            let shapes = [("points", ForwardShape::Points), ("quads", ForwardShape::Quads)];
            let mut out: Option<TypedBuffer<f32>> = None;
            let tuned = super::autotune::tune(info, &key, &shapes, &workload, |_, &shape| {
                if inputs.is_none() {
                    inputs = Some(tune_inputs(device, self.output_width())?);
                }
                if out.is_none() {
                    out = Some(TypedBuffer::new(device, TUNE_POINTS as usize * self.output_width() as usize)?);
                }
                let (Some((positions, _)), Some(out)) = (&inputs, &out) else { return Ok(f64::INFINITY) };
                self.shape = shape;
                self.time_forward(device, positions.buffer(), out.buffer())
            });
            self.shape = tuned.unwrap_or_else(|| ForwardShape::for_device(device));
        }
        Ok(self)
    }

    /// Wall milliseconds of one forward of the tuning points.
    fn time_forward(&self, device: &dyn Device, positions: &Buffer, out: &Buffer) -> Result<f64> {
        let mut rec = Recording::new();
        self.record_forward(&mut rec, device, positions, TUNE_POINTS, out)?;
        let start = std::time::Instant::now();
        rec.submit(device, Default::default())?;
        Ok(start.elapsed().as_secs_f64() * 1e3)
    }

    /// Wall milliseconds of one backward (on zeroed gradients, zeroed in
    /// the same submission).
    fn time_backward(&self, device: &dyn Device, positions: &Buffer, d_out: &Buffer) -> Result<f64> {
        let mut rec = Recording::new();
        rec.fill(self.grads.buffer(), 0);
        self.record_backward(&mut rec, device, positions, TUNE_POINTS, d_out)?;
        let start = std::time::Instant::now();
        rec.submit(device, Default::default())?;
        Ok(start.elapsed().as_secs_f64() * 1e3)
    }

    pub fn config(&self) -> &HashGridConfig {
        &self.config
    }
    pub fn levels(&self) -> &[LevelInfo] {
        &self.levels
    }
    /// The level table on the device (`LevelInfo` per level).
    pub fn level_buffer(&self) -> &Buffer {
        self.level_buffer.buffer()
    }
    /// Parameter floats (the table's length).
    pub fn n_params(&self) -> usize {
        self.params.len()
    }
    /// The f32 table as the forwards read it, two floats at a time (the
    /// buffer is padded to whole quads of floats past the table, as the
    /// gradient table is for `backward_level`'s pairs).
    fn table_pairs(&self) -> &ArrayView<TablePair> {
        ArrayView::assume(self.params.buffer())
    }
    /// Encoding floats per point.
    pub fn output_width(&self) -> u32 {
        self.config.output_width()
    }
    /// The parameter table (`n_params` f32), for the optimizer.
    pub fn params(&self) -> &Buffer {
        self.params.buffer()
    }
    /// The gradient table (`n_params` f32, the table's layout).
    pub fn grads(&self) -> &Buffer {
        self.grads.buffer()
    }
    /// The table as binary16 pairs (`ceil(n_params / 2)` u32), which the
    /// forward reads, with `table_precision: f16`; `None` with f32.
    pub fn half_table(&self) -> Option<&Buffer> {
        self.half.as_ref().map(|h| h.copy.pairs().buffer())
    }

    /// Record refreshing the f16 copy from the f32 table (nothing with
    /// f32): after anything but the optimizer that writes [`Self::params`]
    /// on the device.
    pub fn record_refresh_half<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device) {
        if let Some(h) = &self.half {
            h.copy.record_refresh(rec, device, &self.params);
        }
    }

    /// Refresh the f16 copy now (after a host upload).
    fn refresh_half(&self, device: &dyn Device) -> Result<()> {
        match &self.half {
            Some(h) => h.copy.refresh(device, &self.params),
            None => Ok(()),
        }
    }

    pub fn forward_shape(&self) -> ForwardShape {
        self.shape
    }
    /// The f16 table's forward (`forward_half`) has one shape, points.
    pub fn set_forward_shape(&mut self, shape: ForwardShape) {
        self.shape = shape;
    }

    pub fn backward_mode(&self) -> BackwardMode {
        self.mode
    }
    pub fn set_backward_mode(&mut self, mode: BackwardMode) {
        self.mode = mode;
    }

    /// Parameters uniform in +-1e-4 (instant-ngp) from a seeded PCG.
    pub fn init(&self, device: &dyn Device, seed: u64) -> Result<()> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let table: Vec<f32> = (0..self.n_params()).map(|_| rng.random_range(-INIT_RANGE..INIT_RANGE)).collect();
        self.write_params(device, &table)
    }

    /// Upload a whole parameter table (and refresh the f16 copy from it).
    pub fn write_params(&self, device: &dyn Device, table: &[f32]) -> Result<()> {
        self.params.write(device, table)?;
        self.refresh_half(device)
    }
    pub fn read_params(&self, device: &dyn Device) -> Result<Vec<f32>> {
        Ok(self.params.read(device)?)
    }
    pub fn read_grads(&self, device: &dyn Device) -> Result<Vec<f32>> {
        Ok(self.grads.read(device)?)
    }

    /// Record clearing the gradient table.
    pub fn record_zero_grads<'a>(&'a self, rec: &mut Recording<'a>) {
        rec.fill(self.grads.buffer(), 0);
    }

    fn check_call(&self, positions: &Buffer, n: u32, per_point: &Buffer, what: &'static str) -> Result<EncodeParams> {
        let width = u64::from(self.output_width());
        let outputs = u64::from(n) * width;
        if outputs > u64::from(u32::MAX) || u64::from(n) > u64::from(u32::MAX - 4 * WORKGROUP_SIZE) {
            let what = format!("{n} points x {width} floats");
            return Err(ModelError::IndexOverflow { component: Component::HashGrid, what });
        }
        let points = || format!("{n} points x 3 floats");
        check_floats(Component::HashGrid, "positions", positions.size(), 3 * u64::from(n), points)?;
        let encodings = || format!("{n} points x {width} floats");
        check_floats(Component::HashGrid, what, per_point.size(), outputs, encodings)?;
        Ok(EncodeParams { n_points: n, n_levels: self.config.n_levels })
    }

    /// Tiles of `WORKGROUP_SIZE` points x levels: the items a dispatch covers.
    fn items(&self, n: u32) -> u64 {
        u64::from(n).div_ceil(u64::from(WORKGROUP_SIZE)) * u64::from(self.config.n_levels) * u64::from(WORKGROUP_SIZE)
    }

    /// Record the encoding of `n` points: `out` gets `output_width` floats
    /// per point (point-major), read from the f16 copy with
    /// `table_precision: f16`. Nothing is recorded for `n = 0`.
    pub fn record_forward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        out: &'a Buffer,
    ) -> Result<()> {
        let params = self.check_call(positions, n, out, "out")?;
        if n == 0 {
            return Ok(());
        }
        match &self.half {
            None => {
                let bindings = Forward {
                    fw_positions: ArrayView::assume(positions),
                    fw_levels: &self.level_buffer,
                    fw_table: self.table_pairs(),
                    fw_out: ArrayView::assume(out),
                };
                match self.shape {
                    ForwardShape::Points => self.forward.dispatch_items(rec, device, &bindings, &params, self.items(n)),
                    ForwardShape::Quads => {
                        self.forward_quads.dispatch_items(rec, device, &ForwardQuads::from(bindings), &params, self.quad_items(n))
                    }
                }
            }
            Some(h) => {
                let bindings = ForwardHalf {
                    fh_positions: ArrayView::assume(positions),
                    fh_levels: &self.level_buffer,
                    fh_table: h.copy.pairs(),
                    fh_out: ArrayView::assume(out),
                };
                h.forward.dispatch_items(rec, device, &bindings, &params, self.items(n));
            }
        }
        Ok(())
    }

    /// Record the encoding of `n` points as [`Self::record_forward`] does,
    /// copying point p's row of `reuse.previous` (encodings of this table
    /// by an earlier forward) where `reuse.sources[p]` names one
    /// ([`NO_SOURCE`]: encode it). The output is `record_forward`'s; with
    /// the f16 table every point is encoded (`record_forward`).
    pub fn record_forward_reusing<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        reuse: EncodingReuse<'a>,
        out: &'a Buffer,
    ) -> Result<()> {
        if self.half.is_some() {
            return self.record_forward(rec, device, positions, n, out);
        }
        let params = self.check_call(positions, n, out, "out")?;
        // u32 sources: as many bytes as f32s. The rows they name are
        // buffer contents (the kernel reads past `previous` as robust
        // access allows; the cpu device refuses the launch).
        check_floats(Component::HashGrid, "sources", reuse.sources.size(), u64::from(n), || format!("{n} points x 1 u32"))?;
        let width = u64::from(self.output_width());
        check_floats(Component::HashGrid, "previous encodings", reuse.previous.size(), width, || format!("a row of {width} floats"))?;
        if n == 0 {
            return Ok(());
        }
        let bindings = ForwardReuse {
            fw_positions: ArrayView::assume(positions),
            fw_levels: &self.level_buffer,
            fw_table: self.table_pairs(),
            fw_out: ArrayView::assume(out),
            fr_sources: ArrayView::assume(reuse.sources),
            fr_previous: ArrayView::assume(reuse.previous),
        };
        match self.shape {
            ForwardShape::Points => self.forward_reuse.dispatch_items(rec, device, &bindings, &params, self.items(n)),
            ForwardShape::Quads => {
                self.forward_quads_reuse.dispatch_items(rec, device, &ForwardQuadsReuse::from(bindings), &params, self.quad_items(n))
            }
        }
        Ok(())
    }

    /// [`Self::items`] for the quads shape (four points an invocation).
    fn quad_items(&self, n: u32) -> u64 {
        u64::from(n).div_ceil(4 * u64::from(WORKGROUP_SIZE)) * u64::from(self.config.n_levels) * u64::from(WORKGROUP_SIZE)
    }

    /// The loop iterations one invocation of `backward_level` runs on a
    /// batch of `n` points as `device`'s driver counts them: it walks all
    /// of them inside its level loop, a quad of four points at a time.
    /// Measured as the points an invocation sums before llvmpipe's
    /// 65535-iteration cap ends it (points at the origin, every corner
    /// weight nonzero): 43691 under ash, 6 iterations a quad (the quad
    /// loop, the point loop's four and its exit; the constant corner and
    /// feature loops are unrolled), and 17476 under wgpu, 15 a quad (naga
    /// bounds every loop with a counter, wgpu's `force_loop_bounding`, and
    /// the corner loop stays a loop: its 8 and its exit more). Plus the
    /// level loop's 2. Elsewhere the ash count, a lower bound.
    pub fn per_level_loop_iterations(&self, device: &DeviceInfo, n: u32) -> u64 {
        let per_quad = match device.backend {
            BackendKind::Wgpu => 15,
            _ => 6,
        };
        u64::from(n).div_ceil(4) * per_quad + 2
    }

    /// The per-level backward, refused where [`Self::per_level_loop_iterations`]
    /// passes the driver's loop limit, which would end it early without a word.
    fn check_per_level_loop(&self, device: &dyn Device, n: u32) -> Result<()> {
        let info = device.info();
        let need = self.per_level_loop_iterations(&info, n);
        match info.max_loop_iterations() {
            Some(limit) if need > limit => Err(ModelError::LoopLimit {
                component: Component::HashGrid,
                variant: "per-level backward",
                n,
                need,
                limit,
                driver: info.name.clone(),
            }),
            _ => Ok(()),
        }
    }

    /// Record the backward for `dL/dencoding = d_out` (the encoding's
    /// layout): the table gradient is *added* into [`Self::grads`].
    pub fn record_backward<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        positions: &'a Buffer,
        n: u32,
        d_out: &'a Buffer,
    ) -> Result<()> {
        let params = self.check_call(positions, n, d_out, "d_out")?;
        if n > 0 {
            let bindings = Backward {
                bw_positions: ArrayView::assume(positions),
                bw_levels: &self.level_buffer,
                bw_d_out: ArrayView::assume(d_out),
                bw_grad: &self.grads,
            };
            let items = self.items(n);
            match self.mode {
                BackwardMode::Merged => self.backward.dispatch_items(rec, device, &bindings, &params, items),
                BackwardMode::Atomic => {
                    self.backward_atomic.dispatch_items(rec, device, &BackwardAtomic::from(bindings), &params, items)
                }
                BackwardMode::PerLevel => {
                    self.check_per_level_loop(device, n)?;
                    let bindings = BackwardLevel {
                        bl_positions: bindings.bw_positions,
                        bl_levels: bindings.bw_levels,
                        bl_d_out: bindings.bw_d_out,
                        bl_grad: ArrayView::assume(self.grads.buffer()),
                    };
                    let levels = u64::from(self.config.n_levels);
                    self.backward_level.dispatch_items(rec, device, &bindings, &params, levels)
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ConfigErrorKind;

    fn field_of(json: &str) -> String {
        match HashGridConfig::from_json(json) {
            Err(e) if e.kind != ConfigErrorKind::Syntax && !e.path.is_empty() => e.path,
            Err(e) => format!("other: {e}"),
            Ok(c) => format!("ok: {c:?}"),
        }
    }

    #[test]
    fn defaults_are_instant_ngps() {
        let c = HashGridConfig::from_json(r#"{"otype":"HashGrid"}"#).unwrap();
        assert_eq!(c, HashGridConfig::default());
        assert_eq!(c.output_width(), 32);
        let levels = c.levels();
        assert_eq!(levels.len(), 16);
        assert_eq!(levels[0], LevelInfo { offset: 0, size: 17 * 17 * 17, scale: 15.0, dense_side: 17 });
        assert!((f64::from(levels[15].scale) - 2047.0).abs() < 1e-3);
        assert_eq!(levels[15].size, 1 << 19);
        let full = c.config_json_roundtrip();
        assert_eq!(full, c);
    }

    impl HashGridConfig {
        fn config_json_roundtrip(&self) -> Self {
            let s = serde_json::to_string(self).unwrap();
            serde_json::from_str(&s).unwrap()
        }
    }

    #[test]
    fn tiny_cuda_nn_style_configs_parse() {
        let c = HashGridConfig::from_json(
            r#"{"otype":"HashGrid","n_levels":8,"n_features_per_level":4,"log2_hashmap_size":15,
                "base_resolution":16,"per_level_scale":1.5}"#,
        )
        .unwrap();
        assert_eq!(c.growth(), 1.5);
        assert_eq!(c.max_resolution, None);
        assert_eq!(c.n_params(), c.levels().iter().map(|l| l.size as usize).sum::<usize>() * 4);
    }

    #[test]
    fn bad_values_name_their_field() {
        assert_eq!(field_of(r#"{"otype":"Frequency"}"#), "otype");
        assert_eq!(field_of(r#"{"n_levels":0}"#), "n_levels");
        assert_eq!(field_of(r#"{"n_levels":2.5}"#), "n_levels");
        assert_eq!(field_of(r#"{"n_features_per_level":3}"#), "n_features_per_level");
        assert_eq!(field_of(r#"{"n_features_per_level":"two"}"#), "n_features_per_level");
        assert_eq!(field_of(r#"{"log2_hashmap_size":31}"#), "log2_hashmap_size");
        assert_eq!(field_of(r#"{"base_resolution":0.5}"#), "base_resolution");
        assert_eq!(field_of(r#"{"max_resolution":8}"#), "max_resolution");
        assert_eq!(field_of(r#"{"per_level_scale":0.9}"#), "per_level_scale");
        assert_eq!(field_of(r#"{"per_level_scale":2,"max_resolution":4096}"#), "per_level_scale");
        assert_eq!(field_of(r#"{"interpolation":"Smoothstep"}"#), "interpolation");
        assert_eq!(field_of(r#"{"per_level_scale":1e30}"#), "per_level_scale");
        assert_eq!(field_of(r#"{"n_levls":16}"#), "n_levls");
        assert!(matches!(HashGridConfig::from_json("[1]"), Err(ConfigError { kind: ConfigErrorKind::Invalid, .. })));
        assert!(matches!(HashGridConfig::from_json("{"), Err(ConfigError { kind: ConfigErrorKind::Syntax, .. })));
        // Through serde (a composed config): the message still names the field.
        let e = serde_json::from_str::<HashGridConfig>(r#"{"n_levels":99}"#).unwrap_err().to_string();
        assert!(e.contains("n_levels"), "{e}");
    }

    #[test]
    fn describe_names_the_grid_and_its_precision() {
        let c = HashGridConfig { log2_hashmap_size: 17, table_precision: TablePrecision::F16, ..HashGridConfig::default() };
        assert_eq!(c.describe(), "16 levels x 2 features, T = 2^17, resolution 16..2048, f16 table");
    }

    #[test]
    fn table_precision_is_read_named_and_left_out_when_f32() {
        let c = HashGridConfig::from_json(r#"{"table_precision":"f16"}"#).unwrap();
        assert_eq!(c.table_precision, TablePrecision::F16);
        assert_eq!(c.config_json_roundtrip(), c);
        assert_eq!(field_of(r#"{"table_precision":"bf16"}"#), "table_precision");
        // The default's JSON is what it was before the field existed (old
        // checkpoints and fingerprints stay the same).
        let json = serde_json::to_string(&HashGridConfig::default()).unwrap();
        assert!(!json.contains("table_precision"), "{json}");
        assert_eq!("f16".parse::<TablePrecision>(), Ok(TablePrecision::F16));
        assert!("half".parse::<TablePrecision>().unwrap_err().contains("f32 or f16"));
    }

    #[test]
    fn huge_tables_are_refused() {
        let c = HashGridConfig { log2_hashmap_size: 30, n_features_per_level: 8, ..HashGridConfig::default() };
        assert!(matches!(c.validate(), Err(e) if e.path == "log2_hashmap_size"));
    }
}
