//! Camera paths to render a trained field along, from the files the two
//! tools people train NeRFs with write:
//!
//! * [`nerfstudio`]: `camera_path.json`, written by the nerfstudio viewer's
//!   render panel for `ns-render camera-path`: one camera per frame, already
//!   interpolated.
//! * [`ngp`]: instant-ngp's `base_cam.json`, saved by its GUI's camera path
//!   editor: keyframes in instant-ngp's own camera convention, which
//!   [`spline`] interpolates the way instant-ngp plays them back.
//!
//! [`detect`] tells the two apart (and from a dataset's `transforms.json`)
//! by their keys. Every camera comes out in the dataset's world
//! (transforms.json coordinates, OpenGL camera: looks down -Z, +Y up), the
//! convention of [`crate::dataset::Camera`], with square pixels and the
//! principal point at the image center (both tools do the same).
//!
//! Errors are one line naming the file and the field, as the dataset
//! loaders' are; nothing a user wrote can panic.

pub mod nerfstudio;
pub mod ngp;
pub mod spline;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::dataset::{Camera, Distortion};
use crate::model::config::{self, ConfigErrorKind};

/// A camera path file that could not be read. Always one line; names the
/// file and, where there is one, the field.
#[derive(Debug, thiserror::Error)]
pub enum CameraPathError {
    #[error("{}: cannot read file: {msg}", file.display())]
    Io { file: PathBuf, msg: String },
    #[error("{}: bad JSON: {msg}", file.display())]
    Json { file: PathBuf, msg: String },
    #[error("{}: field `{field}`: {msg}", file.display())]
    Field { file: PathBuf, field: String, msg: String },
    #[error("{}: {msg}", file.display())]
    Format { file: PathBuf, msg: String },
}

pub type Result<T> = std::result::Result<T, CameraPathError>;

fn one_line(s: impl std::fmt::Display) -> String {
    s.to_string().replace(['\n', '\r'], " ")
}

pub(crate) fn field_err(file: &Path, field: &str, msg: impl std::fmt::Display) -> CameraPathError {
    CameraPathError::Field { file: file.to_path_buf(), field: field.to_string(), msg: one_line(msg) }
}

/// What a JSON file given as a camera path is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathKind {
    /// nerfstudio's `camera_path.json` (has `camera_path`).
    Nerfstudio,
    /// instant-ngp's `base_cam.json` (has `path`).
    Ngp,
    /// A dataset's `transforms.json` (has `frames`): its test split gives
    /// the cameras.
    Transforms,
}

/// Reads `file` as JSON.
pub(crate) fn read_json(file: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(file).map_err(|e| CameraPathError::Io { file: file.to_path_buf(), msg: one_line(e) })?;
    serde_json::from_str(&text).map_err(|e| CameraPathError::Json { file: file.to_path_buf(), msg: one_line(e) })
}

/// `value` as `T` through serde_path_to_error (via the config reader), the
/// error naming the field's path (`camera_path[2].fov`).
pub(crate) fn from_value<T: DeserializeOwned>(file: &Path, value: &Value) -> Result<T> {
    config::from_value(value).map_err(|e| match e.kind {
        _ if e.path.is_empty() => CameraPathError::Json { file: file.to_path_buf(), msg: one_line(e.message) },
        ConfigErrorKind::Missing => field_err(file, &e.path, "missing"),
        _ => field_err(file, &e.path, e.message),
    })
}

/// Which kind of file `file` is, from its top-level keys.
pub fn detect(file: &Path) -> Result<PathKind> {
    kind_of(file, &read_json(file)?)
}

pub(crate) fn kind_of(file: &Path, v: &Value) -> Result<PathKind> {
    let obj = v.as_object().ok_or_else(|| CameraPathError::Format { file: file.to_path_buf(), msg: "not a JSON object".into() })?;
    if obj.contains_key("camera_path") {
        Ok(PathKind::Nerfstudio)
    } else if obj.contains_key("path") {
        Ok(PathKind::Ngp)
    } else if obj.contains_key("frames") {
        Ok(PathKind::Transforms)
    } else {
        Err(CameraPathError::Format {
            file: file.to_path_buf(),
            msg: "neither a nerfstudio camera path (`camera_path`), an instant-ngp camera path (`path`) nor a transforms.json (`frames`)".into(),
        })
    }
}

/// Keys a reader knows but does not use, and keys it does not know: one
/// warning each, naming the file (real files carry many extras).
pub(crate) fn warn_unused(file: &Path, what: &str, obj: &serde_json::Map<String, Value>, used: &[&str], known_unused: &[&str]) {
    let unknown: Vec<&str> = obj.keys().map(String::as_str).filter(|k| !used.contains(k) && !known_unused.contains(k)).collect();
    if !unknown.is_empty() {
        tracing::warn!("{}: ignoring {what} field(s) this reader does not know: {}", file.display(), unknown.join(", "));
    }
}

/// Focal length in pixels of a vertical field of view of `fov_deg`
/// degrees over `height` pixels: nerfstudio's
/// `three_js_perspective_camera_focal_length` (`viewer_legacy/server/utils.py`)
/// and instant-ngp's `fov_to_focal_length` on its default fov axis 1
/// (`testbed.h`, `m_fov_axis = 1`) are both `0.5 h / tan(fov / 2)`.
pub fn focal_from_fov(fov_deg: f32, height: u32) -> f32 {
    0.5 * height as f32 / (0.5 * fov_deg.to_radians()).tan()
}

/// A pinhole camera at `c2w` (OpenGL, transforms.json world) with a
/// vertical field of view of `fov_deg` degrees, square pixels and the
/// principal point at the center of a `width x height` image, no distortion.
pub fn pinhole(c2w: [[f32; 4]; 3], fov_deg: f32, width: u32, height: u32) -> Camera {
    let f = focal_from_fov(fov_deg, height);
    Camera { c2w, fx: f, fy: f, cx: 0.5 * width as f32, cy: 0.5 * height as f32, distortion: Distortion::default() }
}

/// A field of view a pinhole camera can have: in (0, 180) degrees.
pub(crate) fn check_fov(file: &Path, field: &str, fov: f64) -> Result<f32> {
    if !(fov > 0.0 && fov < 180.0) {
        return Err(field_err(file, field, format!("{fov} is not a field of view in (0, 180) degrees")));
    }
    Ok(fov as f32)
}

/// A finite number as f32 (finite as f32 too).
pub(crate) fn finite(file: &Path, field: &str, x: f64) -> Result<f32> {
    let y = x as f32;
    if !y.is_finite() {
        return Err(field_err(file, field, format!("{x} is not finite as a 32-bit float")));
    }
    Ok(y)
}

/// The image size a path renders at: `width` / `height` given on the
/// command line override the file's (or the dataset's) `base`; one of them
/// alone keeps `base`'s aspect ratio (rounded, at least 1 pixel).
pub fn resolve_size(base: (u32, u32), width: Option<u32>, height: Option<u32>) -> (u32, u32) {
    let (bw, bh) = (f64::from(base.0.max(1)), f64::from(base.1.max(1)));
    match (width, height) {
        (Some(w), Some(h)) => (w, h),
        (Some(w), None) => (w, ((f64::from(w) * bh / bw).round() as u32).max(1)),
        (None, Some(h)) => (((f64::from(h) * bw / bh).round() as u32).max(1), h),
        (None, None) => base,
    }
}
