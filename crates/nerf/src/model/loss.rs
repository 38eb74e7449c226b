//! Training losses (`kernels/loss.wgsl`): L2 and Huber over N rows x C
//! channels of predicted vs target values, with an optional weight per row;
//! writes dL/dpred and reduces the loss on the device into one float.
//!
//! Definition (instant-ngp's convention, the mean over all N*C elements):
//!
//! ```text
//! L = 1/(N C) sum_r w_r sum_c l(pred_rc - target_rc),   dL/dpred_rc = w_r/(N C) l'(d_rc)
//! L2:    l(d) = d^2                                     (no 1/2, as instant-ngp)
//! Huber: l(d) = 0.5 d^2 / delta for |d| <= delta, else |d| - 0.5 delta
//! ```
//!
//! (instant-ngp's `huber_loss`; its NeRF testbed divides the Huber value by
//! 5 more, a constant Adam ignores, not applied here.) Without weights the
//! kernel reads no weight buffer: [`Loss`] binds a 1-float dummy of its own.
//!
//! Layout: `pred[r * pred_stride + c]`, `grad[r * grad_stride + c]`,
//! `target[r * C + c]`, `weight[r]`, all f32; grad entries at c >= C are
//! not written (zero them once if the consumer reads them). With
//! `pred_stride = 8, grad_stride = 4, C = 3` the loss reads the volume
//! renderer's `RayResult`s and writes its `[dL/dC, dL/dopacity]` gradient
//! directly. The loss lands in `loss_out[0]`, which [`Loss::record`] zeroes
//! first (so it is the loss of this batch alone).
//!
//! Config (tiny-cuda-nn style): `{"otype": "Huber", "delta": 0.1}` or
//! `{"otype": "L2"}`.

use serde::Deserialize;
use serde_json::Value;

use super::config::{self, config_names, f32_where, ConfigError, ConfigErrorKind};
use yamata_compute::{groups_for, Buffer, Device, Error, Recording, Result, Specialization, TypedBuffer};
use yamata_kernels::loss::Loss as LossEntry;
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

/// The kernel's parameter block: one Rust type per WGSL struct, shared with
/// the cpu device that decodes it.
pub use yamata_kernels::loss::LossParams;


pub use yamata_reference::loss::{KIND_HUBER, KIND_L2};

/// instant-ngp's Huber threshold.
pub const DEFAULT_HUBER_DELTA: f32 = 0.1;

/// Workgroups the loss uses at most (as `reduce::sum`): enough to fill any
/// device, few enough that one float atomic per group stays negligible.
pub const MAX_LOSS_GROUPS: u32 = 1024;

/// Which loss: `{"otype": "L2"}` or `{"otype": "Huber", "delta": 0.1}`
/// (`otype` case-insensitive; `delta` finite and > 0, default 0.1, and
/// only for Huber).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(try_from = "LossJson")]
pub enum LossConfig {
    L2,
    Huber { delta: f32 },
}

config_names! {
    /// `otype` of the loss.
    enum LossType { L2, Huber }
}

/// The JSON form of [`LossConfig`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LossJson {
    otype: LossType,
    #[serde(default, deserialize_with = "huber_delta")]
    delta: Option<f32>,
}

const DELTA_EXPECTED: &str = "a finite number > 0";

fn delta_ok(delta: f32) -> bool {
    delta > 0.0 && delta.is_finite()
}

fn huber_delta<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<f32>, D::Error> {
    f32_where(d, "delta", delta_ok, DELTA_EXPECTED).map(Some)
}

impl TryFrom<LossJson> for LossConfig {
    type Error = String;
    fn try_from(j: LossJson) -> std::result::Result<Self, String> {
        match (j.otype, j.delta) {
            (LossType::L2, None) => Ok(LossConfig::L2),
            (LossType::L2, Some(_)) => Err(ConfigError {
                path: "delta".into(),
                kind: ConfigErrorKind::Unknown,
                message: "unknown field for L2 (only Huber has a delta)".into(),
            }
            .to_serde::<serde_json::Error>()
            .to_string()),
            (LossType::Huber, delta) => Ok(LossConfig::Huber { delta: delta.unwrap_or(DEFAULT_HUBER_DELTA) }),
        }
    }
}

impl LossConfig {
    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(text)
    }

    pub fn from_value(v: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value(v)
    }

    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        match *self {
            LossConfig::Huber { delta } if !delta_ok(delta) => {
                Err(ConfigError::invalid("delta", format!("{delta}; expected {DELTA_EXPECTED}")))
            }
            _ => Ok(()),
        }
    }

    pub fn to_value(&self) -> Value {
        match *self {
            LossConfig::L2 => serde_json::json!({"otype": "L2"}),
            LossConfig::Huber { delta } => serde_json::json!({"otype": "Huber", "delta": delta}),
        }
    }

    fn kind_and_delta(&self) -> (u32, f32) {
        match *self {
            LossConfig::L2 => (KIND_L2, 0.0),
            LossConfig::Huber { delta } => (KIND_HUBER, delta),
        }
    }
}

/// A batch: where the kernel reads and writes (strides in floats).
#[derive(Clone, Copy, Debug)]
pub struct LossBatch<'a> {
    pub pred: &'a Buffer,
    /// Floats between rows of `pred` (>= channels).
    pub pred_stride: u32,
    /// Packed `n_rows x channels`.
    pub target: &'a Buffer,
    /// One weight per row, or `None` for all 1.
    pub weight: Option<&'a Buffer>,
    /// dL/dpred, written at `r * grad_stride + c`.
    pub grad: &'a Buffer,
    /// Floats between rows of `grad` (>= channels).
    pub grad_stride: u32,
    pub n_rows: u32,
    pub channels: u32,
}

/// The loss, built for one device.
pub struct Loss {
    kernel: TypedKernel<LossEntry<'static>>,
    config: LossConfig,
    /// Bound as the weight buffer when a batch has no weights (never read).
    no_weight: TypedBuffer<f32>,
}

impl Loss {
    pub fn new(device: &dyn Device, config: LossConfig) -> Result<Self> {
        config.validate().map_err(|e| invalid_launch(e.to_string()))?;
        Ok(Self {
            kernel: LossEntry::kernel(device, &Specialization::new())?,
            config,
            no_weight: TypedBuffer::zeroed(device, 1)?,
        })
    }

    pub fn config(&self) -> LossConfig {
        self.config
    }

    /// Number of workgroups (so of float atomics) a batch of `elements` =
    /// N*C uses: the tolerance model needs it.
    pub fn groups(&self, elements: u32) -> u32 {
        groups_for(u64::from(elements), self.workgroup_size(), MAX_LOSS_GROUPS)
    }

    pub fn workgroup_size(&self) -> u32 {
        self.kernel.workgroup_size()[0]
    }

    /// Record: zero `loss_out[0..]`, then write dL/dpred into `batch.grad`
    /// and the loss into `loss_out[0]`.
    pub fn record<'a>(&'a self, rec: &mut Recording<'a>, batch: &LossBatch<'a>, loss_out: &'a Buffer) -> Result<()> {
        let params = self.params(batch, loss_out)?;
        let groups = self.groups(batch.n_rows * batch.channels);
        let weight = batch.weight.unwrap_or(self.no_weight.buffer());
        rec.fill(loss_out, 0);
        let bindings = LossEntry {
            loss_pred: ArrayView::assume(batch.pred),
            loss_target: ArrayView::assume(batch.target),
            loss_weight: ArrayView::assume(weight),
            loss_grad: ArrayView::assume(batch.grad),
            loss_out: ArrayView::assume(loss_out),
        };
        self.kernel.dispatch(rec, &bindings, &params, [groups, 1, 1]);
        Ok(())
    }

    /// The parameter block for a batch, after checking its layout against
    /// the buffers (a bad layout is an error here, not an out-of-bounds
    /// access on a GPU).
    pub fn params(&self, batch: &LossBatch, loss_out: &Buffer) -> Result<LossParams> {
        let bad = invalid_launch;
        let (n, c) = (u64::from(batch.n_rows), u64::from(batch.channels));
        let total = n * c;
        if total >= 1 << 24 {
            return Err(bad(format!("{total} elements: the mean's divisor f32(N C) is exact only below 2^24")));
        }
        if total > 0 {
            if batch.pred_stride < batch.channels || batch.grad_stride < batch.channels {
                return Err(bad(format!(
                    "strides pred {} / grad {} below {} channels: rows would overlap",
                    batch.pred_stride, batch.grad_stride, batch.channels
                )));
            }
            let need = |what: &str, floats: u64, buf: &Buffer| {
                if buf.size() < floats * 4 || floats > u64::from(u32::MAX) {
                    Err(bad(format!("{what} needs {floats} floats, the buffer has {}", buf.size() / 4)))
                } else {
                    Ok(())
                }
            };
            need("pred", (n - 1) * u64::from(batch.pred_stride) + c, batch.pred)?;
            need("target", total, batch.target)?;
            need("grad", (n - 1) * u64::from(batch.grad_stride) + c, batch.grad)?;
            if let Some(w) = batch.weight {
                need("weight", n, w)?;
            }
        }
        if loss_out.size() < 4 {
            return Err(bad("the loss needs one float".into()));
        }
        let (kind, delta) = self.config.kind_and_delta();
        Ok(LossParams {
            n_rows: batch.n_rows,
            channels: batch.channels,
            pred_stride: batch.pred_stride,
            grad_stride: batch.grad_stride,
            kind,
            weighted: u32::from(batch.weight.is_some()),
            delta,
            pad: 0,
        })
    }
}

/// The error of a bad loss launch, named `family::entry` as the device names it.
fn invalid_launch(reason: String) -> Error {
    Error::InvalidLaunch { kernel: format!("{}::{}", LossEntry::FAMILY.family, LossEntry::NAME), reason }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_reads_tcnn_json_and_names_bad_fields() {
        assert_eq!(LossConfig::from_json(r#"{"otype":"Huber","delta":0.1}"#), Ok(LossConfig::Huber { delta: 0.1 }));
        assert_eq!(LossConfig::from_json(r#"{"otype":"huber"}"#), Ok(LossConfig::Huber { delta: 0.1 }));
        assert_eq!(LossConfig::from_json(r#"{"otype":"L2"}"#), Ok(LossConfig::L2));
        for bad in [r#"{"otype":"Huber","delta":0}"#, r#"{"otype":"Huber","delta":-1}"#, r#"{"otype":"Huber","delta":"x"}"#] {
            let e = LossConfig::from_json(bad).unwrap_err();
            assert!(e.kind == ConfigErrorKind::Invalid && e.path == "delta", "{bad}: {e}");
        }
        let e = LossConfig::from_json(r#"{"otype":"L1"}"#).unwrap_err();
        assert!(e.kind == ConfigErrorKind::Invalid && e.path == "otype", "{e}");
        let e = LossConfig::from_json(r#"{"otype":"L2","delta":0.1}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Unknown, "delta"), "{e}");
        let e = LossConfig::from_json(r#"{"delta":0.1}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Missing, "otype"), "{e}");
        for c in [LossConfig::L2, LossConfig::Huber { delta: 0.25 }] {
            assert_eq!(LossConfig::from_value(&c.to_value()), Ok(c));
        }
    }

    #[test]
    fn parameter_block_is_32_bytes_as_the_kernel_reflects() {
        let fam = yamata_kernelgen::compile(&LossEntry::FAMILY, &Specialization::new()).unwrap();
        assert_eq!(fam.interface(LossEntry::NAME).unwrap().uniform_size(), std::mem::size_of::<LossParams>() as u64);
    }
}
