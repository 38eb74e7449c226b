//! How a component stores the parameters its kernels read: the hash grid's
//! table (`table_precision`) and the MLPs' weights (`weight_precision`).

use serde::{Deserialize, Serialize};
use yamata_compute::{Device, Recording, TypedBuffer};
use yamata_kernels::ops::primitives::HalfPacker;

use super::error::{Component, ModelError};

/// `f16` is tiny-cuda-nn's half-precision parameters (its default on
/// GPUs): the kernels read each value as an IEEE binary16 (common/half's
/// pairs, `ceil(n / 2)` u32) and compute in f32; the gradients, the
/// optimizer and the master copy stay f32 (mixed precision: Micikevicius
/// et al. 2018, which the optimizer's `update_half` keeps in step), so the
/// only new error is the storage's rounding, below 2^-10 of each value
/// (2^-24 under 2^-14), and half the parameters' bytes cross memory.
/// `f32` (the default) reads the master copy itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StoragePrecision {
    #[default]
    F32,
    F16,
}

impl StoragePrecision {
    pub fn is_f32(&self) -> bool {
        *self == StoragePrecision::F32
    }

    /// The config's spelling (`"f32"`, `"f16"`).
    pub fn name(self) -> &'static str {
        match self {
            StoragePrecision::F32 => "f32",
            StoragePrecision::F16 => "f16",
        }
    }
}

impl std::str::FromStr for StoragePrecision {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        [StoragePrecision::F32, StoragePrecision::F16]
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("`{s}`: expected f32 or f16"))
    }
}

/// The f16 storage's copy of a component's f32 master array: `ceil(n / 2)`
/// u32 words of binary16 pairs (common/half's layout: value i is half
/// i % 2 of word i / 2), which the component's kernels read instead of the
/// master. The copy must follow every write of the master: the optimizer's
/// `update_half` keeps it in step itself; anything else that writes the
/// master (init, a checkpoint's load, a host upload) refreshes it here.
pub(crate) struct HalfCopy {
    pairs: TypedBuffer<u32>,
    packer: HalfPacker,
    n: u32,
}

impl HalfCopy {
    /// `component`'s copy of `n` values with `precision` f16; none with f32.
    pub(crate) fn for_precision(device: &dyn Device, component: Component, precision: StoragePrecision, n: usize) -> Result<Option<Self>, ModelError> {
        if precision.is_f32() {
            return Ok(None);
        }
        let n_values = u32::try_from(n).map_err(|_| ModelError::IndexOverflow { component, what: format!("{n} f16 parameters") })?;
        Ok(Some(Self { pairs: TypedBuffer::zeroed(device, n.div_ceil(2))?, packer: HalfPacker::new(device)?, n: n_values }))
    }

    /// The pairs the kernels read.
    pub(crate) fn pairs(&self) -> &TypedBuffer<u32> {
        &self.pairs
    }

    /// Record repacking the copy from `master` (its first `n` values).
    pub(crate) fn record_refresh<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, master: &'a TypedBuffer<f32>) {
        self.packer.record(rec, device, master, &self.pairs, self.n);
    }

    /// Repack the copy from `master` now (after a host upload).
    pub(crate) fn refresh(&self, device: &dyn Device, master: &TypedBuffer<f32>) -> Result<(), ModelError> {
        let mut rec = Recording::new();
        self.record_refresh(&mut rec, device, master);
        rec.submit(device, Default::default())?;
        Ok(())
    }
}
