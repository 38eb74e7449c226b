//! Adam, fused on the device (`kernels/adam.wgsl`): one dispatch per
//! parameter group per step reads params, grads and both moments, writes the
//! updated three and clears the gradients for the next step.
//!
//! Per element at step t = 1, 2, ... (tiny-cuda-nn's `adam_step`):
//!
//! ```text
//! g  = grad + l2_reg p                          (groups with `l2_reg: true`: MLP weights)
//! m  = beta1 m + (1 - beta1) g
//! v  = beta2 v + (1 - beta2) g^2
//! p -= lr_t m / (sqrt(v) + eps),   lr_t = lr sqrt(1 - beta2^t) / (1 - beta1^t)
//! ```
//!
//! - The bias correction is folded into `lr_t`, computed here in f64 from
//!   the step counter and passed to the kernel (eps is not bias-corrected,
//!   as in tiny-cuda-nn). Unlike tiny-cuda-nn, whose sparse parameters each
//!   count their own steps, there is one counter per optimizer: an entry of
//!   a sparse group that was skipped k times is corrected as of step t, not
//!   t - k (the correction only matters in the first ~100 steps).
//! - The second-moment buffer holds `r = sqrt(v)`, so gradients from 1e-30
//!   to 1e30 stay finite (see the kernel's header).
//! - Sparse groups (the hash table, `sparse: true`): elements whose gradient
//!   is exactly 0 are left untouched (param and moments).
//! - Gradients: every non-zero gradient element is set to 0 by the step, so
//!   the buffers are ready for the next accumulation.
//!
//! Config (tiny-cuda-nn style):
//! `{"otype": "Adam", "learning_rate": 1e-2, "beta1": 0.9, "beta2": 0.99, "epsilon": 1e-15, "l2_reg": 1e-6}`
//! (every field but `otype` optional, with these instant-ngp defaults).
//! The learning rate can be changed per step ([`Adam::set_learning_rate`]);
//! a decay schedule belongs to the trainer.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use serde::Deserialize;
use serde_json::Value;

use super::config::{self, config_names, ConfigError};
use super::error::{Component, ModelError};
use yamata_compute::{Buffer, Device, Recording, Specialization, TypedBuffer};
use yamata_kernels::adam::{Update, UpdateBlocks, UpdateHalf, UpdateHalfBlocks, UpdateQuads};
use yamata_kernels::{ArrayView, Bindings, EntryPoint, TypedKernel};

/// The kernel's parameter block: one Rust type per WGSL struct, shared with
/// the cpu device that decodes it.
pub use yamata_kernels::adam::AdamParams;


pub use yamata_reference::adam::bias_corrected_lr;

/// The grid of a loop-free kernel that numbers its workgroups
/// `x + y * groups.x` (Adam's update): `blocks`
/// workgroups as `[x, ceil(blocks / x), 1]`, x capped at the device's
/// limit. PoCL vectorises a kernel across invocations only where its body
/// has no loop of unknown trip count (a grid-stride loop is one), hence no
/// loop; every device allows at least 65535 per dimension, so any u32
/// element count fits (a grid past the device's limit is refused when
/// submitted, never silently short).
pub(crate) fn block_grid(device: &dyn Device, blocks: u64) -> [u32; 3] {
    let max_x = u64::from(device.info().caps.max_workgroups[0].max(1));
    let x = blocks.clamp(1, max_x);
    [x as u32, u32::try_from(blocks.div_ceil(x)).unwrap_or(u32::MAX), 1]
}

/// How a step covers a group: the three shapes of `kernels/adam.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateShape {
    /// One guarded dispatch per group (`update`, `update_half`): spare
    /// invocations return and skipped elements are not written. GPUs.
    Guarded,
    /// The group's whole workgroups straight-line (`update_blocks`,
    /// `update_half_blocks`: nothing guarded, every value stored), the few
    /// left over guarded. CPU drivers that vectorise a workgroup (PoCL),
    /// where the guard turns every load and store of the vectorised body
    /// into a masked one (measured: docs/design.md, "Adam in whole blocks").
    WholeBlocks,
    /// Four elements an invocation, each buffer accessed as `vec4<f32>`
    /// (`update_quads`), guarded; the group's last n % 4 elements (and
    /// groups with a half copy) as `Guarded`. llvmpipe, whose JIT accesses
    /// memory one lane at a time in a loop over the 8 lanes, once per
    /// access: a vec4 is one loop for four floats.
    Quads,
}

impl UpdateShape {
    /// The shape for a device: `WholeBlocks` on CPU drivers but llvmpipe,
    /// `Quads` on llvmpipe (`adam step dense+sparse` on lavapipe: 45.1 ms
    /// guarded against 16.1 in quads; the whole-block shape was slower
    /// than the guarded one there, 66.7 against 49.8 ms a training step's
    /// Adam, as it stores every value back: docs/design.md, "Adam in
    /// quads on llvmpipe"), `Guarded` on GPUs (on PoCL whole blocks
    /// against guarded: 2.3 against 7.7 ms).
    pub fn for_device(info: &yamata_compute::DeviceInfo) -> Self {
        match info.device_type {
            yamata_compute::DeviceType::Cpu if info.is_llvmpipe() => Self::Quads,
            yamata_compute::DeviceType::Cpu => Self::WholeBlocks,
            _ => Self::Guarded,
        }
    }
}

/// The straight-line part of a group of `units` work units (elements, or
/// complete pairs) in workgroups of `block`: the grid of whole workgroups
/// (`[x, y, 1]`, every one of its `x * y` workgroups inside the group,
/// within `max_workgroups` on both axes) and the units it covers, or None
/// when there is no whole workgroup. The units past it go to the guarded
/// kernel.
pub(crate) fn whole_block_grid(max_workgroups: [u32; 3], units: u64, block: u64) -> Option<([u32; 3], u64)> {
    let whole = units / block.max(1);
    let max_x = u64::from(max_workgroups[0].max(1));
    let x = whole.min(max_x);
    if x == 0 {
        return None;
    }
    let y = (whole / x).min(u64::from(max_workgroups[1].max(1)));
    Some(([x as u32, y as u32, 1], x * y * block))
}

/// A group's work units (elements, or pairs with a half copy).
struct Units {
    /// Units the straight-line kernel may take (complete pairs only).
    whole: u64,
    all: u64,
    /// Elements per unit (`AdamParams.first` counts elements).
    elements_each: u64,
}

/// Record one group's step, a unit per invocation: the whole workgroups
/// of units to `straight` when given ([`whole_block_grid`]), the units
/// after them to `guarded` (from `first`, [`block_grid`]).
fn record_shaped<'a, S: Bindings<'a>, G: Bindings<'a>>(
    rec: &mut Recording<'a>,
    device: &dyn Device,
    straight: Option<(&'a TypedKernel<S::Entry>, S)>,
    guarded: (&'a TypedKernel<G::Entry>, G),
    params: AdamParams,
    units: Units,
) where
    S::Entry: EntryPoint<Params = AdamParams>,
    G::Entry: EntryPoint<Params = AdamParams>,
{
    let mut done = 0;
    if let Some((kernel, bindings)) = straight {
        let block = u64::from(kernel.workgroup_size()[0]);
        if let Some((grid, covered)) = whole_block_grid(device.info().caps.max_workgroups, units.whole, block) {
            kernel.dispatch(rec, &bindings, &params, grid);
            done = covered;
        }
    }
    let blocks = (units.all - done).div_ceil(u64::from(guarded.0.workgroup_size()[0]));
    if blocks > 0 {
        let params = AdamParams { first: (done * units.elements_each) as u32, ..params };
        guarded.0.dispatch(rec, &guarded.1, &params, block_grid(device, blocks));
    }
}

/// Adam's hyperparameters (instant-ngp's defaults), read from
/// `{"otype": "Adam", "learning_rate": 1e-2, "beta1": 0.9, "beta2": 0.99,
/// "epsilon": 1e-15, "l2_reg": 1e-6}` (`otype` case-insensitive; every
/// other field optional, checked as [`AdamConfig::validate`] says).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(from = "AdamJson")]
pub struct AdamConfig {
    pub learning_rate: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    /// Weight decay added to the gradients of groups with `l2_reg: true`.
    pub l2_reg: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { learning_rate: 1e-2, beta1: 0.9, beta2: 0.99, epsilon: 1e-15, l2_reg: 1e-6 }
    }
}

config_names! {
    /// `otype` of the optimizer.
    enum AdamType { Adam }
}

/// The JSON form of [`AdamConfig`]: each field checked where it is read.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AdamJson {
    #[allow(dead_code)]
    otype: AdamType,
    #[serde(default = "defaults::learning_rate", deserialize_with = "checks::learning_rate")]
    learning_rate: f32,
    #[serde(default = "defaults::beta1", deserialize_with = "checks::beta1")]
    beta1: f32,
    #[serde(default = "defaults::beta2", deserialize_with = "checks::beta2")]
    beta2: f32,
    #[serde(default = "defaults::epsilon", deserialize_with = "checks::epsilon")]
    epsilon: f32,
    #[serde(default = "defaults::l2_reg", deserialize_with = "checks::l2_reg")]
    l2_reg: f32,
}

impl From<AdamJson> for AdamConfig {
    fn from(j: AdamJson) -> Self {
        Self { learning_rate: j.learning_rate, beta1: j.beta1, beta2: j.beta2, epsilon: j.epsilon, l2_reg: j.l2_reg }
    }
}

mod defaults {
    use super::AdamConfig;
    pub fn learning_rate() -> f32 {
        AdamConfig::default().learning_rate
    }
    pub fn beta1() -> f32 {
        AdamConfig::default().beta1
    }
    pub fn beta2() -> f32 {
        AdamConfig::default().beta2
    }
    pub fn epsilon() -> f32 {
        AdamConfig::default().epsilon
    }
    pub fn l2_reg() -> f32 {
        AdamConfig::default().l2_reg
    }
}

/// The ranges of [`AdamConfig::validate`], one per field.
mod checks {

    pub const NON_NEGATIVE: &str = "a finite number >= 0";
    pub const BETA: &str = "a number in [0, 1)";
    pub const POSITIVE: &str = "a finite number > 0";

    pub fn non_negative(v: f32) -> bool {
        v.is_finite() && v >= 0.0
    }
    pub fn beta_ok(v: f32) -> bool {
        (0.0..1.0).contains(&v)
    }
    pub fn positive(v: f32) -> bool {
        v.is_finite() && v > 0.0
    }

    crate::model::config::field_readers! {
        learning_rate: f32_where -> f32, non_negative, NON_NEGATIVE;
        beta1: f32_where -> f32, beta_ok, BETA;
        beta2: f32_where -> f32, beta_ok, BETA;
        epsilon: f32_where -> f32, positive, POSITIVE;
        l2_reg: f32_where -> f32, non_negative, NON_NEGATIVE;
    }
}

impl AdamConfig {
    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(text)
    }

    pub fn from_value(v: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value(v)
    }

    /// learning_rate and l2_reg finite and >= 0; beta1, beta2 in [0, 1);
    /// epsilon finite and > 0 (it keeps the step finite where the second
    /// moment is 0).
    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        use checks::*;
        use config::check;
        check("learning_rate", self.learning_rate, non_negative, NON_NEGATIVE)?;
        check("beta1", self.beta1, beta_ok, BETA)?;
        check("beta2", self.beta2, beta_ok, BETA)?;
        check("epsilon", self.epsilon, positive, POSITIVE)?;
        check("l2_reg", self.l2_reg, non_negative, NON_NEGATIVE)?;
        Ok(())
    }

    pub fn to_value(&self) -> Value {
        serde_json::json!({
            "otype": "Adam",
            "learning_rate": self.learning_rate,
            "beta1": self.beta1,
            "beta2": self.beta2,
            "epsilon": self.epsilon,
            "l2_reg": self.l2_reg,
        })
    }
}

/// One group of parameters the optimizer updates: its buffers (shared with
/// the model component that owns them) and how it is treated.
#[derive(Clone, Debug)]
pub struct ParamGroup {
    /// For messages.
    pub name: String,
    /// `len` f32 parameters.
    pub params: Buffer,
    /// `len` f32 gradients (accumulated by the backward; cleared by the step).
    pub grads: Buffer,
    pub len: u32,
    /// Apply the config's `l2_reg` (MLP weights: true; the hash table: false).
    pub l2_reg: bool,
    /// Lazy update: skip elements whose gradient is exactly 0 (the hash table).
    pub sparse: bool,
    /// A binary16 copy of the parameters (`ceil(len / 2)` u32, the f16
    /// storage's layout) that the step keeps in step with them
    /// (`update_half`: the words of the pairs it changes are rewritten in
    /// the same pass).
    pub half_copy: Option<Buffer>,
}

impl ParamGroup {
    /// MLP weights: dense, with weight decay.
    pub fn mlp(name: impl Into<String>, params: Buffer, grads: Buffer, len: u32) -> Self {
        Self { name: name.into(), params, grads, len, l2_reg: true, sparse: false, half_copy: None }
    }

    /// A hash table: sparse, no weight decay.
    pub fn hash_table(name: impl Into<String>, params: Buffer, grads: Buffer, len: u32) -> Self {
        Self { name: name.into(), params, grads, len, l2_reg: false, sparse: true, half_copy: None }
    }

    /// Keep `copy` (binary16 pairs) in step with the parameters.
    pub fn with_half_copy(mut self, copy: Option<Buffer>) -> Self {
        self.half_copy = copy;
        self
    }
}

struct Group {
    spec: ParamGroup,
    m: TypedBuffer<f32>,
    /// sqrt(v).
    r: TypedBuffer<f32>,
}

/// The optimizer: moments for each group and the step counter.
///
/// Recording a step borrows the optimizer (the recording refers to its
/// kernel and moment buffers), so the counter and the learning rate are
/// interior-mutable: many steps, each with its own learning rate, can be
/// recorded into one submission.
pub struct Adam {
    kernel: TypedKernel<Update<'static>>,
    /// Built when a group has a half copy.
    kernel_half: Option<TypedKernel<UpdateHalf<'static>>>,
    /// The straight-line kernels, built for [`UpdateShape::WholeBlocks`]
    /// (the half one when a group has a half copy).
    kernel_blocks: Option<TypedKernel<UpdateBlocks<'static>>>,
    kernel_half_blocks: Option<TypedKernel<UpdateHalfBlocks<'static>>>,
    /// Built for [`UpdateShape::Quads`].
    kernel_quads: Option<TypedKernel<UpdateQuads<'static>>>,
    shape: UpdateShape,
    config: AdamConfig,
    /// f32 bits of the current learning rate.
    learning_rate: AtomicU32,
    /// Steps recorded so far.
    steps: AtomicU64,
    groups: Vec<Group>,
}

impl Adam {
    /// Moments start at 0, the counter at 0 (the first recorded step is t = 1).
    /// The step's shape is the device's ([`UpdateShape::for_device`]).
    pub fn new(device: &dyn Device, config: AdamConfig, groups: Vec<ParamGroup>) -> std::result::Result<Self, ModelError> {
        Self::with_shape(device, config, groups, UpdateShape::for_device(device.info()))
    }

    /// The same with the step's shape chosen (conformance runs both on
    /// every device).
    pub fn with_shape(
        device: &dyn Device,
        config: AdamConfig,
        groups: Vec<ParamGroup>,
        shape: UpdateShape,
    ) -> std::result::Result<Self, ModelError> {
        config.validate().map_err(ModelError::config(Component::Adam))?;
        let mut out = Vec::with_capacity(groups.len());
        for spec in groups {
            let need = u64::from(spec.len) * 4;
            for (buffer, b) in [("params", &spec.params), ("grads", &spec.grads)] {
                if b.size() < need {
                    let group = spec.name.clone();
                    return Err(ModelError::GroupTooSmall { group, buffer, len: spec.len, need, have: b.size() });
                }
            }
            if spec.params.same(&spec.grads) {
                return Err(ModelError::GroupAliased { group: spec.name.clone() });
            }
            if let Some(copy) = &spec.half_copy {
                let need = u64::from(spec.len).div_ceil(2) * 4;
                if copy.size() < need {
                    let group = spec.name.clone();
                    return Err(ModelError::GroupTooSmall { group, buffer: "half_copy", len: spec.len, need, have: copy.size() });
                }
            }
            // Whole 16-byte quads (update_quads' view of them binds whole
            // buffers); the spare floats are never read or saved.
            let spare = (spec.len as usize).next_multiple_of(4) - spec.len as usize;
            let m = TypedBuffer::zeroed_with_spare(device, spec.len as usize, spare)?;
            let r = TypedBuffer::zeroed_with_spare(device, spec.len as usize, spare)?;
            out.push(Group { spec, m, r });
        }
        let any_half = out.iter().any(|g| g.spec.half_copy.is_some());
        let blocks = shape == UpdateShape::WholeBlocks;
        let spec = Specialization::new();
        Ok(Self {
            kernel: Update::kernel(device, &spec)?,
            kernel_half: if any_half { Some(UpdateHalf::kernel(device, &spec)?) } else { None },
            kernel_blocks: if blocks { Some(UpdateBlocks::kernel(device, &spec)?) } else { None },
            kernel_half_blocks: if blocks && any_half { Some(UpdateHalfBlocks::kernel(device, &spec)?) } else { None },
            kernel_quads: if shape == UpdateShape::Quads { Some(UpdateQuads::kernel(device, &spec)?) } else { None },
            shape,
            learning_rate: AtomicU32::new(config.learning_rate.to_bits()),
            steps: AtomicU64::new(0),
            config,
            groups: out,
        })
    }

    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// The learning rate the next recorded step uses.
    pub fn learning_rate(&self) -> f32 {
        f32::from_bits(self.learning_rate.load(Ordering::Relaxed))
    }

    /// Set the learning rate for the steps recorded from now on (the
    /// trainer's decay schedule calls this); finite and >= 0.
    pub fn set_learning_rate(&self, lr: f32) -> std::result::Result<(), ConfigError> {
        config::check("learning_rate", lr, checks::non_negative, checks::NON_NEGATIVE)?;
        self.learning_rate.store(lr.to_bits(), Ordering::Relaxed);
        Ok(())
    }

    /// Steps recorded so far (the last recorded step's t).
    pub fn step(&self) -> u64 {
        self.steps.load(Ordering::Relaxed)
    }

    /// Set the counter (restoring a checkpoint): the next step is `steps + 1`.
    pub fn set_step(&self, steps: u64) {
        self.steps.store(steps, Ordering::Relaxed);
    }

    pub fn groups(&self) -> impl Iterator<Item = &ParamGroup> {
        self.groups.iter().map(|g| &g.spec)
    }

    /// The moment buffers of group `index`: (m, r = sqrt(v)).
    pub fn moments(&self, index: usize) -> Option<(&TypedBuffer<f32>, &TypedBuffer<f32>)> {
        self.groups.get(index).map(|g| (&g.m, &g.r))
    }

    /// The parameter block group `index` gets at step `t` with learning rate `lr`.
    pub fn params_for(&self, index: usize, t: u64, lr: f32) -> Option<AdamParams> {
        let g = self.groups.get(index)?;
        let c = &self.config;
        Some(AdamParams {
            n: g.spec.len,
            sparse: u32::from(g.spec.sparse),
            lr_t: bias_corrected_lr(f64::from(lr), f64::from(c.beta1), f64::from(c.beta2), t.max(1)) as f32,
            beta1: c.beta1,
            beta2: c.beta2,
            epsilon: c.epsilon,
            weight_decay: if g.spec.l2_reg { c.l2_reg } else { 0.0 },
            first: 0,
        })
    }

    /// The step's shape.
    pub fn shape(&self) -> UpdateShape {
        self.shape
    }

    /// Record one step of every group at the current learning rate, and
    /// advance the counter: submit what you record. Returns the step's t.
    /// Per group, an invocation per element (per pair with a half copy):
    /// [`UpdateShape::Guarded`] one dispatch ([`block_grid`]);
    /// [`UpdateShape::WholeBlocks`] the whole workgroups straight-line
    /// ([`whole_block_grid`]) and a guarded dispatch for the rest;
    /// [`UpdateShape::Quads`] the whole quads four elements an invocation
    /// and a guarded dispatch for the last n % 4.
    pub fn record_step<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device) -> u64 {
        let t = self.steps.fetch_add(1, Ordering::Relaxed) + 1;
        let lr = self.learning_rate();
        for (i, g) in self.groups.iter().enumerate() {
            if g.spec.len == 0 {
                continue;
            }
            let Some(params) = self.params_for(i, t, lr) else { continue };
            let n = u64::from(g.spec.len);
            let bindings = Update {
                adam_param: ArrayView::assume(&g.spec.params),
                adam_grad: ArrayView::assume(&g.spec.grads),
                adam_m: &g.m,
                adam_r: &g.r,
            };
            match (&g.spec.half_copy, &self.kernel_half) {
                (Some(copy), Some(kernel)) => {
                    let b = UpdateHalf {
                        ah_param: bindings.adam_param,
                        ah_grad: bindings.adam_grad,
                        ah_m: bindings.adam_m,
                        ah_r: bindings.adam_r,
                        ah_half: ArrayView::assume(copy),
                    };
                    let straight = self.kernel_half_blocks.as_ref().map(|k| {
                        let sb = UpdateHalfBlocks { ah_param: b.ah_param, ah_grad: b.ah_grad, ah_m: b.ah_m, ah_r: b.ah_r, ah_half: b.ah_half };
                        (k, sb)
                    });
                    // Pairs; the straight-line part takes complete ones only.
                    let units = Units { whole: n / 2, all: n.div_ceil(2), elements_each: 2 };
                    record_shaped(rec, device, straight, (kernel, b), params, units);
                }
                // Quads where the caller's buffers are whole quads (a view
                // of vec4s binds a whole buffer), else guarded.
                _ if self.kernel_quads.is_some() && [&g.spec.params, &g.spec.grads].iter().all(|b| b.size() % 16 == 0) => {
                    let quads = n / 4;
                    if let Some(kernel) = self.kernel_quads.as_ref().filter(|_| quads > 0) {
                        let b = UpdateQuads {
                            aq_param: ArrayView::assume(&g.spec.params),
                            aq_grad: ArrayView::assume(&g.spec.grads),
                            aq_m: ArrayView::assume(g.m.buffer()),
                            aq_r: ArrayView::assume(g.r.buffer()),
                        };
                        let blocks = quads.div_ceil(u64::from(kernel.workgroup_size()[0]));
                        kernel.dispatch(rec, &b, &params, block_grid(device, blocks));
                    }
                    let rest = n - 4 * quads;
                    if rest > 0 {
                        let blocks = rest.div_ceil(u64::from(self.kernel.workgroup_size()[0]));
                        let params = AdamParams { first: (4 * quads) as u32, ..params };
                        self.kernel.dispatch(rec, &bindings, &params, block_grid(device, blocks));
                    }
                }
                _ => {
                    let straight = self.kernel_blocks.as_ref().map(|k| {
                        let sb = UpdateBlocks {
                            adam_param: bindings.adam_param,
                            adam_grad: bindings.adam_grad,
                            adam_m: bindings.adam_m,
                            adam_r: bindings.adam_r,
                        };
                        (k, sb)
                    });
                    let units = Units { whole: n, all: n, elements_each: 1 };
                    record_shaped(rec, device, straight, (&self.kernel, bindings), params, units);
                }
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ConfigErrorKind;
    use yamata_compute::{BackendKind, Capabilities, DeviceInfo, DeviceType};

    fn info(backend: BackendKind, name: &str, device_type: DeviceType) -> DeviceInfo {
        let caps = Capabilities {
            subgroup_size: None,
            max_workgroup_invocations: 256,
            max_workgroup_size: [256, 256, 64],
            max_workgroups: [65535; 3],
            shared_memory_bytes: 32768,
            max_buffer_bytes: 1 << 30,
            float_atomics: false,
            f16: false,
            cooperative_matrix: false,
            timestamps: false,
        };
        DeviceInfo { backend, name: name.into(), device_type, driver: String::new(), caps }
    }

    #[test]
    fn whole_blocks_on_cpu_drivers_quads_on_llvmpipe() {
        let pocl = info(BackendKind::OpenCl, "pthread-haswell-AMD EPYC", DeviceType::Cpu);
        assert_eq!(UpdateShape::for_device(&pocl), UpdateShape::WholeBlocks);
        for backend in [BackendKind::Vulkan, BackendKind::Wgpu] {
            let lavapipe = info(backend, "llvmpipe (LLVM 15.0.6, 256 bits)", DeviceType::Cpu);
            assert!(lavapipe.is_llvmpipe());
            assert_eq!(UpdateShape::for_device(&lavapipe), UpdateShape::Quads, "{backend:?}");
        }
        let gpu = info(BackendKind::Vulkan, "NVIDIA H100", DeviceType::DiscreteGpu);
        assert_eq!(UpdateShape::for_device(&gpu), UpdateShape::Guarded);
    }

    #[test]
    fn config_reads_tcnn_json_and_names_bad_fields() {
        let c = AdamConfig::from_json(
            r#"{"otype":"Adam","learning_rate":1e-2,"beta1":0.9,"beta2":0.99,"epsilon":1e-15,"l2_reg":1e-6}"#,
        )
        .unwrap();
        assert_eq!(c, AdamConfig::default());
        assert_eq!(AdamConfig::from_json(r#"{"otype":"adam"}"#), Ok(AdamConfig::default()));
        assert_eq!(AdamConfig::from_value(&c.to_value()), Ok(c));
        for (json, field) in [
            (r#"{"otype":"Adam","beta1":1.0}"#, "beta1"),
            (r#"{"otype":"Adam","beta2":-0.1}"#, "beta2"),
            (r#"{"otype":"Adam","epsilon":0}"#, "epsilon"),
            (r#"{"otype":"Adam","learning_rate":-1}"#, "learning_rate"),
            (r#"{"otype":"Adam","l2_reg":"big"}"#, "l2_reg"),
            (r#"{"otype":"Sgd"}"#, "otype"),
        ] {
            match AdamConfig::from_json(json) {
                Err(e) if e.kind == ConfigErrorKind::Invalid => assert_eq!(e.path, field, "{json}"),
                other => panic!("{json}: {other:?}"),
            }
        }
        let e = AdamConfig::from_json(r#"{"otype":"Adam","lr":1}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Unknown, "lr"), "{e}");
        let e = AdamConfig::from_json(r#"{"beta1":0.9}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Missing, "otype"), "{e}");
    }

    #[test]
    fn whole_blocks_stay_inside_the_group_and_leave_the_rest_guarded() {
        // Fewer units than a workgroup: no straight-line part.
        assert_eq!(whole_block_grid([65535, 65535, 65535], 255, 256), None);
        // One row: every whole workgroup, the 3 left over for the guard.
        assert_eq!(whole_block_grid([65535, 65535, 65535], 4099, 256), Some(([16, 1, 1], 4096)));
        // Past the x limit: a 2-D grid of whole rows only (7 x 2 of the 16).
        assert_eq!(whole_block_grid([7, 65535, 65535], 4099, 256), Some(([7, 2, 1], 14 * 256)));
        // The y limit caps it too.
        assert_eq!(whole_block_grid([7, 1, 1], 4099, 256), Some(([7, 1, 1], 7 * 256)));
        for (max, units) in [([3u32, 2, 1], 10_000u64), ([65535, 65535, 1], 1 << 22), ([1, 1, 1], 257)] {
            let (grid, covered) = whole_block_grid(max, units, 256).unwrap_or(([0, 0, 1], 0));
            assert!(covered <= units && covered == u64::from(grid[0]) * u64::from(grid[1]) * 256, "{max:?} {units}");
            assert!(grid[0] <= max[0] && grid[1] <= max[1], "{max:?} {units}");
        }
    }

    #[test]
    fn bias_correction_matches_the_formula() {
        let (b1, b2) = (f64::from(0.9f32), f64::from(0.99f32));
        for t in [1u64, 2, 10, 1000, 100_000] {
            let want = 1e-2 * (1.0 - b2.powi(t as i32)).sqrt() / (1.0 - b1.powi(t as i32));
            assert!((bias_corrected_lr(1e-2, b1, b2, t) - want).abs() <= 1e-15 * want, "t = {t}");
        }
    }

    #[test]
    fn parameter_block_is_32_bytes_as_the_kernel_reflects() {
        let fam = yamata_kernelgen::compile(&Update::FAMILY, &Specialization::new()).unwrap();
        assert_eq!(fam.interface(Update::NAME).unwrap().uniform_size(), std::mem::size_of::<AdamParams>() as u64);
    }
}
