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

use serde::Deserialize;
use serde_json::Value;

use super::config::{self, config_names, u32_where, ConfigError};
use yamata_compute::{Buffer, Device, Error, Recording, Result, Specialization};
use yamata_kernels::spherical_harmonics::Encode;
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

/// The kernel's parameter block: one Rust type per WGSL struct, shared with
/// the cpu device that decodes it.
pub use yamata_kernels::spherical_harmonics::ShParams;


/// Degrees (bands) the kernel evaluates.
pub const DEGREES: std::ops::RangeInclusive<u32> = 1..=4;

config_names! {
    /// `otype` of the encoding.
    enum ShType { SphericalHarmonics }
}

/// `{"otype": "SphericalHarmonics", "degree": 4}` (`otype` matched
/// case-insensitively, as tiny-cuda-nn does; `degree` 1..=4, default 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(from = "ShJson")]
pub struct ShConfig {
    pub degree: u32,
}

/// The JSON form of [`ShConfig`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ShJson {
    #[allow(dead_code)]
    otype: ShType,
    #[serde(default = "default_degree", deserialize_with = "degree")]
    degree: u32,
}

impl From<ShJson> for ShConfig {
    fn from(j: ShJson) -> Self {
        Self { degree: j.degree }
    }
}

fn default_degree() -> u32 {
    ShConfig::default().degree
}

fn degree<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<u32, D::Error> {
    u32_where(d, "degree", |n| DEGREES.contains(&n), DEGREES_EXPECTED)
}

const DEGREES_EXPECTED: &str = "an integer in 1..=4";

impl Default for ShConfig {
    fn default() -> Self {
        Self { degree: 4 }
    }
}

impl ShConfig {
    pub fn from_json(text: &str) -> std::result::Result<Self, ConfigError> {
        config::from_json(text)
    }

    pub fn from_value(v: &Value) -> std::result::Result<Self, ConfigError> {
        config::from_value(v)
    }

    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        if DEGREES.contains(&self.degree) {
            Ok(())
        } else {
            Err(ConfigError::invalid("degree", format!("{}; expected {DEGREES_EXPECTED}", self.degree)))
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
    kernel: TypedKernel<Encode<'static>>,
    config: ShConfig,
}

impl SphericalHarmonics {
    /// Build the kernel. A bad degree is an `Error::InvalidLaunch` naming it
    /// (configs from JSON are checked by [`ShConfig::from_json`] already).
    pub fn new(device: &dyn Device, config: ShConfig) -> Result<Self> {
        config.validate().map_err(|e| invalid_launch(e.to_string()))?;
        Ok(Self { kernel: Encode::kernel(device, &Specialization::new())?, config })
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
        let bindings = Encode { sh_dirs: ArrayView::assume(dirs), sh_out: ArrayView::assume(out) };
        self.kernel.dispatch_items(rec, device, &bindings, &params, u64::from(n));
        Ok(())
    }

    /// The parameter block for a launch, after checking the layout against
    /// the buffers (so a bad layout is an error here, not an out-of-bounds
    /// access on a GPU).
    pub fn params(&self, n: u32, layout: ShLayout, dirs: &Buffer, out: &Buffer) -> Result<ShParams> {
        let bad = invalid_launch;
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

/// The error of a bad encoding launch, named `family::entry` as the device names it.
fn invalid_launch(reason: String) -> Error {
    Error::InvalidLaunch { kernel: format!("{}::{}", Encode::FAMILY.family, Encode::NAME), reason }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::ConfigErrorKind;

    #[test]
    fn config_reads_tcnn_json_and_names_bad_fields() {
        assert_eq!(ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":4}"#), Ok(ShConfig { degree: 4 }));
        assert_eq!(ShConfig::from_json(r#"{"otype":"sphericalharmonics","degree":2}"#), Ok(ShConfig { degree: 2 }));
        assert_eq!(ShConfig::from_json(r#"{"otype":"SphericalHarmonics"}"#), Ok(ShConfig { degree: 4 }));
        let invalid = |e: &ConfigError, field: &str| e.kind == ConfigErrorKind::Invalid && e.path == field;
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":5}"#).unwrap_err();
        assert!(invalid(&e, "degree"), "{e}");
        assert!(e.to_string().contains("degree"));
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":0}"#).unwrap_err();
        assert!(invalid(&e, "degree"), "{e}");
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degree":2.5}"#).unwrap_err();
        assert!(invalid(&e, "degree"), "{e}");
        let e = ShConfig::from_json(r#"{"otype":"Frequency","degree":4}"#).unwrap_err();
        assert!(invalid(&e, "otype"), "{e}");
        let e = ShConfig::from_json(r#"{"degree":4}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Missing, "otype"), "{e}");
        let e = ShConfig::from_json(r#"{"otype":"SphericalHarmonics","degre":4}"#).unwrap_err();
        assert_eq!((e.kind, e.path.as_str()), (ConfigErrorKind::Unknown, "degre"), "{e}");
        assert!(matches!(ShConfig::from_json("[4]"), Err(ConfigError { kind: ConfigErrorKind::Invalid, .. })));
        assert!(matches!(ShConfig::from_json("{"), Err(ConfigError { kind: ConfigErrorKind::Syntax, .. })));
        let c = ShConfig { degree: 3 };
        assert_eq!(ShConfig::from_value(&c.to_value()), Ok(c));
        assert_eq!(c.output_width(), 9);
    }

    #[test]
    fn parameter_block_is_32_bytes_as_the_kernel_reflects() {
        let fam = yamata_kernelgen::compile(&Encode::FAMILY, &Specialization::new()).unwrap();
        let iface = fam.interface(Encode::NAME).unwrap();
        assert_eq!(iface.uniform_size(), std::mem::size_of::<ShParams>() as u64);
    }
}
