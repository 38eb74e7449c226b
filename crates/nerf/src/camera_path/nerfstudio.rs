//! nerfstudio's `camera_path.json`, as the viewer's render panel writes it
//! (nerfstudio `viewer/render_panel.py`, the render button) and
//! `ns-render camera-path` reads it (`cameras/camera_paths.py`,
//! `get_path_from_json`):
//!
//! ```text
//! { "camera_type": "perspective", "render_width": 1920, "render_height": 1080,
//!   "fps": 30, "seconds": 4, "is_cycle": false, "smoothness_value": 0.5,
//!   "default_fov": 75, "default_transition_sec": 2, "keyframes": [...],
//!   "crop": null,
//!   "camera_path": [ { "camera_to_world": [16 floats, row-major 4x4],
//!                      "fov": 75.0, "aspect": 1.777 }, ... ] }
//! ```
//!
//! `camera_path` is already interpolated (one entry per frame, `fps *
//! seconds` of them), so `keyframes` and the interpolation settings are
//! not needed. `camera_to_world` is OpenGL (the viewer rotates viser's
//! OpenCV camera 180 degrees about x before writing), `fov` is vertical in
//! degrees, the principal point is the image center and pixels are square
//! (`fx = fy = 0.5 h / tan(fov / 2)`). `aspect` is written but not read by
//! `ns-render`; neither here (the render size sets the aspect).
//!
//! The poses are in nerfstudio's *training* world: its dataparser
//! re-oriented, centered and scaled the transforms.json poses and saved
//! what it did as `dataparser_transforms.json` in the run's output folder
//! ([`DataparserTransform`]); without it the path is taken to be in the
//! transforms.json world already. The trainer normalised a nerfstudio
//! transforms.json from that world into its own (`dataset::nerfstudio`),
//! so `yamata render` moves the path's cameras the same way
//! (`run::nerfstudio_frame`).

use std::path::Path;

use serde::Deserialize;

use super::{check_fov, field_err, finite, from_value, pinhole, read_json, warn_unused, CameraPathError, Result};
use crate::dataset::{Camera, POSE_TOLERANCE};

/// One frame of the path: the pose (rows 0..3 of camera-to-world, OpenGL)
/// and the vertical field of view in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub c2w: [[f32; 4]; 3],
    pub fov: f32,
}

/// A nerfstudio camera path, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct NerfstudioPath {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub seconds: f64,
    pub frames: Vec<Frame>,
}

#[derive(Deserialize)]
struct PathJson {
    render_width: u32,
    render_height: u32,
    fps: f64,
    seconds: f64,
    #[serde(default)]
    camera_type: Option<String>,
    camera_path: Vec<FrameJson>,
}

/// A frame's keys are fixed by the viewer (and the Blender add-on writes
/// the same): anything else is a mistake worth an error.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameJson {
    camera_to_world: Vec<f64>,
    fov: f64,
    #[serde(default)]
    aspect: Option<f64>,
    /// Dynamic scenes' time per frame; a static field has no time.
    #[serde(default)]
    render_time: Option<f64>,
}

/// The top-level keys read, and those the viewer writes that are not
/// needed (the keyframes the path was interpolated from and its settings).
const USED: &[&str] = &["render_width", "render_height", "fps", "seconds", "camera_type", "camera_path", "crop"];
const KNOWN_UNUSED: &[&str] = &["keyframes", "is_cycle", "smoothness_value", "default_fov", "default_transition_sec", "default_time"];

/// The most pixels a side may have (a typo guard, well above 8K video).
pub const MAX_SIDE: u32 = 16384;

/// Reads and checks a nerfstudio `camera_path.json`.
pub fn read(file: &Path) -> Result<NerfstudioPath> {
    let value = read_json(file)?;
    let json: PathJson = from_value(file, &value)?;
    if let Some(obj) = value.as_object() {
        warn_unused(file, "top-level", obj, USED, KNOWN_UNUSED);
        if obj.get("crop").is_some_and(|c| !c.is_null()) {
            tracing::warn!("{}: `crop` is not applied: the whole scene box is rendered", file.display());
        }
    }
    match json.camera_type.as_deref() {
        // `get_path_from_json` treats a missing camera_type as perspective.
        None | Some("perspective") => {}
        Some(other) => {
            return Err(field_err(file, "camera_type", format!("`{other}`: only perspective camera paths can be rendered (the ray kernel is a pinhole camera)")));
        }
    }
    for (name, v) in [("render_width", json.render_width), ("render_height", json.render_height)] {
        if v == 0 || v > MAX_SIDE {
            return Err(field_err(file, name, format!("{v} is not in [1, {MAX_SIDE}]")));
        }
    }
    if !(json.fps.is_finite() && json.fps > 0.0) {
        return Err(field_err(file, "fps", format!("{} is not a positive frame rate", json.fps)));
    }
    if !(json.seconds.is_finite() && json.seconds >= 0.0) {
        return Err(field_err(file, "seconds", format!("{} is not a duration", json.seconds)));
    }
    if json.camera_path.is_empty() {
        return Err(field_err(file, "camera_path", "zero frames"));
    }
    let mut frames = Vec::with_capacity(json.camera_path.len());
    for (i, f) in json.camera_path.iter().enumerate() {
        let c2w = pose(file, &format!("camera_path[{i}].camera_to_world"), &f.camera_to_world)?;
        let fov = check_fov(file, &format!("camera_path[{i}].fov"), f.fov)?;
        if let Some(a) = f.aspect {
            if !(a.is_finite() && a > 0.0) {
                return Err(field_err(file, &format!("camera_path[{i}].aspect"), format!("{a} is not a positive aspect ratio")));
            }
        }
        frames.push(Frame { c2w, fov });
    }
    if json.camera_path.iter().any(|f| f.render_time.is_some()) {
        tracing::warn!("{}: `render_time` is ignored: the field is static", file.display());
    }
    Ok(NerfstudioPath { width: json.render_width, height: json.render_height, fps: json.fps, seconds: json.seconds, frames })
}

impl NerfstudioPath {
    /// The frames as cameras of a `width x height` image (the vertical
    /// field of view kept), in the transforms.json world: through
    /// `transform` back out of nerfstudio's training world when given.
    pub fn cameras(&self, width: u32, height: u32, transform: Option<&DataparserTransform>) -> Vec<Camera> {
        self.frames
            .iter()
            .map(|f| {
                let c2w = transform.map_or(f.c2w, |t| t.to_data(f.c2w));
                pinhole(c2w, f.fov, width, height)
            })
            .collect()
    }
}

/// 16 numbers, a row-major 4x4 camera-to-world matrix: the last row
/// `[0, 0, 0, 1]` and the rotation orthonormal within [`POSE_TOLERANCE`]
/// (the dataset loaders' pose checks). Returns the top three rows.
pub(crate) fn pose(file: &Path, field: &str, v: &[f64]) -> Result<[[f32; 4]; 3]> {
    if v.len() != 16 {
        return Err(field_err(file, field, format!("{} numbers, expected 16 (a row-major 4x4 matrix)", v.len())));
    }
    let mut m = [[0f32; 4]; 4];
    for (k, &x) in v.iter().enumerate() {
        m[k / 4][k % 4] = finite(file, &format!("{field}[{k}]"), x)?;
    }
    if (0..4).any(|j| (m[3][j] - [0.0, 0.0, 0.0, 1.0][j]).abs() > POSE_TOLERANCE) {
        return Err(field_err(file, field, format!("last row is {:?}, not [0, 0, 0, 1]", m[3])));
    }
    check_rotation(file, field, [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]])?;
    Ok([m[0], m[1], m[2]])
}

/// `R^T R = I` within [`POSE_TOLERANCE`] per entry (so invertible;
/// reflections pass, as in the dataset loaders).
fn check_rotation(file: &Path, field: &str, r: [[f32; 3]; 3]) -> Result<()> {
    for i in 0..3 {
        for j in 0..3 {
            let dot: f32 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > POSE_TOLERANCE {
                return Err(field_err(file, field, format!("rotation not orthonormal (R^T R [{i}][{j}] = {dot}, tolerance {POSE_TOLERANCE})")));
            }
        }
    }
    Ok(())
}

/// What nerfstudio's dataparser did to the transforms.json poses
/// (`dataparser_transforms.json`, written by
/// `DataparserOutputs.save_dataparser_transform`): `transform` (3x4,
/// orientation and centering) then `scale` on the positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataparserTransform {
    pub transform: [[f32; 4]; 3],
    pub scale: f32,
}

#[derive(Deserialize)]
struct TransformJson {
    transform: [[f64; 4]; 3],
    scale: f64,
}

impl DataparserTransform {
    pub fn read(file: &Path) -> Result<DataparserTransform> {
        let value = read_json(file)?;
        let json: TransformJson = from_value(file, &value)?;
        let mut t = [[0f32; 4]; 3];
        for (i, row) in json.transform.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                t[i][j] = finite(file, &format!("transform[{i}][{j}]"), x)?;
            }
        }
        check_rotation(file, "transform", [[t[0][0], t[0][1], t[0][2]], [t[1][0], t[1][1], t[1][2]], [t[2][0], t[2][1], t[2][2]]])?;
        let scale = finite(file, "scale", json.scale)?;
        if scale <= 0.0 {
            return Err(CameraPathError::Field { file: file.to_path_buf(), field: "scale".into(), msg: format!("{scale} is not a positive scale") });
        }
        Ok(DataparserTransform { transform: t, scale })
    }

    fn mat4(m: [[f32; 4]; 3]) -> glam::Mat4 {
        glam::Mat4::from_cols_array_2d(&[m[0], m[1], m[2], [0.0, 0.0, 0.0, 1.0]]).transpose()
    }

    fn rows(m: glam::Mat4) -> [[f32; 4]; 3] {
        let r = m.transpose().to_cols_array_2d();
        [r[0], r[1], r[2]]
    }

    /// A pose of nerfstudio's training world back in the transforms.json
    /// world: nerfstudio's `transform_poses_to_original_space` with the
    /// OpenGL convention (`base_dataparser.py`): positions divided by
    /// `scale`, then the inverse of `transform` applied.
    pub fn to_data(&self, c2w: [[f32; 4]; 3]) -> [[f32; 4]; 3] {
        let mut p = Self::mat4(c2w);
        p.w_axis = (p.w_axis.truncate() / self.scale).extend(1.0);
        Self::rows(Self::mat4(self.transform).inverse() * p)
    }

    /// The inverse of [`to_data`](Self::to_data): what the dataparser does
    /// (`transform` applied, then positions times `scale`).
    pub fn to_nerfstudio(&self, c2w: [[f32; 4]; 3]) -> [[f32; 4]; 3] {
        let mut p = Self::mat4(self.transform) * Self::mat4(c2w);
        p.w_axis = (p.w_axis.truncate() * self.scale).extend(1.0);
        Self::rows(p)
    }
}
