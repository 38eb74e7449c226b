//! The spherical harmonics direction encoding (`kernels/spherical_harmonics.wgsl`):
//! a unit direction -> the real SH basis up to `degree` bands (degree^2
//! values; instant-ngp uses degree 4 = 16 values), tiny-cuda-nn's constants,
//! order and signs. Forward only: directions are not learned.
//!
//! Layout: direction `s` is `dirs[s * in_stride + 0..3]` (f32, components in
//! [-1, 1], **not normalised by the kernel**: pass unit vectors; see the
//! kernel's header), its encoding `out[s * out_stride + out_offset + k]`,
//! k < degree^2. The packed layout is `in_stride = 3`, `out_stride =
//! degree^2`, `out_offset = 0`; a wider `out_stride` with an offset writes
//! the encoding straight into a concatenated network input (e.g. the color
//! MLP's `[SH(dir) | density features]` rows).
//!
//! Config (tiny-cuda-nn style): `{"otype": "SphericalHarmonics", "degree": 4}`.

use serde_json::Value;
use yamata_compute::{Buffer, Device, Error, Kernel, Recording, Result, Specialization};
use yamata_kernelgen::families::SPHERICAL_HARMONICS;

/// The kernel's parameter block: one Rust type per WGSL struct, shared with
/// the cpu device that decodes it.
pub use yamata_reference::spherical_harmonics::ShParams;


/// Degrees (bands) the kernel evaluates.
pub const DEGREES: std::ops::RangeInclusive<u32> = 1..=4;

/// A bad configuration; every variant names the field.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ShConfigError {
    #[error("SphericalHarmonics config is not valid JSON: {0}")]
    Json(String),
    #[error("SphericalHarmonics config must be a JSON object, got {0}")]
    NotAnObject(String),
    #[error("SphericalHarmonics config: unknown field `{0}` (known: otype, degree)")]
    UnknownField(String),
    #[error("SphericalHarmonics config: missing field `{0}`")]
    Missing(&'static str),
    #[error("SphericalHarmonics config: field `{field}` is {got}; expected {expected}")]
    Invalid { field: &'static str, got: String, expected: String },
}

/// `{"otype": "SphericalHarmonics", "degree": 4}` (`otype` matched
/// case-insensitively, as tiny-cuda-nn does; `degree` 1..=4, default 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShConfig {
    pub degree: u32,
}

impl Default for ShConfig {
    fn default() -> Self {
        Self { degree: 4 }
    }
}

fn describe(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

impl ShConfig {
    pub fn from_json(text: &str) -> std::result::Result<Self, ShConfigError> {
        let v: Value = serde_json::from_str(text).map_err(|e| ShConfigError::Json(e.to_string()))?;
        Self::from_value(&v)
    }

    pub fn from_value(v: &Value) -> std::result::Result<Self, ShConfigError> {
        let map = v.as_object().ok_or_else(|| ShConfigError::NotAnObject(describe(v)))?;
        if let Some(unknown) = map.keys().find(|k| !["otype", "degree"].contains(&k.as_str())) {
            return Err(ShConfigError::UnknownField(unknown.clone()));
        }
        match map.get("otype") {
            None => return Err(ShConfigError::Missing("otype")),
            Some(Value::String(s)) if s.eq_ignore_ascii_case("SphericalHarmonics") => {}
            Some(other) => {
                return Err(ShConfigError::Invalid {
                    field: "otype",
                    got: describe(other),
                    expected: "\"SphericalHarmonics\"".into(),
                })
            }
        }
        let degree = match map.get("degree") {
            None => 4,
            Some(d) => d
                .as_u64()
                .and_then(|d| u32::try_from(d).ok())
                .filter(|d| DEGREES.contains(d))
                .ok_or_else(|| ShConfigError::Invalid {
                    field: "degree",
                    got: describe(d),
                    expected: "an integer in 1..=4".into(),
                })?,
        };
        Ok(Self { degree })
    }

    pub fn validate(&self) -> std::result::Result<(), ShConfigError> {
        if DEGREES.contains(&self.degree) {
            Ok(())
        } else {
            Err(ShConfigError::Invalid { field: "degree", got: self.degree.to_string(), expected: "an integer in 1..=4".into() })
        }
    }

    pub fn to_value(&self) -> Value {
        serde_json::json!({"otype": "SphericalHarmonics", "degree": self.degree})
    }

    /// Values per direction: degree^2.
    pub fn output_width(&self) -> u32 {
        self.degree * self.degree
    }
}

/// Where the directions are read and the encoding written (in floats).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShLayout {
    /// Floats between consecutive directions (>= 3).
    pub in_stride: u32,
    /// Floats between consecutive output rows (>= out_offset + degree^2).
    pub out_stride: u32,
    /// The encoding's first float within an output row.
    pub out_offset: u32,
}

/// The encoding, built for one device.
pub struct SphericalHarmonics {
    kernel: Kernel,
    config: ShConfig,
}

impl SphericalHarmonics {
    /// Build the kernel. A bad degree is an `Error::InvalidLaunch` naming it
    /// (configs from JSON are checked by [`ShConfig::from_json`] already).
    pub fn new(device: &dyn Device, config: ShConfig) -> Result<Self> {
        config.validate().map_err(|e| Error::InvalidLaunch {
            kernel: "spherical_harmonics::encode".into(),
            reason: e.to_string(),
        })?;
        Ok(Self { kernel: device.kernel(&SPHERICAL_HARMONICS, "encode", &Specialization::new())?, config })
    }

    pub fn config(&self) -> ShConfig {
        self.config
    }

    /// Values per direction: degree^2.
    pub fn output_width(&self) -> u32 {
        self.config.output_width()
    }

    /// The packed layout: 3 floats in, degree^2 out per direction.
    pub fn packed(&self) -> ShLayout {
        ShLayout { in_stride: 3, out_stride: self.output_width(), out_offset: 0 }
    }

    /// Record the encoding of `n` directions, packed layout.
    pub fn record<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        dirs: &'a Buffer,
        out: &'a Buffer,
        n: u32,
    ) -> Result<()> {
        self.record_with_layout(rec, device, dirs, out, n, self.packed())
    }

    /// Record the encoding of `n` directions with an explicit layout. The
    /// buffers must hold every float the layout reaches, and output rows must
    /// not overlap.
    pub fn record_with_layout<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        dirs: &'a Buffer,
        out: &'a Buffer,
        n: u32,
        layout: ShLayout,
    ) -> Result<()> {
        let params = self.params(n, layout, dirs, out)?;
        rec.dispatch_items(device, &self.kernel, &[dirs, out], &params, u64::from(n));
        Ok(())
    }

    /// The parameter block for a launch, after checking the layout against
    /// the buffers (so a bad layout is an error here, not an out-of-bounds
    /// access on a GPU).
    pub fn params(&self, n: u32, layout: ShLayout, dirs: &Buffer, out: &Buffer) -> Result<ShParams> {
        let bad = |reason: String| Error::InvalidLaunch { kernel: "spherical_harmonics::encode".into(), reason };
        let width = self.output_width();
        if layout.in_stride < 3 {
            return Err(bad(format!("in_stride {} < 3 floats per direction", layout.in_stride)));
        }
        if u64::from(layout.out_offset) + u64::from(width) > u64::from(layout.out_stride) {
            return Err(bad(format!(
                "out_stride {} cannot hold {width} values at offset {}",
                layout.out_stride, layout.out_offset
            )));
        }
        if n > 0 {
            let last = u64::from(n - 1);
            let need_in = (last * u64::from(layout.in_stride) + 3) * 4;
            let need_out = (last * u64::from(layout.out_stride) + u64::from(layout.out_offset) + u64::from(width)) * 4;
            if dirs.size() < need_in {
                return Err(bad(format!("{n} directions need {need_in} bytes, the buffer has {}", dirs.size())));
            }
            if out.size() < need_out {
                return Err(bad(format!("{n} encodings need {need_out} bytes, the buffer has {}", out.size())));
            }
            // Indices are u32 in the kernel.
            if need_in / 4 > u64::from(u32::MAX) || need_out / 4 > u64::from(u32::MAX) {
                return Err(bad("more than 2^32 floats: indices would wrap".into()));
            }
        }
        Ok(ShParams {
            n,
            degree: self.config.degree,
            in_stride: layout.in_stride,
            out_stride: layout.out_stride,
            out_offset: layout.out_offset,
            pad: [0; 3],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_reads_tcnn_json_and_names_bad_fields() {
        assert_eq!(ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":4}"#), Ok(ShConfig { degree: 4 }));
        assert_eq!(ShConfig::from_json(r#"{"otype":"sphericalharmonics","degree":2}"#), Ok(ShConfig { degree: 2 }));
        assert_eq!(ShConfig::from_json(r#"{"otype":"SphericalHarmonics"}"#), Ok(ShConfig { degree: 4 }));
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":5}"#).unwrap_err();
        assert!(matches!(e, ShConfigError::Invalid { field: "degree", .. }), "{e}");
        assert!(e.to_string().contains("degree"));
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":0}"#).unwrap_err();
        assert!(matches!(e, ShConfigError::Invalid { field: "degree", .. }));
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":2.5}"#).unwrap_err();
        assert!(matches!(e, ShConfigError::Invalid { field: "degree", .. }));
        let e = ShConfig::from_json(r#"{"otype":"Frequency","degree":4}"#).unwrap_err();
        assert!(matches!(e, ShConfigError::Invalid { field: "otype", .. }));
        assert_eq!(ShConfig::from_json(r#"{"degree":4}"#), Err(ShConfigError::Missing("otype")));
        assert_eq!(
            ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degre":4}"#),
            Err(ShConfigError::UnknownField("degre".into()))
        );
        assert!(matches!(ShConfig::from_json("[4]"), Err(ShConfigError::NotAnObject(_))));
        assert!(matches!(ShConfig::from_json("{"), Err(ShConfigError::Json(_))));
        let c = ShConfig { degree: 3 };
        assert_eq!(ShConfig::from_value(&c.to_value()), Ok(c));
        assert_eq!(c.output_width(), 9);
    }

    #[test]
    fn parameter_block_is_32_bytes_as_the_kernel_reflects() {
        let fam = yamata_kernelgen::compile(&SPHERICAL_HARMONICS, &Specialization::new()).unwrap();
        let iface = fam.interface("encode").unwrap();
        assert_eq!(iface.uniform_size(), std::mem::size_of::<ShParams>() as u64);
    }
}
