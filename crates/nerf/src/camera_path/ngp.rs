//! instant-ngp's camera path file (`base_cam.json`), as its GUI's camera
//! path editor saves it and `scripts/run.py --video_camera_path` renders
//! it (instant-ngp `src/camera_path.cu`, `CameraPath::save` / `load` and
//! `from_json`):
//!
//! ```text
//! { "loop": false, "time": 0.0, "duration_seconds": 3.0, "spline_order": 3,
//!   "path": [ { "R": [x, y, z, w], "T": [x, y, z], "fov": 50.6, "slice": 0.0,
//!               "scale": 1.0, "aperture_size": 0.0, "timestamp": 0.33 }, ... ] }
//! ```
//!
//! Older files have no `timestamp`, `loop`, `duration_seconds` or
//! `spline_order` (instant-ngp then spaces the keyframes evenly and uses
//! the cubic B-spline), may carry `dof` for `aperture_size`, and the
//! 2022 builds wrote `glow_mode` / `glow_y_cutoff`; all are read. `R` is
//! `(x, y, z, w)`: tiny-cuda-nn's `vec_json.h` writes a quaternion as
//! `q.x, q.y, q.z, q.w` (the Eigen builds wrote `coeffs()`, the same
//! order). `fov` is vertical in degrees (instant-ngp's default
//! `m_fov_axis = 1`). `time` (where the editor's play head was),
//! `slice` and `scale` (the slice plane and the orbit distance of the
//! GUI) do not change the image; `aperture_size` (depth of field) is not
//! rendered, with a warning.
//!
//! Keyframes are in instant-ngp's camera space, not the dataset's: see
//! [`ngp_to_nerf`].

use std::path::Path;

use glam::{Mat3, Vec3, Vec4};
use serde::Deserialize;
use serde_json::Value;

use super::spline::{self, Keyframe};
use super::{check_fov, field_err, finite, from_value, pinhole, read_json, warn_unused, Result};
use crate::dataset::Camera;

/// A checked instant-ngp camera path.
#[derive(Clone, Debug, PartialEq)]
pub struct NgpPath {
    pub path: spline::Path,
    /// `duration_seconds` of the file; 0 when absent.
    pub duration_seconds: f32,
}

#[derive(Deserialize)]
struct PathJson {
    path: Vec<Value>,
    #[serde(default, rename = "loop")]
    looped: Option<bool>,
    #[serde(default)]
    duration_seconds: Option<f64>,
    #[serde(default)]
    spline_order: Option<u32>,
}

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct KeyframeJson {
    R: [f64; 4],
    T: [f64; 3],
    fov: f64,
    #[serde(default)]
    slice: Option<f64>,
    #[serde(default)]
    scale: Option<f64>,
    #[serde(default)]
    aperture_size: Option<f64>,
    #[serde(default)]
    dof: Option<f64>,
    #[serde(default)]
    timestamp: Option<f64>,
}

const TOP_USED: &[&str] = &["path", "loop", "duration_seconds", "spline_order"];
const TOP_KNOWN: &[&str] = &["time"];
const KEY_USED: &[&str] = &["R", "T", "fov", "slice", "scale", "aperture_size", "dof", "timestamp"];
const KEY_KNOWN: &[&str] = &["glow_mode", "glow_y_cutoff"];

/// Reads and checks an instant-ngp camera path.
pub fn read(file: &Path) -> Result<NgpPath> {
    let value = read_json(file)?;
    let json: PathJson = from_value(file, &value)?;
    if let Some(obj) = value.as_object() {
        warn_unused(file, "top-level", obj, TOP_USED, TOP_KNOWN);
    }
    if json.path.is_empty() {
        return Err(field_err(file, "path", "zero keyframes"));
    }
    let order = json.spline_order.unwrap_or(spline::MAX_ORDER);
    if order > spline::MAX_ORDER {
        return Err(field_err(file, "spline_order", format!("{order}: instant-ngp has spline orders 0 to {}", spline::MAX_ORDER)));
    }
    let duration_seconds = match json.duration_seconds {
        Some(d) if !(d.is_finite() && d >= 0.0) => return Err(field_err(file, "duration_seconds", format!("{d} is not a duration"))),
        Some(d) => d as f32,
        None => 0.0,
    };
    let mut keyframes = Vec::with_capacity(json.path.len());
    let mut unknown = std::collections::BTreeSet::new();
    for (i, v) in json.path.iter().enumerate() {
        let k: KeyframeJson = from_value(file, v).map_err(|e| prefix(e, &format!("path[{i}]")))?;
        if let Some(obj) = v.as_object() {
            unknown.extend(obj.keys().filter(|k| !KEY_USED.contains(&k.as_str()) && !KEY_KNOWN.contains(&k.as_str())).cloned());
        }
        let f = |name: &str, x: f64| finite(file, &format!("path[{i}].{name}"), x);
        let r = Vec4::new(f("R[0]", k.R[0])?, f("R[1]", k.R[1])?, f("R[2]", k.R[2])?, f("R[3]", k.R[3])?);
        if r.length() < 1e-6 {
            return Err(field_err(file, &format!("path[{i}].R"), "a zero quaternion is no rotation"));
        }
        let t = Vec3::new(f("T[0]", k.T[0])?, f("T[1]", k.T[1])?, f("T[2]", k.T[2])?);
        let fov = check_fov(file, &format!("path[{i}].fov"), k.fov)?;
        // `from_json`: `dof` wins over `aperture_size` when both are there.
        let (aperture, aperture_name) = match (k.dof, k.aperture_size) {
            (Some(d), _) => (d, "dof"),
            (None, Some(a)) => (a, "aperture_size"),
            (None, None) => (0.0, "aperture_size"),
        };
        keyframes.push(Keyframe {
            r,
            t,
            fov,
            slice: f("slice", k.slice.unwrap_or(0.0))?,
            scale: f("scale", k.scale.unwrap_or(1.0))?,
            aperture_size: f(aperture_name, aperture)?,
            timestamp: f("timestamp", k.timestamp.unwrap_or(0.0))?,
        });
    }
    if !unknown.is_empty() {
        let names: Vec<String> = unknown.into_iter().collect();
        tracing::warn!("{}: ignoring keyframe field(s) this reader does not know: {}", file.display(), names.join(", "));
    }
    if keyframes.iter().any(|k| k.aperture_size > 0.0) {
        tracing::warn!("{}: `aperture_size` (depth of field) is not rendered: every frame is in focus", file.display());
    }
    let path = spline::Path::new(keyframes, json.looped.unwrap_or(false), order)
        .ok_or_else(|| field_err(file, "path", "zero keyframes or a bad spline order"))?;
    Ok(NgpPath { path, duration_seconds })
}

/// An error inside element `at` of the file: its field path prefixed.
fn prefix(e: super::CameraPathError, at: &str) -> super::CameraPathError {
    match e {
        super::CameraPathError::Field { file, field, msg } => super::CameraPathError::Field { file, field: format!("{at}.{field}"), msg },
        super::CameraPathError::Json { file, msg } => super::CameraPathError::Field { file, field: at.to_string(), msg },
        other => other,
    }
}

/// instant-ngp's camera matrix (`mat4x3`, columns: right, down, forward,
/// position) in its own space.
pub type NgpMatrix = [Vec3; 4];

/// An instant-ngp camera matrix in the dataset's (transforms.json) world,
/// as rows 0..3 of an OpenGL camera-to-world: instant-ngp's
/// `NerfDataset::ngp_matrix_to_nerf` (`nerf_loader.h`, not from Mitsuba,
/// columns unscaled): the rows cycled back (ngp `(x, y, z)` is world
/// `(y, z, x)`, so world = ngp `(z, x, y)`), the y and z columns negated
/// (instant-ngp's camera looks down +z with +y down; OpenGL's down -z
/// with +y up) and the position mapped by `(p - offset) / scale`, with the
/// dataset's `scale` and `offset` (transforms.json; 0.33 and 0.5 by
/// default) in world axis order.
pub fn ngp_to_nerf(m: NgpMatrix, scale: f32, offset: [f32; 3]) -> [[f32; 4]; 3] {
    let cycle = |v: Vec3| Vec3::new(v.z, v.x, v.y);
    let cols = [cycle(m[0]), -cycle(m[1]), -cycle(m[2]), (cycle(m[3]) - Vec3::from(offset)) / scale];
    [0, 1, 2].map(|r| [cols[0][r], cols[1][r], cols[2][r], cols[3][r]])
}

/// The inverse of [`ngp_to_nerf`]: `NerfDataset::nerf_matrix_to_ngp`
/// (`p * scale + offset`, y and z columns negated, rows cycled
/// `xyz <- yzx`), what instant-ngp does to every transforms.json pose.
pub fn nerf_to_ngp(c2w: [[f32; 4]; 3], scale: f32, offset: [f32; 3]) -> NgpMatrix {
    let col = |j: usize| Vec3::new(c2w[0][j], c2w[1][j], c2w[2][j]);
    let cycle = |v: Vec3| Vec3::new(v.y, v.z, v.x);
    [cycle(col(0)), cycle(-col(1)), cycle(-col(2)), cycle(col(3) * scale + Vec3::from(offset))]
}

/// A keyframe's camera matrix (`CameraKeyframe::m`): the normalized
/// quaternion's rotation and the position.
pub fn keyframe_matrix(k: &Keyframe) -> NgpMatrix {
    let r = Mat3::from_quat(k.rotation());
    [r.x_axis, r.y_axis, r.z_axis, k.t]
}

impl NgpPath {
    /// `n` frames along the path ([`spline::Path::sample`]) as cameras of
    /// a `width x height` image in the dataset's world (`scale`, `offset`:
    /// the dataset's, see [`ngp_to_nerf`]).
    pub fn cameras(&self, n: usize, width: u32, height: u32, scale: f32, offset: [f32; 3]) -> Vec<Camera> {
        self.path.sample(n).iter().map(|k| pinhole(ngp_to_nerf(keyframe_matrix(k), scale, offset), k.fov, width, height)).collect()
    }
}
