//! nerfstudio's `transforms.json` as `ns-process-data` writes it
//! (`nerfstudio/process_data/colmap_utils.py`, `colmap_to_json`): COLMAP's
//! poses as camera-to-world in the OpenGL convention, then moved by
//! `applied_transform` (nerfstudio 1.x: `[[1,0,0,0],[0,0,1,0],[0,-1,0,0]]`,
//! COLMAP's usual -y up turned onto +z; earlier versions swapped x and y
//! and flipped z: `[[0,1,0,0],[1,0,0,0],[0,0,-1,0]]`; any similarity is
//! read), the sparse points moved the same way into
//! `sparse_pc.ply` (`ply_file_path`), and no instant-ngp box. nerfstudio
//! normalises such a file when it loads it (its data parser's orientation,
//! centring and scaling), so the poses as written are in no useful place:
//! a scene may be a speck in the box, or its cameras outside it.
//!
//! Such a file is normalised as the COLMAP loader normalises COLMAP's
//! world ([`super::normalise`]): `applied_transform` is undone, which gives
//! COLMAP's world back, and colmap2nerf's rules (mean up onto +z, the
//! point nearest the optical axes to the origin, mean camera distance 4)
//! apply there, so the nerfstudio and the COLMAP loader of one capture
//! give the same trainer cameras. `aabb_scale` comes from the sparse
//! points by the COLMAP loader's rule (90% of them in the box; 16 without
//! a `ply_file_path`).
//!
//! A frame's `mask_path` (any file, nerfstudio or instant-ngp) is read
//! as nerfstudio reads it: an image the size of the frame's, first channel
//! 0 = ignore the pixel ([`super::mask`]); training draws rays only from
//! kept pixels and evaluation scores only them.
//!
//! Exports of such a run (`--frame data`) are in the file's world, where
//! its `transform_matrix`es and `sparse_pc.ply` are: [`NerfstudioFrame::normalisation`]
//! maps that world to the trainer's. COLMAP's world is one
//! [`AppliedTransform::unpoint`] further.

use std::path::{Path, PathBuf};

use super::json::{self, NgpJson};
use super::normalise::{self, Normalisation};
use super::{field_err, validate, Result, POSE_TOLERANCE};

/// `x_file = s Q x_colmap + t`: the similarity `applied_transform` holds
/// (Q a rotation, or a reflection, and s > 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AppliedTransform {
    pub rotation: [[f64; 3]; 3],
    pub scale: f64,
    pub translation: [f64; 3],
}

impl AppliedTransform {
    /// The matrix `[s Q | t]` of `file`'s `applied_transform`, checked: not
    /// singular, and a rotation times a positive scale (`M^T M / s^2` the
    /// identity within [`POSE_TOLERANCE`] per entry): only a similarity
    /// moves cameras without distorting them.
    pub fn of_matrix(file: &Path, m: [[f64; 4]; 3]) -> Result<Self> {
        let err = |msg: String| field_err(file, "applied_transform", msg);
        let a = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[i][j]));
        let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
        let scale = det.abs().cbrt();
        if !(scale > 1e-9 && scale.is_finite()) {
            return Err(err(format!("singular (the 3x3 part's determinant is {det})")));
        }
        let rotation = a.map(|row| row.map(|v| v / scale));
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| rotation[k][i] * rotation[k][j]).sum();
                let want = f64::from(u8::from(i == j));
                if (dot - want).abs() > f64::from(POSE_TOLERANCE) {
                    return Err(err(format!(
                        "not a rotation times a scale (M^T M / s^2 [{i}][{j}] = {dot:.6}, s = {scale:.6}, tolerance {POSE_TOLERANCE}): it would distort the cameras"
                    )));
                }
            }
        }
        Ok(Self { rotation, scale, translation: [m[0][3], m[1][3], m[2][3]] })
    }

    /// A point of COLMAP's world in the file's.
    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.scale * (0..3).map(|k| self.rotation[i][k] * p[k]).sum::<f64>() + self.translation[i])
    }

    /// A point of the file's world in COLMAP's (the inverse of [`Self::point`]).
    pub fn unpoint(&self, q: [f64; 3]) -> [f64; 3] {
        let d = [0, 1, 2].map(|k| q[k] - self.translation[k]);
        [0, 1, 2].map(|i| (0..3).map(|k| self.rotation[k][i] * d[k]).sum::<f64>() / self.scale)
    }

    /// A camera-to-world pose of the file's world in COLMAP's.
    fn unpose(&self, m: [[f64; 4]; 3]) -> [[f64; 4]; 3] {
        let c = self.unpoint([m[0][3], m[1][3], m[2][3]]);
        [0, 1, 2].map(|i| {
            let r = [0, 1, 2].map(|j| (0..3).map(|k| self.rotation[k][i] * m[k][j]).sum::<f64>());
            [r[0], r[1], r[2], c[i]]
        })
    }

    /// `n` (COLMAP's world to the trainer's) after this transform undone:
    /// the file's world to the trainer's. `s R (A^-1 x - c)` is
    /// `(s / a) R Q^T (x - A c)`, a normalisation again.
    fn then(&self, n: &Normalisation) -> Normalisation {
        let rotation = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| n.rotation[i][k] * self.rotation[j][k]).sum::<f64>()));
        Normalisation { rotation, centre: self.point(n.centre), scale: n.scale / self.scale }
    }
}

/// Where a nerfstudio file's world goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NerfstudioFrame {
    /// The file's world (its poses and `sparse_pc.ply`) to the trainer's.
    pub normalisation: Normalisation,
    /// COLMAP's world (`applied_transform` undone) to the trainer's: what
    /// the COLMAP loader applies to the same capture.
    pub colmap: Normalisation,
    /// The file's `applied_transform`, if it has one (else the file's world
    /// is taken as COLMAP's).
    pub applied: Option<AppliedTransform>,
}

impl NerfstudioFrame {
    /// The line `yamata train` prints.
    pub fn describe(&self) -> String {
        let undone = if self.applied.is_some() { "applied_transform undone, then " } else { "no applied_transform; " };
        let c = self.normalisation.centre;
        format!(
            "nerfstudio normalisation ({undone}colmap2nerf's, as for a COLMAP model): in COLMAP's world, {}; in the file's world (where exports are written) the centre is ({:.4}, {:.4}, {:.4})",
            self.colmap.describe(),
            c[0],
            c[1],
            c[2]
        )
    }
}

/// The rule telling a nerfstudio file from an instant-ngp one: a file
/// that says how instant-ngp boxes its scene (`aabb_scale`, `scale` or
/// `offset`) or gives a field of view (`camera_angle_x` / `_y`, NeRF-
/// synthetic style) is instant-ngp's, read as written; otherwise one with
/// nerfstudio's `camera_model`, `applied_transform` or `ply_file_path` is
/// nerfstudio's. A file with neither is read as instant-ngp's (as before).
pub(crate) fn is_nerfstudio(json: &NgpJson) -> bool {
    let ngp = json.aabb_scale.is_some() || json.scale.is_some() || json.offset.is_some() || json.camera_angle_x.is_some() || json.camera_angle_y.is_some();
    let nerfstudio = json.camera_model.is_some() || json.applied_transform.is_some() || json.ply_file_path.is_some();
    !ngp && nerfstudio
}

/// The frame of a parsed nerfstudio file, from every frame's pose (not
/// only a split's, so every split lands in the same world).
pub(crate) fn frame_of(file: &Path, json: &NgpJson) -> Result<NerfstudioFrame> {
    let applied = json.applied_transform.map(|m| AppliedTransform::of_matrix(file, m.0)).transpose()?;
    let poses: Vec<[[f64; 4]; 3]> = json
        .frames
        .iter()
        .map(|f| {
            let m = f.transform_matrix.1;
            applied.map_or(m, |a| a.unpose(m))
        })
        .collect();
    let colmap = Normalisation::of_poses(&poses);
    let normalisation = applied.map_or(colmap, |a| a.then(&colmap));
    Ok(NerfstudioFrame { normalisation, colmap, applied })
}

/// The normalisation the loader applies to the nerfstudio file `file`
/// (from its poses alone: no image or point is read), or `None` when it
/// is an instant-ngp file ([`is_nerfstudio`]).
pub fn normalisation(file: &Path) -> Result<Option<NerfstudioFrame>> {
    let json: NgpJson = json::read(file)?;
    if !is_nerfstudio(&json) {
        return Ok(None);
    }
    Ok(Some(frame_of(file, &json)?))
}

/// The `aabb_scale` of the sparse points in `ply_file_path` (relative to
/// the file's folder), in the trainer's world; the COLMAP loader's default
/// without the field. A named file that is missing or damaged is an error.
pub(crate) fn aabb_scale(file: &Path, json: &NgpJson, frame: &NerfstudioFrame, allow_outside: bool) -> Result<(f32, Option<(PathBuf, usize)>)> {
    let Some(rel) = &json.ply_file_path else {
        return Ok((normalise::DEFAULT_AABB_SCALE, None));
    };
    let dir = file.parent().unwrap_or(Path::new("."));
    let path = validate::image_path(file, "ply_file_path", dir, rel, allow_outside)?;
    if !path.is_file() {
        return Err(field_err(file, "ply_file_path", format!("{} is not a file", path.display())));
    }
    let points: Vec<[f64; 3]> = super::ply::read_points(&path)?.into_iter().map(|p| frame.normalisation.point(p)).collect();
    Ok((normalise::aabb_scale_for(&points), Some((path, points.len()))))
}

#[cfg(test)]
mod tests {
    use super::*;

    const NS: [[f64; 4]; 3] = [[0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0]];

    #[test]
    fn applied_transforms_round_trip_and_compose_with_the_normalisation() {
        let f = Path::new("transforms.json");
        let a = AppliedTransform::of_matrix(f, NS).unwrap();
        assert_eq!(a.scale, 1.0);
        // A scaled, turned and moved one too (a reflection included).
        let b = AppliedTransform::of_matrix(f, [[0.0, 2.0, 0.0, 1.0], [-2.0, 0.0, 0.0, -3.0], [0.0, 0.0, 2.0, 0.5]]).unwrap();
        assert_eq!((b.scale, b.translation), (2.0, [1.0, -3.0, 0.5]));
        let n = Normalisation { rotation: normalise::rotation_onto([0.0, 0.0, 1.0], normalise::normalise([0.2, -0.4, 0.9])), centre: [3.0, -1.0, 2.0], scale: 0.6 };
        for t in [a, b] {
            let composed = t.then(&n);
            for p in [[1.0, 2.0, 3.0], [-7.0, 0.5, 11.0]] {
                let back = t.unpoint(t.point(p));
                assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-12), "{p:?} -> {back:?}");
                // The file's world to the trainer's is COLMAP's after undoing t.
                let (x, y) = (composed.point(t.point(p)), n.point(p));
                assert!((0..3).all(|i| (x[i] - y[i]).abs() < 1e-12), "{x:?} vs {y:?}");
                let q = composed.unpoint(n.point(p));
                let want = t.point(p);
                assert!((0..3).all(|i| (q[i] - want[i]).abs() < 1e-12), "{q:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn bad_applied_transforms_name_the_field() {
        let f = Path::new("dir/transforms.json");
        for (m, want) in [
            ([[0.0; 4]; 3], "singular"),
            ([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]], "singular"),
            ([[1.0, 0.5, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]], "not a rotation times a scale"),
            ([[2.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]], "not a rotation times a scale"),
        ] {
            let e = AppliedTransform::of_matrix(f, m).unwrap_err().to_string();
            assert!(e.contains("dir/transforms.json") && e.contains("`applied_transform`") && e.contains(want) && !e.contains('\n'), "{e}");
        }
    }
}
