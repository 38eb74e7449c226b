//! instant-ngp's camera path playback, as its `CameraPath::eval_camera_path`
//! does it (instant-ngp `include/neural-graphics-primitives/camera_path.h`
//! and `src/camera_path.cu`):
//!
//! * keyframes carry a timestamp; unless the timestamps strictly increase
//!   from above 0 they are replaced by `(i + 1) / n` (`sanitize_keyframes`);
//! * a play time in [0, 1] is scaled by the path's duration (the last
//!   timestamp for a loop, the one before it otherwise) and located between
//!   two timestamps (`get_pos`): segment `i` and a local `t` in [0, 1];
//! * the segment is evaluated with the file's `spline_order` (default 3):
//!   0 the nearest keyframe, 1 linear, 2 quadratic and 3 cubic uniform
//!   B-splines over keyframes `i-1 .. i+2` (`spline_linear`,
//!   `spline_quadratic`, `spline_cubic`). Keyframes past the ends are the
//!   end keyframes (clamped), or wrap around for a loop;
//! * every field is blended as numbers, the quaternion too: each term is
//!   flipped onto the running sum's hemisphere before it is added (the
//!   shorter rotation), and the result is normalized.
//!
//! The B-splines (orders 2 and 3) smooth the path: they pass near, not
//! through, the keyframes (a cubic one through `(k[i-1] + 4 k[i] +
//! k[i+1]) / 6` at segment ends). Order 1 passes through them.

use glam::{Vec3, Vec4};

/// One camera keyframe in instant-ngp's camera space: rotation `r` as a
/// quaternion `(x, y, z, w)`, position `t`, vertical field of view in
/// degrees, and the fields instant-ngp interpolates along (`slice`,
/// `scale`, `aperture_size`) that a pinhole render does not use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    pub r: Vec4,
    pub t: Vec3,
    pub fov: f32,
    pub slice: f32,
    pub scale: f32,
    pub aperture_size: f32,
    pub timestamp: f32,
}

impl Keyframe {
    /// `CameraKeyframe::operator*`: every field but the timestamp scaled.
    fn times(self, f: f32) -> Keyframe {
        Keyframe {
            r: self.r * f,
            t: self.t * f,
            fov: self.fov * f,
            slice: self.slice * f,
            scale: self.scale * f,
            aperture_size: self.aperture_size * f,
            timestamp: self.timestamp,
        }
    }

    /// `CameraKeyframe::operator+`: `rhs`'s quaternion flipped onto this
    /// one's hemisphere; the timestamp is `rhs`'s.
    fn plus(self, rhs: Keyframe) -> Keyframe {
        let r = if rhs.r.dot(self.r) < 0.0 { -rhs.r } else { rhs.r };
        Keyframe {
            r: self.r + r,
            t: self.t + rhs.t,
            fov: self.fov + rhs.fov,
            slice: self.slice + rhs.slice,
            scale: self.scale + rhs.scale,
            aperture_size: self.aperture_size + rhs.aperture_size,
            timestamp: rhs.timestamp,
        }
    }

    fn normalized(self) -> Keyframe {
        Keyframe { r: self.r.normalize(), ..self }
    }

    /// The rotation as a unit quaternion.
    pub fn rotation(&self) -> glam::Quat {
        glam::Quat::from_xyzw(self.r.x, self.r.y, self.r.z, self.r.w).normalize()
    }
}

/// The weighted sum `sum w_i k_i` in instant-ngp's order (left to right),
/// normalized.
fn blend(terms: &[(Keyframe, f32)]) -> Keyframe {
    let (k0, w0) = terms[0];
    terms[1..].iter().fold(k0.times(w0), |sum, &(k, w)| sum.plus(k.times(w))).normalized()
}

/// The spline orders instant-ngp supports.
pub const MAX_ORDER: u32 = 3;

/// A path of keyframes as instant-ngp plays it back.
#[derive(Clone, Debug, PartialEq)]
pub struct Path {
    keyframes: Vec<Keyframe>,
    looped: bool,
    order: u32,
}

impl Path {
    /// `keyframes` (at least one), played as a loop or not, with a spline
    /// of `order` (0 to [`MAX_ORDER`]). Timestamps are sanitized as
    /// instant-ngp does; returns `None` for no keyframes or a bad order.
    pub fn new(mut keyframes: Vec<Keyframe>, looped: bool, order: u32) -> Option<Path> {
        if keyframes.is_empty() || order > MAX_ORDER {
            return None;
        }
        if !valid_timestamps(&keyframes) {
            let n = keyframes.len() as f32;
            for (i, k) in keyframes.iter_mut().enumerate() {
                k.timestamp = (i + 1) as f32 / n;
            }
        }
        Some(Path { keyframes, looped, order })
    }

    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// `get_keyframe`: wrapped for a loop, clamped otherwise.
    fn key(&self, i: i64) -> Keyframe {
        let n = self.keyframes.len() as i64;
        let i = if self.looped { i.rem_euclid(n) } else { i.clamp(0, n - 1) };
        self.keyframes[i as usize]
    }

    /// `get_pos`: the segment and local parameter of play time `p` in [0, 1].
    fn pos(&self, p: f32) -> (i64, f32) {
        let k = &self.keyframes;
        let n = k.len();
        if n == 1 {
            return (0, p);
        }
        let duration = if self.looped { k[n - 1].timestamp } else { k[n - 2].timestamp };
        let p = p * duration;
        // `std::upper_bound`: the first keyframe stamped after `p`.
        let upper = k.partition_point(|kf| kf.timestamp <= p);
        let last = if self.looped { n - 1 } else { n - 2 };
        let i = upper.min(last);
        let prev = if i == 0 { 0.0 } else { k[i - 1].timestamp };
        (i as i64, (p - prev) / (k[i].timestamp - prev))
    }

    /// `eval_camera_path` at play time `p` (0 = start, 1 = end).
    pub fn eval(&self, p: f32) -> Keyframe {
        let (i, t) = self.pos(p);
        let k = |d: i64| self.key(i + d);
        match self.order {
            0 => k(t.round() as i64),
            1 => blend(&[(k(0), 1.0 - t), (k(1), t)]),
            2 => {
                let tt = t * t;
                blend(&[(k(-1), (1.0 - t) * (1.0 - t) * 0.5), (k(0), (-2.0 * tt + 2.0 * t + 1.0) * 0.5), (k(1), tt * 0.5)])
            }
            _ => {
                let (tt, ttt) = (t * t, t * t * t);
                blend(&[
                    (k(-1), (1.0 - t) * (1.0 - t) * (1.0 - t) / 6.0),
                    (k(0), (3.0 * ttt - 6.0 * tt + 4.0) / 6.0),
                    (k(1), (-3.0 * ttt + 3.0 * tt + 3.0 * t + 1.0) / 6.0),
                    (k(2), ttt / 6.0),
                ])
            }
        }
    }

    /// `n` frames along the path. A loop samples play times `i / n` (the
    /// frame after the last is the first again); an open path `i / (n - 1)`,
    /// so that its last frame is the path's end. (instant-ngp's `run.py`
    /// renders `i / n` for both and never reaches an open path's end.)
    pub fn sample(&self, n: usize) -> Vec<Keyframe> {
        let den = if self.looped { n } else { n.saturating_sub(1) }.max(1) as f32;
        (0..n).map(|i| self.eval(i as f32 / den)).collect()
    }
}

/// `has_valid_timestamps`: strictly increasing from above 0.
fn valid_timestamps(k: &[Keyframe]) -> bool {
    let mut prev = 0.0;
    for kf in k {
        if kf.timestamp <= prev || kf.timestamp.is_nan() {
            return false;
        }
        prev = kf.timestamp;
    }
    true
}
