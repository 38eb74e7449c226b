//! The `transforms*.json` files of both formats as serde types. Every
//! number is checked where it is read ([`Num`]: finite as f32), every pose
//! where it is read ([`Pose`]), so the error names the field's path
//! (`frames[0].transform_matrix[1][3]`). Fields the loaders do not use are
//! ignored rather than refused: real files carry many (instant-ngp's
//! `camera_model`, `sharpness`, COLMAP ids, nerfstudio's masks).

use std::path::Path;

use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer};
use serde_json::Value;

use super::{one_line, DatasetError, Result, POSE_TOLERANCE};
use crate::model::config::{self, ConfigError, ConfigErrorKind};

/// A finite JSON number, as f32 (finite as f32 too).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Num(pub f32);

fn num(v: &Value) -> std::result::Result<f32, String> {
    let x = v.as_f64().ok_or("not a number")?;
    let y = x as f32;
    if !y.is_finite() {
        return Err(format!("not finite ({x})"));
    }
    Ok(y)
}

/// [`num`], the value kept in f64.
fn num64(v: &Value) -> std::result::Result<f64, String> {
    num(v)?;
    v.as_f64().ok_or_else(|| "not a number".to_string())
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        num(&Value::deserialize(d)?).map(Num).map_err(D::Error::custom)
    }
}

/// An error at `[i]...` below the value being read (an element of it).
fn at_element<E: serde::de::Error>(index: &str, msg: &str) -> E {
    ConfigError::invalid(index, msg).to_serde()
}

/// A camera-to-world matrix, 4x4 in the file, checked: the last row
/// `[0,0,0,1]` within [`POSE_TOLERANCE`], the rotation invertible
/// (`|det| >= 1e-6`) and orthonormal (`R^T R = I` within the tolerance per
/// entry; reflections are accepted). Holds the top 3 rows, as f32 and as
/// written (f64: a pose that is normalised is moved in f64 first, so
/// large world coordinates keep their digits until the result is rounded).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pose(pub [[f32; 4]; 3], pub [[f64; 4]; 3]);

impl<'de> Deserialize<'de> for Pose {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        let (_, m64) = rows_of_4::<D::Error, f64>(&v, &[4], "not a 4x4 matrix", num64)?;
        let m = m64.map(|row| row.map(|x| x as f32));
        check_pose(&m).map_err(D::Error::custom)?;
        Ok(Pose([m[0], m[1], m[2]], [m64[0], m64[1], m64[2]]))
    }
}

/// A matrix of `rows` (one of `allowed`) rows of 4 numbers, each read by
/// `cell`; the rows after the given ones are zero. Errors name the element.
fn rows_of_4<E: serde::de::Error, T: Copy + Default>(
    v: &Value,
    allowed: &[usize],
    shape: &str,
    cell: impl Fn(&Value) -> std::result::Result<T, String>,
) -> std::result::Result<(usize, [[T; 4]; 4]), E> {
    let rows = v.as_array().filter(|r| allowed.contains(&r.len())).ok_or_else(|| E::custom(shape))?;
    let mut m = [[T::default(); 4]; 4];
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().filter(|r| r.len() == 4).ok_or_else(|| E::custom(shape))?;
        for (j, x) in row.iter().enumerate() {
            m[i][j] = cell(x).map_err(|e| at_element::<E>(&format!("[{i}][{j}]"), &e))?;
        }
    }
    Ok((rows.len(), m))
}

fn check_pose(m: &[[f32; 4]; 4]) -> std::result::Result<(), String> {
    let expect = [0.0, 0.0, 0.0, 1.0];
    if (0..4).any(|j| (m[3][j] - expect[j]).abs() > POSE_TOLERANCE) {
        return Err(format!("last row is {:?}, not [0, 0, 0, 1]", m[3]));
    }
    let r = |i: usize, j: usize| m[i][j];
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    if det.abs() < 1e-6 {
        return Err(format!("not invertible (rotation determinant {det})"));
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f32 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot - want).abs() > POSE_TOLERANCE {
                return Err(format!(
                    "rotation not orthonormal (R^T R [{i}][{j}] = {dot}, tolerance {POSE_TOLERANCE})"
                ));
            }
        }
    }
    Ok(())
}

/// nerfstudio's `applied_transform`: 3 rows of 4 finite numbers, or 4
/// rows whose last is `[0, 0, 0, 1]` (within [`POSE_TOLERANCE`]); read in
/// f64 (it maps COLMAP's world, whose coordinates can be large). Whether
/// it is a similarity is the nerfstudio loader's check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Affine(pub [[f64; 4]; 3]);

impl<'de> Deserialize<'de> for Affine {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        let finite = |x: &Value| x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| "not a finite number".to_string());
        let (rows, m) = rows_of_4::<D::Error, f64>(&v, &[3, 4], "not a 3x4 or 4x4 matrix", finite)?;
        if rows == 4 && (0..4).any(|j| (m[3][j] - [0.0, 0.0, 0.0, 1.0][j]).abs() > f64::from(POSE_TOLERANCE)) {
            return Err(D::Error::custom(format!("last row is {:?}, not [0, 0, 0, 1]", m[3])));
        }
        Ok(Affine([m[0], m[1], m[2]]))
    }
}

/// Three finite numbers (instant-ngp's `offset`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Vec3(pub [f32; 3]);

impl<'de> Deserialize<'de> for Vec3 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        let a = v.as_array().filter(|a| a.len() == 3).ok_or_else(|| D::Error::custom("not 3 numbers"))?;
        let mut out = [0f32; 3];
        for (i, x) in a.iter().enumerate() {
            out[i] = num(x).map_err(|e| at_element::<D::Error>(&format!("[{i}]"), &e))?;
        }
        Ok(Vec3(out))
    }
}

/// One frame: the two fields both formats share, and nerfstudio's
/// per-frame intrinsics and mask (absent in NeRF-synthetic files).
#[derive(Clone, Debug, Deserialize)]
pub(crate) struct Frame {
    pub file_path: String,
    pub transform_matrix: Pose,
    #[serde(default)]
    pub fl_x: Option<Num>,
    #[serde(default)]
    pub fl_y: Option<Num>,
    #[serde(default)]
    pub cx: Option<Num>,
    #[serde(default)]
    pub cy: Option<Num>,
    #[serde(default)]
    pub w: Option<Num>,
    #[serde(default)]
    pub h: Option<Num>,
    #[serde(default)]
    pub k1: Option<Num>,
    #[serde(default)]
    pub k2: Option<Num>,
    #[serde(default)]
    pub k3: Option<Num>,
    #[serde(default)]
    pub k4: Option<Num>,
    #[serde(default)]
    pub p1: Option<Num>,
    #[serde(default)]
    pub p2: Option<Num>,
    #[serde(default)]
    pub camera_model: Option<String>,
    /// instant-ngp's `colmap2nerf.py`: the lens is OPENCV_FISHEYE.
    #[serde(default)]
    pub is_fisheye: Option<bool>,
    #[serde(default)]
    pub mask_path: Option<String>,
}

/// `transforms_<split>.json` of NeRF-synthetic.
#[derive(Clone, Debug, Deserialize)]
pub(crate) struct BlenderJson {
    pub camera_angle_x: Num,
    pub frames: Vec<Frame>,
}

/// instant-ngp's (and nerfstudio's) `transforms.json`: the file's
/// intrinsics; a frame's own override them.
#[derive(Clone, Debug, Deserialize)]
pub(crate) struct NgpJson {
    pub frames: Vec<Frame>,
    #[serde(default)]
    pub fl_x: Option<Num>,
    #[serde(default)]
    pub fl_y: Option<Num>,
    #[serde(default)]
    pub camera_angle_x: Option<Num>,
    #[serde(default)]
    pub camera_angle_y: Option<Num>,
    #[serde(default)]
    pub cx: Option<Num>,
    #[serde(default)]
    pub cy: Option<Num>,
    #[serde(default)]
    pub w: Option<Num>,
    #[serde(default)]
    pub h: Option<Num>,
    #[serde(default)]
    pub k1: Option<Num>,
    #[serde(default)]
    pub k2: Option<Num>,
    #[serde(default)]
    pub p1: Option<Num>,
    #[serde(default)]
    pub p2: Option<Num>,
    #[serde(default)]
    pub k3: Option<Num>,
    #[serde(default)]
    pub k4: Option<Num>,
    #[serde(default)]
    pub camera_model: Option<String>,
    /// instant-ngp's `colmap2nerf.py`: the lens is OPENCV_FISHEYE.
    #[serde(default)]
    pub is_fisheye: Option<bool>,
    #[serde(default)]
    pub aabb_scale: Option<Num>,
    #[serde(default)]
    pub scale: Option<Num>,
    #[serde(default)]
    pub offset: Option<Vec3>,
    /// nerfstudio: what `ns-process-data` did to COLMAP's world.
    #[serde(default)]
    pub applied_transform: Option<Affine>,
    /// nerfstudio: the sparse points (`sparse_pc.ply`), relative to the file.
    #[serde(default)]
    pub ply_file_path: Option<String>,
}

/// Read and parse `file` as `T`; one line naming the file and the field.
pub(crate) fn read<T: DeserializeOwned>(file: &Path) -> Result<T> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| DatasetError::Io { file: file.to_path_buf(), msg: one_line(e) })?;
    let value: Value = serde_json::from_str(&text)
        .map_err(|e| DatasetError::Json { file: file.to_path_buf(), msg: one_line(e) })?;
    config::from_value(&value).map_err(|e| match e.kind {
        _ if e.path.is_empty() => DatasetError::Json { file: file.to_path_buf(), msg: e.message },
        ConfigErrorKind::Missing => DatasetError::Field { file: file.to_path_buf(), field: e.path, msg: "missing".into() },
        _ => DatasetError::Field { file: file.to_path_buf(), field: e.path, msg: e.message },
    })
}
