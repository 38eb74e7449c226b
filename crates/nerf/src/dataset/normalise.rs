//! The scene normalisation of instant-ngp's `scripts/colmap2nerf.py`,
//! shared by the loaders of reconstructed captures (COLMAP models and
//! nerfstudio's `ns-process-data` output), so both loaders of one capture
//! land in the same trainer world: the world is rotated so the mean
//! camera up vector is +z, moved so the point the optical axes pass
//! closest to (least squares) is the origin, and scaled so the mean
//! camera distance is 4. `aabb_scale` is the smallest power of two in
//! [1, 128] whose box holds 90% of the sparse points (16 without points),
//! at instant-ngp's `scale` 0.33 and `offset` 0.5.

/// Mean camera distance from the centre after normalisation (colmap2nerf).
const MEAN_CAMERA_DISTANCE: f64 = 4.0;
/// instant-ngp's default scene scale and offset.
pub(crate) const NGP_SCALE: f32 = 0.33;
pub(crate) const NGP_OFFSET: [f32; 3] = [0.5; 3];
/// The share of sparse points the chosen box must hold.
const POINTS_IN_BOX: f64 = 0.9;
/// `aabb_scale` without sparse points.
pub(crate) const DEFAULT_AABB_SCALE: f32 = 16.0;

/// The similarity colmap2nerf applies: `x' = s R (x - c)`, with the
/// mean camera up vector rotated onto +z, `c` the point nearest every
/// optical axis, `s` putting the cameras at a mean distance of 4.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    pub rotation: [[f64; 3]; 3],
    pub centre: [f64; 3],
    pub scale: f64,
}

impl Normalisation {
    pub const IDENTITY: Self = Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], centre: [0.0; 3], scale: 1.0 };

    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [0, 1, 2].map(|a| p[a] - self.centre[a]);
        self.rotation.map(|row| self.scale * (0..3).map(|a| row[a] * d[a]).sum::<f64>())
    }

    /// The inverse of [`Normalisation::point`]: a trainer point back in
    /// COLMAP's world, `c + R^T q / s` (R is a rotation).
    pub fn unpoint(&self, q: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.centre[a] + (0..3).map(|k| self.rotation[k][a] * q[k]).sum::<f64>() / self.scale)
    }

    pub fn pose(&self, m: [[f64; 4]; 3]) -> [[f64; 4]; 3] {
        let t = self.point([m[0][3], m[1][3], m[2][3]]);
        let mut out = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                out[i][j] = (0..3).map(|k| self.rotation[i][k] * m[k][j]).sum();
            }
            out[i][3] = t[i];
        }
        out
    }

    /// [`Normalisation::pose`] of an f32 pose (the loaders' and the
    /// camera paths'), computed in f64.
    pub fn pose_f32(&self, m: [[f32; 4]; 3]) -> [[f32; 4]; 3] {
        self.pose(m.map(|row| row.map(f64::from))).map(|row| row.map(|v| v as f32))
    }

    /// What it does, for the line `yamata train` prints: the centre (in
    /// the coordinates it moves from), the scale.
    pub fn describe(&self) -> String {
        let c = self.centre;
        format!(
            "centre ({:.4}, {:.4}, {:.4}) to the origin, mean up onto +z, scale {:.4} (cameras at mean distance {MEAN_CAMERA_DISTANCE})",
            c[0], c[1], c[2], self.scale
        )
    }

    /// From camera-to-world poses (OpenGL convention).
    pub fn of_poses(poses: &[[[f64; 4]; 3]]) -> Self {
        let column = |m: &[[f64; 4]; 3], j: usize| [m[0][j], m[1][j], m[2][j]];
        let up = normalise(poses.iter().fold([0.0; 3], |a, m| add(a, column(m, 1))));
        let rotation = rotation_onto(up, [0.0, 0.0, 1.0]);
        // Least squares: the point p minimising sum |(I - d d^T)(p - o)|^2
        // over the optical axes (origin o, direction d = -z column).
        let (mut a, mut b) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
        for m in poses {
            let (o, d) = (column(m, 3), normalise(column(m, 2)));
            for i in 0..3 {
                for j in 0..3 {
                    let pij = f64::from(u8::from(i == j)) - d[i] * d[j];
                    a[i][j] += pij;
                    b[i] += pij * o[j];
                }
            }
        }
        let mean = poses.iter().fold([0.0; 3], |s, m| add(s, column(m, 3))).map(|v| v / poses.len().max(1) as f64);
        // Parallel axes (a forward-facing capture) leave the system
        // singular: the cameras' mean centre then.
        let centre = solve3(a, b).filter(|c| c.iter().all(|v| v.is_finite())).unwrap_or(mean);
        let mut n = Self { rotation, centre, scale: 1.0 };
        let mean_distance = poses.iter().map(|m| norm(n.point(column(m, 3)))).sum::<f64>() / poses.len().max(1) as f64;
        n.scale = if mean_distance > 1e-12 { MEAN_CAMERA_DISTANCE / mean_distance } else { 1.0 };
        n
    }
}

pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    a.iter().map(|v| v * v).sum::<f64>().sqrt()
}
pub(crate) fn normalise(a: [f64; 3]) -> [f64; 3] {
    let n = norm(a);
    if n > 0.0 {
        a.map(|v| v / n)
    } else {
        [0.0, 0.0, 1.0]
    }
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The rotation taking unit `a` onto unit `b` (Rodrigues).
pub(crate) fn rotation_onto(a: [f64; 3], b: [f64; 3]) -> [[f64; 3]; 3] {
    let v = cross(a, b);
    let c: f64 = (0..3).map(|i| a[i] * b[i]).sum();
    if c < -1.0 + 1e-12 {
        // Opposite: a half turn about x (any axis perpendicular to a = -z).
        return [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
    }
    let k = [[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let kk: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
            r[i][j] = f64::from(u8::from(i == j)) + k[i][j] + kk / (1.0 + c);
        }
    }
    r
}

/// Solve a 3x3 system by Cramer's rule; `None` when (near) singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    let scale = a.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max).powi(3);
    if !(d.abs() > 1e-9 * scale.max(1e-300)) {
        return None;
    }
    let mut x = [0.0; 3];
    for (c, xc) in x.iter_mut().enumerate() {
        let mut m = a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *xc = det(m) / d;
    }
    Some(x)
}

/// The smallest power-of-two `aabb_scale` whose box (at `scale` 0.33
/// around the origin) holds [`POINTS_IN_BOX`] of `points`.
pub(crate) fn aabb_scale_for(points: &[[f64; 3]]) -> f32 {
    if points.is_empty() {
        return DEFAULT_AABB_SCALE;
    }
    let mut extent: Vec<f64> = points.iter().map(|p| p.iter().fold(0.0f64, |m, v| m.max(v.abs()))).filter(|v| v.is_finite()).collect();
    if extent.is_empty() {
        return DEFAULT_AABB_SCALE;
    }
    extent.sort_by(f64::total_cmp);
    let k = ((POINTS_IN_BOX * extent.len() as f64).ceil() as usize).clamp(1, extent.len()) - 1;
    // Box half side in world units: 0.5 aabb_scale / scale.
    let need = 2.0 * f64::from(NGP_SCALE) * extent[k];
    let mut a = 1.0f32;
    while f64::from(a) < need && a < 128.0 {
        a *= 2.0;
    }
    a
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A camera at `eye` looking at the origin (OpenGL axes).
    pub(crate) fn look_at(eye: [f64; 3]) -> [[f64; 4]; 3] {
        // OpenGL: -z towards the origin, +y as close to world +z as can be.
        let back = normalise(eye);
        let right = normalise(cross([0.0, 0.0, 1.0], back));
        let up = cross(back, right);
        [0, 1, 2].map(|i| [right[i], up[i], back[i], eye[i]])
    }

    #[test]
    fn normalisation_centres_on_the_point_the_cameras_look_at_with_up_along_z() {
        // A ring of cameras at radius 10 around (5, -2, 1), looking at it,
        // with the world tilted: up is (0, 1, 0) in the capture.
        let tilt = rotation_onto([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]);
        let centre = [5.0, -2.0, 1.0];
        let poses: Vec<[[f64; 4]; 3]> = (0..12)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 12.0;
                let m = look_at([10.0 * a.cos(), 10.0 * a.sin(), 3.0]);
                let n = Normalisation { rotation: tilt, centre: [0.0; 3], scale: 1.0 }.pose(m);
                let mut n = n;
                for (i, c) in centre.iter().enumerate() {
                    n[i][3] += c;
                }
                n
            })
            .collect();
        let n = Normalisation::of_poses(&poses);
        // Exports map trainer points back: unpoint inverts point.
        for p in [[1.0, 2.0, 3.0], [-7.0, 0.5, 11.0]] {
            let back = n.unpoint(n.point(p));
            assert!((0..3).all(|a| (back[a] - p[a]).abs() < 1e-9), "{p:?} -> {back:?}");
        }
        let moved: Vec<_> = poses.iter().map(|m| n.pose(*m)).collect();
        let mean_distance: f64 = moved.iter().map(|m| norm([m[0][3], m[1][3], m[2][3]])).sum::<f64>() / 12.0;
        assert!((mean_distance - 4.0).abs() < 1e-9, "{mean_distance}");
        let up = normalise(moved.iter().fold([0.0; 3], |a, m| add(a, [m[0][1], m[1][1], m[2][1]])));
        assert!((up[2] - 1.0).abs() < 1e-9, "{up:?}");
        // Every optical axis passes through the new origin.
        for m in &moved {
            let (o, d) = ([m[0][3], m[1][3], m[2][3]], normalise([m[0][2], m[1][2], m[2][2]]));
            let along: f64 = (0..3).map(|i| o[i] * d[i]).sum();
            let off = norm([0, 1, 2].map(|i| o[i] - along * d[i]));
            assert!(off < 1e-6, "{off}");
        }
    }

    #[test]
    fn the_box_holds_most_sparse_points() {
        assert_eq!(aabb_scale_for(&[]), DEFAULT_AABB_SCALE);
        // Points within 1.4 of the origin fit aabb_scale 1 (half side 1.515).
        let near: Vec<[f64; 3]> = (0..100).map(|i| [1.4 * (i as f64 / 100.0), 0.0, 0.0]).collect();
        assert_eq!(aabb_scale_for(&near), 1.0);
        // 5% of points far away do not move it; half of them do.
        let mut some_far = near.clone();
        some_far.extend((0..5).map(|_| [50.0, 0.0, 0.0]));
        assert_eq!(aabb_scale_for(&some_far), 1.0);
        let mut half_far = near.clone();
        half_far.extend((0..100).map(|_| [10.0, 0.0, 0.0]));
        assert_eq!(aabb_scale_for(&half_far), 8.0);
    }
}
