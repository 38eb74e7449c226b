//! How a component stores the parameters its kernels read: the hash grid's
//! table (`table_precision`) and the MLPs' weights (`weight_precision`).

use serde::{Deserialize, Serialize};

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
