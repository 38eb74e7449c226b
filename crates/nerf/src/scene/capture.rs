//! The built-in unbounded capture (issue 12): [`Scene::unbounded`] (the
//! built-in objects on a checkered ground under a sky dome, so every pixel
//! is opaque) seen by a band of inward-looking cameras, written in the
//! formats real captures come in, so that every loader can be trained on
//! the same images and compared with the exact poses.
//!
//! [`render_capture`] renders it once; [`write_capture`] writes it as
//!
//! * [`CaptureFormat::Ngp`]: instant-ngp's `transforms.json` (the exact
//!   poses, shared `fl_x fl_y cx cy w h`, `k1 k2 p1 p2` (the fisheye:
//!   `k1 k2 k3 k4` and `is_fisheye`), `aabb_scale`), camera-to-world in
//!   the OpenGL convention as instant-ngp's `scripts/colmap2nerf.py`
//!   writes them;
//! * [`CaptureFormat::Nerfstudio`]: nerfstudio's `transforms.json` as
//!   `ns-process-data` writes it (`colmap_utils.py`, `colmap_to_json`):
//!   `camera_model` OPENCV (OPENCV_FISHEYE for the fisheye), per-frame
//!   intrinsics and distortion,
//!   `colmap_im_id`, the poses in COLMAP's world ([`colmap_world`]) moved
//!   by [`NERFSTUDIO_APPLIED_TRANSFORM`] ([`nerfstudio_world`]), that
//!   transform as `applied_transform`, the sparse points moved the same
//!   way into an ASCII `sparse_pc.ply` (`create_ply_from_colmap`'s layout,
//!   `ply_file_path`), and no instant-ngp box, so the loader's
//!   normalisation and box rule have the work they have on a real one;
//! * [`CaptureFormat::ColmapText`] / [`CaptureFormat::ColmapBinary`]: a
//!   COLMAP sparse model under `sparse/0` (`cameras`, `images`,
//!   `points3D`; the layouts of COLMAP's `scene/reconstruction_io.cc` and
//!   `scripts/python/read_write_model.py`), images in `images/`. COLMAP's
//!   world is the exact world moved by [`colmap_world`] (a rotation, a
//!   translation and a scale), so the loader's normalisation has work to
//!   do; the poses are world-to-camera (`x_cam = R(q) x_world + t`) in
//!   OpenCV axes (x right, y down, z forward), the camera PINHOLE, or
//!   OPENCV (`fx fy cx cy k1 k2 p1 p2`) for the distorted variant, or
//!   OPENCV_FISHEYE (`fx fy cx cy k1 k2 k3 k4`) for the fisheye, and the
//!   points are surface points seen from the training views, with their
//!   colour and their tracks (every view that sees them).
//!
//! Passers-by ([`add_passers_by`]): a block of garbage painted into each
//! training view, and a mask per such view excluding it, written as
//! `masks/view_NNN.png` (8-bit gray, 0 = ignore) and each frame's
//! `mask_path` in the JSON formats (COLMAP models have no masks: their
//! images are written corrupted, as they are).
//!
//! Images are `images/view_NNN.png`, 8-bit RGB (no alpha), named in
//! capture order. Splits: COLMAP's loader holds out every 8th image by
//! sorted name from the first (views 0, 8, 16, ...), instant-ngp's
//! default split (`NgpSplit::EveryNth(8)`) holds out file positions 7, 15,
//! 23, ...: the JSON files list the views from the second on and the first
//! last, so both hold out the same views. Hence `n_views` is a multiple
//! of 8.
//!
//! The exact world is the one the COLMAP loader's normalisation (instant-
//! ngp's colmap2nerf: mean camera up onto +z, the point nearest every
//! optical axis at the origin, mean camera distance 4) gives back: the
//! cameras sit on two evenly spaced rings at distance 4 looking at the
//! origin, with +z up, and [`colmap_world`]'s rotation is the shortest one
//! taking +z to a tilted axis, which the normalisation's shortest rotation
//! undoes exactly. The loaded COLMAP poses therefore equal the exact ones
//! (to rounding), which the tests check before any training.
//!
//! Distortion: the radial-tangential model of OpenCV, COLMAP's OPENCV
//! camera (`sensor/models.h`), instant-ngp and the ray kernel
//! (`kernels/ray_march.wgsl`): a normalised undistorted point (x, y), y
//! down, is seen at `x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 +
//! 2 x^2)`, `y_d = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y`,
//! pixel `(fx x_d + cx, fy y_d + cy)`. The renderer inverts it per sample
//! (Newton's method in f64): pixel -> distorted point -> undistorted
//! point -> ray, which is what the kernel does with its fixed-point
//! iteration.
//!
//! Fisheye ([`CaptureLens::Fisheye`]): OpenCV's fisheye model, COLMAP's
//! OPENCV_FISHEYE camera (`fx fy cx cy k1 k2 k3 k4`) and nerfstudio's
//! `camera_model` OPENCV_FISHEYE: a ray `theta` off the optical axis is
//! seen at normalised radius [`fisheye_radius`] `theta (1 + k1 theta^2 +
//! k2 theta^4 + k3 theta^6 + k4 theta^8)` along its own direction, 120
//! degrees across the image; the renderer inverts the radius by Newton's
//! method in f64 ([`Lens::fisheye_angle`]), the kernel by its own
//! fixed-point iteration.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::tracer::{self, Ray, Scene, V3};
use super::{look_at_origin, spherical, SceneError, SAMPLES_PER_AXIS};
use crate::dataset::colmap::HOLDOUT_EVERY;
// The shortest rotation: the one the loaders' normalisation undoes.
use crate::dataset::normalise::rotation_onto;

/// Distance of every camera from the origin (the normalisation's 4).
pub const CAPTURE_RADIUS: f64 = 4.0;
/// Elevations (radians) of the two camera rings; even views on the first.
pub const RING_ELEVATIONS: [f64; 2] = [0.22, 0.5];
/// The distorted variant's `k1 k2 p1 p2`: a strong barrel (the corner of
/// a 48x36 image moves by about 2 pixels) and a little tangential.
pub const DISTORTION: [f64; 4] = [-0.3, 0.08, 0.002, -0.0015];
/// The fisheye variant's `k1 k2 k3 k4` (OpenCV's fisheye model): the
/// image edge 9% farther out than the equidistant lens puts it, 2 pixels
/// at 48x36.
pub const FISHEYE_DISTORTION: [f64; 4] = [0.1, -0.02, 0.004, -0.0005];
/// The fisheye variant's horizontal half field of view (radians): 60
/// degrees, 120 across, and 75 degrees off the axis at the corners.
pub const FISHEYE_HALF_FOV: f64 = std::f64::consts::FRAC_PI_3;
/// instant-ngp's `scale` (the loaders' default; the box rule uses it).
const NGP_SCALE: f64 = 0.33;
/// The share of points the `aabb_scale` box must hold (the COLMAP loader's).
const POINTS_IN_BOX: f64 = 0.9;

/// A similarity `x' = s R x + t` from the exact world into COLMAP's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub rotation: [[f64; 3]; 3],
    pub translation: V3,
    pub scale: f64,
}

impl Similarity {
    pub fn point(&self, p: V3) -> V3 {
        let r = mat_vec(&self.rotation, p);
        [0, 1, 2].map(|i| self.scale * r[i] + self.translation[i])
    }

    /// A camera-to-world pose of the exact world in the moved one: the
    /// axes turned, the centre moved (a camera's axes stay unit vectors).
    pub fn pose(&self, c2w: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
        let centre = self.point([c2w[0][3], c2w[1][3], c2w[2][3]]);
        let mut out = [[0.0, 0.0, 0.0, 1.0]; 4];
        for i in 0..3 {
            for j in 0..3 {
                out[i][j] = (0..3).map(|k| self.rotation[i][k] * c2w[k][j]).sum();
            }
            out[i][3] = centre[i];
        }
        out
    }
}

/// COLMAP's world: the exact world turned by the shortest rotation taking
/// +z to (0.3, -0.5, 0.8) (normalised), scaled by 0.37 and moved to
/// (2.5, -1, 7). Any reconstruction is known up to such a similarity.
pub fn colmap_world() -> Similarity {
    Similarity {
        rotation: rotation_onto([0.0, 0.0, 1.0], tracer::normalize([0.3, -0.5, 0.8])),
        translation: [2.5, -1.0, 7.0],
        scale: 0.37,
    }
}

/// What `ns-process-data` applies to COLMAP's world (unless told to keep
/// it): rows 0, 2, 1 of the identity, the last negated, turning COLMAP's
/// usual gravity guess (-y) into +z. (nerfstudio before 1.0 swapped x and
/// y instead: `[[0,1,0,0],[1,0,0,0],[0,0,-1,0]]`; the loader reads any
/// similarity.)
pub const NERFSTUDIO_APPLIED_TRANSFORM: [[f64; 4]; 3] = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0]];

/// nerfstudio's world: [`colmap_world`] and then
/// [`NERFSTUDIO_APPLIED_TRANSFORM`].
pub fn nerfstudio_world() -> Similarity {
    let c = colmap_world();
    let a = NERFSTUDIO_APPLIED_TRANSFORM.map(|row| [row[0], row[1], row[2]]);
    let t = [0, 1, 2].map(|i| NERFSTUDIO_APPLIED_TRANSFORM[i][3]);
    let rotation = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * c.rotation[k][j]).sum::<f64>()));
    let moved = mat_vec(&a, c.translation);
    Similarity { rotation, translation: [0, 1, 2].map(|i| moved[i] + t[i]), scale: c.scale }
}

/// Which lens [`render_capture`] renders through.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CaptureLens {
    /// A 40 degree pinhole.
    #[default]
    Pinhole,
    /// The pinhole through [`DISTORTION`] (COLMAP's OPENCV camera).
    Distorted,
    /// A 120 degree fisheye, OpenCV's model with [`FISHEYE_DISTORTION`]
    /// (COLMAP's OPENCV_FISHEYE camera).
    Fisheye,
}

/// A camera's lens, in pixels: a pinhole with OpenCV's radial-tangential
/// distortion, or OpenCV's fisheye.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `k1 k2 p1 p2`, or `k1 k2 k3 k4` for the fisheye.
    pub distortion: [f64; 4],
    /// OpenCV's fisheye model (see the module docs).
    pub fisheye: bool,
}

impl Lens {
    /// The capture's lens for a `width x height` image: square pixels,
    /// the principal point a little off the centre (so a loader that
    /// assumes the centre is caught), and a 40 degree horizontal field of
    /// view, distorted by [`DISTORTION`] or not, or the fisheye's
    /// [`FISHEYE_HALF_FOV`] with [`FISHEYE_DISTORTION`].
    pub fn for_image(width: u32, height: u32, kind: CaptureLens) -> Lens {
        let (cx, cy) = (0.5 * f64::from(width) + 0.4, 0.5 * f64::from(height) - 0.3);
        let pinhole = 0.5 * f64::from(width) / (0.5 * 40f64.to_radians()).tan();
        match kind {
            CaptureLens::Pinhole => Lens { fx: pinhole, fy: pinhole, cx, cy, distortion: [0.0; 4], fisheye: false },
            CaptureLens::Distorted => Lens { fx: pinhole, fy: pinhole, cx, cy, distortion: DISTORTION, fisheye: false },
            CaptureLens::Fisheye => {
                let k = FISHEYE_DISTORTION;
                let f = 0.5 * f64::from(width) / fisheye_radius(FISHEYE_HALF_FOV, k);
                Lens { fx: f, fy: f, cx, cy, distortion: k, fisheye: true }
            }
        }
    }

    /// The distorted normalised point of the undistorted `x`.
    pub fn distort(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let [k1, k2, p1, p2] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * k2);
        [x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y]
    }

    /// The undistorted normalised point seen at distorted `d`: Newton's
    /// method on [`Lens::distort`]; `None` if it does not converge.
    pub fn undistort(&self, d: [f64; 2]) -> Option<[f64; 2]> {
        let [k1, k2, p1, p2] = self.distortion;
        let mut u = d;
        for _ in 0..50 {
            let f = self.distort(u);
            let e = [f[0] - d[0], f[1] - d[1]];
            if e[0].abs() < 1e-14 && e[1].abs() < 1e-14 {
                return Some(u);
            }
            let [x, y] = u;
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * k2);
            let dr = 2.0 * (k1 + 2.0 * k2 * r2); // d radial / dx = x dr, / dy = y dr
            let j = [
                [radial + x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x, x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y],
                [x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y, radial + y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x],
            ];
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.is_nan() || det.abs() <= 1e-12 {
                return None;
            }
            u = [u[0] - (j[1][1] * e[0] - j[0][1] * e[1]) / det, u[1] - (j[0][0] * e[1] - j[1][0] * e[0]) / det];
        }
        None
    }

    /// The fisheye's angle off the optical axis seen at distorted radius
    /// `theta_d`: Newton's method on [`fisheye_radius`] (f64, to 1e-14);
    /// `None` if it does not converge.
    pub fn fisheye_angle(&self, theta_d: f64) -> Option<f64> {
        let k = self.distortion;
        let mut theta = theta_d;
        for _ in 0..50 {
            let e = fisheye_radius(theta, k) - theta_d;
            if e.abs() < 1e-14 {
                return Some(theta);
            }
            let t = theta * theta;
            let slope = 1.0 + t * (3.0 * k[0] + t * (5.0 * k[1] + t * (7.0 * k[2] + t * 9.0 * k[3])));
            if slope.is_nan() || slope <= 1e-12 {
                return None;
            }
            theta -= e / slope;
        }
        None
    }

    /// The direction (camera axes, OpenGL: looking down -z, +y up) of the
    /// ray through pixel position (`px`, `py`) (origin at the image's
    /// top-left corner, as COLMAP and the ray kernel count).
    pub fn camera_direction(&self, px: f64, py: f64) -> Option<V3> {
        let seen = [(px - self.cx) / self.fx, (py - self.cy) / self.fy];
        if self.fisheye {
            // Seen at radius theta_d along the ray's own direction.
            let theta_d = seen[0].hypot(seen[1]);
            if theta_d == 0.0 {
                return Some([0.0, 0.0, -1.0]);
            }
            let theta = self.fisheye_angle(theta_d)?;
            let s = theta.sin() / theta_d;
            return Some([s * seen[0], -s * seen[1], -theta.cos()]);
        }
        let [x, y] = self.undistort(seen)?;
        Some([x, -y, -1.0])
    }

    /// The world ray through pixel position (`px`, `py`) of the camera
    /// `c2w` (OpenGL convention).
    pub fn ray(&self, c2w: &[[f64; 4]; 4], px: f64, py: f64) -> Option<Ray> {
        let d = self.camera_direction(px, py)?;
        let dir = [0, 1, 2].map(|i| c2w[i][0] * d[0] + c2w[i][1] * d[1] + c2w[i][2] * d[2]);
        Some(Ray { origin: [c2w[0][3], c2w[1][3], c2w[2][3]], dir })
    }

    /// The pixel position where world point `p` is seen by `c2w`, `None`
    /// behind a pinhole (a fisheye sees all around but straight back).
    pub fn project(&self, c2w: &[[f64; 4]; 4], p: V3) -> Option<[f64; 2]> {
        let rel = [0, 1, 2].map(|i| p[i] - c2w[i][3]);
        // Camera axes (OpenGL) are the columns of the rotation.
        let cam = [0, 1, 2].map(|j| (0..3).map(|i| c2w[i][j] * rel[i]).sum::<f64>());
        let [xd, yd] = if self.fisheye {
            // OpenCV axes: x right, y down, z forward.
            let (x, y, z) = (cam[0], -cam[1], -cam[2]);
            let r = x.hypot(y);
            let theta = r.atan2(z);
            if r == 0.0 {
                if z <= 0.0 {
                    return None;
                }
                [0.0, 0.0]
            } else {
                let theta_d = fisheye_radius(theta, self.distortion);
                [theta_d * x / r, theta_d * y / r]
            }
        } else {
            if cam[2] >= -1e-9 {
                return None;
            }
            self.distort([cam[0] / -cam[2], -cam[1] / -cam[2]])
        };
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }
}

/// OpenCV's fisheye model: the distorted radius (normalised) of a ray
/// `theta` off the axis, theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 +
/// k4 theta^8).
pub fn fisheye_radius(theta: f64, k: [f64; 4]) -> f64 {
    let t = theta * theta;
    theta * (1.0 + t * (k[0] + t * (k[1] + t * (k[2] + t * k[3]))))
}

/// What [`render_capture`] renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CaptureOptions {
    pub width: u32,
    pub height: u32,
    /// A multiple of 8 (see the module docs), at least 8.
    pub n_views: usize,
    /// Surface points drawn for COLMAP's `points3D` (those seen by fewer
    /// than two views are dropped, as COLMAP cannot triangulate them).
    pub n_points: usize,
    pub seed: u64,
    /// The lens the views are rendered through.
    pub lens: CaptureLens,
}

impl Default for CaptureOptions {
    /// 64x48, 32 views, 4000 points, seed 0, the pinhole.
    fn default() -> Self {
        CaptureOptions { width: 64, height: 48, n_views: 32, n_points: 4000, seed: 0, lens: CaptureLens::Pinhole }
    }
}

/// A 3-D point of the sparse model: where it is (exact world), its colour
/// and every view that sees it with the pixel position there.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub position: V3,
    pub color: [u8; 3],
    pub track: Vec<(usize, [f64; 2])>,
}

/// The rendered capture, in the exact world.
#[derive(Clone, Debug)]
pub struct Capture {
    pub width: u32,
    pub height: u32,
    /// `view_NNN.png`, capture order (= sorted order).
    pub names: Vec<String>,
    /// Camera-to-world, OpenGL convention, capture order.
    pub poses: Vec<[[f64; 4]; 4]>,
    pub lens: Lens,
    pub images: Vec<image::RgbImage>,
    pub points: Vec<Point>,
    /// The box that holds 90% of the points (the COLMAP loader's rule).
    pub aabb_scale: f64,
    /// Per view, capture order: the mask [`add_passers_by`] wrote (255
    /// keep, 0 a passer-by), or none. Empty: no view has one.
    pub masks: Vec<Option<image::GrayImage>>,
}

/// The formats [`write_capture`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureFormat {
    Ngp,
    Nerfstudio,
    ColmapText,
    ColmapBinary,
}

impl CaptureFormat {
    pub const ALL: [CaptureFormat; 4] = [CaptureFormat::Ngp, CaptureFormat::Nerfstudio, CaptureFormat::ColmapText, CaptureFormat::ColmapBinary];

    pub fn name(self) -> &'static str {
        match self {
            CaptureFormat::Ngp => "ngp",
            CaptureFormat::Nerfstudio => "nerfstudio",
            CaptureFormat::ColmapText => "colmap-text",
            CaptureFormat::ColmapBinary => "colmap-binary",
        }
    }
}

impl std::str::FromStr for CaptureFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        CaptureFormat::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| format!("unknown capture format `{s}` (ngp, nerfstudio, colmap-text or colmap-binary)"))
    }
}

/// The capture's camera poses (camera-to-world, OpenGL), capture order:
/// view `k` on ring `k % 2`, the rings evenly spaced in azimuth (the
/// second turned by half a step), every camera looking at the origin.
pub fn capture_poses(n_views: usize) -> Vec<[[f64; 4]; 4]> {
    let per_ring = (n_views / 2).max(1);
    (0..n_views)
        .map(|k| {
            let ring = k % 2;
            let az = std::f64::consts::TAU * ((k / 2) as f64 + 0.5 * ring as f64) / per_ring as f64;
            look_at_origin(spherical(az, RING_ELEVATIONS[ring], CAPTURE_RADIUS))
        })
        .collect()
}

fn check(opts: &CaptureOptions) -> Result<(), SceneError> {
    if opts.width == 0 || opts.height == 0 {
        return Err(SceneError::Options(format!("image size {}x{} is empty", opts.width, opts.height)));
    }
    if opts.n_views == 0 || !opts.n_views.is_multiple_of(HOLDOUT_EVERY) {
        return Err(SceneError::Options(format!(
            "{} views: the capture needs a positive multiple of {HOLDOUT_EVERY} (so every loader holds out the same views)",
            opts.n_views
        )));
    }
    Ok(())
}

/// Renders the capture: every view (anti-aliased like [`super::render_view`],
/// through the lens) and the sparse points.
pub fn render_capture(opts: &CaptureOptions) -> Result<Capture, SceneError> {
    check(opts)?;
    let scene = Scene::unbounded();
    let lens = Lens::for_image(opts.width, opts.height, opts.lens);
    let poses = capture_poses(opts.n_views);
    let names: Vec<String> = (0..opts.n_views).map(|k| format!("view_{k:03}.png")).collect();
    let mut images = Vec::with_capacity(poses.len());
    for (k, c2w) in poses.iter().enumerate() {
        let seed = opts.seed ^ (k as u64).wrapping_mul(0x2545_F491_4F6C_DD1D);
        images.push(render(&scene, &lens, c2w, opts.width, opts.height, seed)?);
    }
    let points = sparse_points(&scene, &lens, &poses, opts);
    let aabb_scale = aabb_scale_for(&points);
    Ok(Capture { width: opts.width, height: opts.height, names, poses, lens, images, points, aabb_scale, masks: Vec::new() })
}

/// Paints a "passer-by" into every training view (not the held-out ones,
/// views `k % 8 == 0`, which stay the clean scene to score against): a
/// block of noisy magenta, a third to a half of the image on each side,
/// at a random place, which no other view sees, as a person walking
/// through a capture is in one photo and gone from the next. Each such
/// view gets a mask excluding exactly the block (nerfstudio's
/// `mask_path`), which [`write_capture`] writes beside the images for the
/// JSON formats. Clear `masks` to write the same corrupted views without.
pub fn add_passers_by(capture: &mut Capture, seed: u64) {
    let (w, h) = (capture.width, capture.height);
    let mut rng = Pcg64::seed_from_u64(seed ^ 0x7061_7373_6572_7362);
    capture.masks = vec![None; capture.images.len()];
    for (k, (img, mask)) in capture.images.iter_mut().zip(&mut capture.masks).enumerate() {
        if k % HOLDOUT_EVERY == 0 {
            continue;
        }
        let (bw, bh) = (rng.random_range(w / 3..=w / 2).max(1), rng.random_range(h / 3..=h / 2).max(1));
        let (x0, y0) = (rng.random_range(0..=w - bw), rng.random_range(0..=h - bh));
        let mut m = image::GrayImage::from_pixel(w, h, image::Luma([255]));
        // One person in a magenta coat (a colour the scene does not have)
        // with noise on it: what a field fits as floaters if it is shown
        // them, where random colours alone would mostly average out.
        for y in y0..y0 + bh {
            for x in x0..x0 + bw {
                let noise: [u8; 3] = rng.random();
                img.put_pixel(x, y, image::Rgb([225 + noise[0] / 8, noise[1] / 8, 225 + noise[2] / 8]));
                m.put_pixel(x, y, image::Luma([0]));
            }
        }
        *mask = Some(m);
    }
}

/// A view's mask file, relative to the capture folder.
pub fn mask_name(view_name: &str) -> String {
    format!("masks/{view_name}")
}

fn render(scene: &Scene, lens: &Lens, c2w: &[[f64; 4]; 4], width: u32, height: u32, seed: u64) -> Result<image::RgbImage, SceneError> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = SAMPLES_PER_AXIS;
    let mut img = image::RgbImage::new(width, height);
    for py in 0..height {
        for px in 0..width {
            let mut sum = [0.0f64; 3];
            for sy in 0..n {
                for sx in 0..n {
                    let x = f64::from(px) + (sx as f64 + rng.random::<f64>()) / n as f64;
                    let y = f64::from(py) + (sy as f64 + rng.random::<f64>()) / n as f64;
                    let c = lens
                        .ray(c2w, x, y)
                        .and_then(|ray| scene.shade(&ray))
                        .ok_or_else(|| SceneError::Options(format!("the ray through pixel ({x:.2}, {y:.2}) escapes the environment")))?;
                    sum = tracer::add(sum, c);
                }
            }
            let q = |v: f64| ((v / (n * n) as f64).clamp(0.0, 1.0) * 255.0).round() as u8;
            img.put_pixel(px, py, image::Rgb([q(sum[0]), q(sum[1]), q(sum[2])]));
        }
    }
    Ok(img)
}

/// Surface points hit through random pixels of random views, each with
/// every view that sees it (in the image, nothing in front), kept when
/// two views or more see it.
fn sparse_points(scene: &Scene, lens: &Lens, poses: &[[[f64; 4]; 4]], opts: &CaptureOptions) -> Vec<Point> {
    let mut rng = Pcg64::seed_from_u64(opts.seed ^ 0x5EED_0FC0_1AB0);
    let (w, h) = (f64::from(opts.width), f64::from(opts.height));
    let mut points = Vec::with_capacity(opts.n_points);
    for _ in 0..opts.n_points {
        let view = rng.random_range(0..poses.len());
        let (px, py) = (rng.random::<f64>() * w, rng.random::<f64>() * h);
        let Some(ray) = lens.ray(&poses[view], px, py) else { continue };
        let (Some(hit), Some(c)) = (scene.hit(&ray), scene.shade(&ray)) else { continue };
        let p = ray.at(hit.t);
        let track: Vec<(usize, [f64; 2])> = poses
            .iter()
            .enumerate()
            .filter_map(|(k, c2w)| {
                let xy = lens.project(c2w, p)?;
                let inside = xy[0] >= 0.0 && xy[0] < w && xy[1] >= 0.0 && xy[1] < h;
                let eye = [c2w[0][3], c2w[1][3], c2w[2][3]];
                (inside && scene.visible_from(eye, p, 1e-6)).then_some((k, xy))
            })
            .collect();
        if track.len() >= 2 {
            points.push(Point { position: p, color: c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8), track });
        }
    }
    points
}

/// The smallest power-of-two `aabb_scale` in [1, 128] whose box (half side
/// `0.5 aabb_scale / 0.33` around the origin) holds 90% of the points by
/// their largest coordinate: the rule `dataset::colmap` applies to the
/// normalised sparse points, so the exact-pose files get the box the COLMAP
/// loader derives (the tests check they agree).
fn aabb_scale_for(points: &[Point]) -> f64 {
    let mut extent: Vec<f64> = points.iter().map(|p| p.position.iter().fold(0.0f64, |m, v| m.max(v.abs()))).collect();
    if extent.is_empty() {
        return 16.0;
    }
    extent.sort_by(f64::total_cmp);
    let k = ((POINTS_IN_BOX * extent.len() as f64).ceil() as usize).clamp(1, extent.len()) - 1;
    let need = 2.0 * NGP_SCALE * extent[k];
    let mut a = 1.0;
    while a < need && a < 128.0 {
        a *= 2.0;
    }
    a
}

// ---- writers --------------------------------------------------------------

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SceneError + '_ {
    move |source| SceneError::Io { path: path.to_path_buf(), source }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), SceneError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    std::fs::write(path, bytes).map_err(io(path))
}

/// Writes `capture` to `dir` in `format` (see the module docs). Creates
/// `dir` if needed; overwrites files.
pub fn write_capture(dir: &Path, capture: &Capture, format: CaptureFormat) -> Result<(), SceneError> {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).map_err(io(&images))?;
    for (name, img) in capture.names.iter().zip(&capture.images) {
        let path = images.join(name);
        img.save_with_format(&path, image::ImageFormat::Png).map_err(|source| SceneError::Image { path: path.clone(), source })?;
    }
    // Only the JSON formats name masks (COLMAP models have no field for one).
    let json_format = matches!(format, CaptureFormat::Ngp | CaptureFormat::Nerfstudio);
    for (name, mask) in capture.names.iter().zip(&capture.masks).filter(|_| json_format) {
        if let Some(m) = mask {
            let path = dir.join(mask_name(name));
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).map_err(io(parent))?;
            }
            m.save_with_format(&path, image::ImageFormat::Png).map_err(|source| SceneError::Image { path: path.clone(), source })?;
        }
    }
    match format {
        CaptureFormat::Ngp | CaptureFormat::Nerfstudio => {
            let nerfstudio = format == CaptureFormat::Nerfstudio;
            let json = transforms_json(capture, nerfstudio);
            let path = dir.join("transforms.json");
            let text = serde_json::to_string_pretty(&json).map_err(|source| SceneError::Json { path: path.clone(), source })?;
            write_file(&path, text.as_bytes())?;
            if nerfstudio {
                write_file(&dir.join(SPARSE_PC), &sparse_pc_ply(capture, &nerfstudio_world()))?;
            }
            Ok(())
        }
        CaptureFormat::ColmapText | CaptureFormat::ColmapBinary => {
            let model = colmap_model(capture, &colmap_world());
            let sparse = dir.join("sparse").join("0");
            let files = if format == CaptureFormat::ColmapText { model.text() } else { model.binary() };
            for (name, bytes) in files {
                write_file(&sparse.join(name), &bytes)?;
            }
            Ok(())
        }
    }
}

/// The view order of the JSON files: from the second view on, the first
/// last (see the module docs: the held-out views then match COLMAP's).
pub fn json_order(n_views: usize) -> Vec<usize> {
    (1..n_views).chain((n_views > 0).then_some(0)).collect()
}

/// nerfstudio's sparse point file, beside `transforms.json`.
const SPARSE_PC: &str = "sparse_pc.ply";

/// The points in the world `sim` moves them to, as `create_ply_from_colmap`
/// writes them: ASCII, float x y z and uint8 colours, Python's `{:8f}`
/// (six decimals).
fn sparse_pc_ply(c: &Capture, sim: &Similarity) -> Vec<u8> {
    use std::fmt::Write;
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uint8 red\nproperty uint8 green\nproperty uint8 blue\nend_header\n",
        c.points.len()
    );
    for p in &c.points {
        let [x, y, z] = sim.point(p.position);
        let _ = writeln!(s, "{x:8.6} {y:8.6} {z:8.6} {} {} {}", p.color[0], p.color[1], p.color[2]);
    }
    s.into_bytes()
}

fn transforms_json(c: &Capture, nerfstudio: bool) -> serde_json::Value {
    use serde_json::json;
    let l = &c.lens;
    let [k1, k2, a, b] = l.distortion;
    // nerfstudio's OPENCV_FISHEYE has k3 k4 where OPENCV has p1 p2
    // (`colmap_utils.py`, `parse_colmap_camera_params`).
    let (model, third, fourth) = if l.fisheye { ("OPENCV_FISHEYE", "k3", "k4") } else { ("OPENCV", "p1", "p2") };
    let mut intrinsics = json!({
        "fl_x": l.fx, "fl_y": l.fy, "cx": l.cx, "cy": l.cy, "w": c.width, "h": c.height, "k1": k1, "k2": k2,
    });
    if let Some(m) = intrinsics.as_object_mut() {
        m.insert(third.into(), json!(a));
        m.insert(fourth.into(), json!(b));
    }
    let frames: Vec<serde_json::Value> = json_order(c.names.len())
        .into_iter()
        .map(|k| {
            let pose = if nerfstudio { nerfstudio_world().pose(&c.poses[k]) } else { c.poses[k] };
            let mut f = json!({ "file_path": format!("images/{}", c.names[k]), "transform_matrix": pose });
            if let (Some(Some(_)), Some(o)) = (c.masks.get(k), f.as_object_mut()) {
                o.insert("mask_path".into(), json!(mask_name(&c.names[k])));
            }
            if nerfstudio {
                // nerfstudio's data parser reads intrinsics per frame when
                // they are there (nerfstudio/data/dataparsers/nerfstudio_dataparser.py).
                if let (Some(f), Some(i)) = (f.as_object_mut(), intrinsics.as_object()) {
                    f.extend(i.clone());
                    f.insert("colmap_im_id".into(), json!(colmap_image_id(k, c.names.len())));
                }
            }
            f
        })
        .collect();
    let mut out = if nerfstudio {
        // No shared intrinsics: every frame has its own. No box either:
        // the loader normalises the poses and picks it from the points.
        json!({
            "camera_model": model,
            "applied_transform": NERFSTUDIO_APPLIED_TRANSFORM,
            "ply_file_path": SPARSE_PC,
        })
    } else {
        let mut o = intrinsics.clone();
        if let Some(m) = o.as_object_mut() {
            if l.fisheye {
                // What instant-ngp's colmap2nerf.py writes for an
                // OPENCV_FISHEYE camera: k1..k4, zero p1 p2, `is_fisheye`.
                m.insert("p1".into(), json!(0.0));
                m.insert("p2".into(), json!(0.0));
                m.insert("is_fisheye".into(), json!(true));
            } else {
                m.insert("camera_model".into(), json!(model));
            }
            m.insert("aabb_scale".into(), json!(c.aabb_scale));
        }
        o
    };
    if let Some(m) = out.as_object_mut() {
        m.insert("frames".into(), json!(frames));
    }
    out
}

/// COLMAP image ids are not in name order (COLMAP numbers images as it
/// registers them): view `k` of `n` gets id `n - k`, so a loader that
/// sorted by id rather than by name would be caught.
pub fn colmap_image_id(k: usize, n: usize) -> u32 {
    (n - k) as u32
}

/// A COLMAP model as written: one camera, the images, the points.
#[derive(Clone, Debug, PartialEq)]
pub struct WrittenModel {
    /// COLMAP model name and params in COLMAP's order.
    pub model: &'static str,
    pub model_id: i32,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
    /// By id.
    pub images: Vec<WrittenImage>,
    pub points: Vec<WrittenPoint>,
}

/// An image record: (id, qvec (w, x, y, z), tvec, name, 2-D points
/// (pixel position, point id)).
pub type WrittenImage = (u32, [f64; 4], V3, String, Vec<([f64; 2], i64)>);
/// A point record: (id, position, colour, track (image id, 2-D point index)).
pub type WrittenPoint = (u64, V3, [u8; 3], Vec<(u32, u32)>);

/// The capture as a COLMAP model in the world `sim` moves it to.
pub fn colmap_model(c: &Capture, sim: &Similarity) -> WrittenModel {
    let n = c.names.len();
    let l = &c.lens;
    // COLMAP's model ids (`sensor/models.h`): PINHOLE 1, OPENCV 4,
    // OPENCV_FISHEYE 5.
    let [k1, k2, a, b] = l.distortion;
    let (model, model_id, params) = if l.fisheye {
        ("OPENCV_FISHEYE", 5, vec![l.fx, l.fy, l.cx, l.cy, k1, k2, a, b])
    } else if l.distortion == [0.0; 4] {
        ("PINHOLE", 1, vec![l.fx, l.fy, l.cx, l.cy])
    } else {
        ("OPENCV", 4, vec![l.fx, l.fy, l.cx, l.cy, k1, k2, a, b])
    };
    // 2-D points per view, in point order; their index is POINT2D_IDX.
    let mut points2d: Vec<Vec<([f64; 2], i64)>> = vec![Vec::new(); n];
    let mut points = Vec::with_capacity(c.points.len());
    for (i, p) in c.points.iter().enumerate() {
        let id = i as u64 + 1;
        let track = p
            .track
            .iter()
            .map(|&(k, xy)| {
                points2d[k].push((xy, id as i64));
                (colmap_image_id(k, n), (points2d[k].len() - 1) as u32)
            })
            .collect();
        points.push((id, sim.point(p.position), p.color, track));
    }
    let mut images: Vec<_> = (0..n)
        .map(|k| {
            let (q, t) = world_to_camera(&c.poses[k], sim);
            (colmap_image_id(k, n), q, t, c.names[k].clone(), std::mem::take(&mut points2d[k]))
        })
        .collect();
    images.sort_by_key(|im| im.0);
    WrittenModel { model, model_id, width: u64::from(c.width), height: u64::from(c.height), params, images, points }
}

/// COLMAP's pose of a camera-to-world (OpenGL, exact world) camera in the
/// world `sim` moves it to: `R` the world-to-camera rotation in OpenCV axes
/// as a unit quaternion (w, x, y, z) with w >= 0, `t = -R C`.
pub fn world_to_camera(c2w: &[[f64; 4]; 4], sim: &Similarity) -> ([f64; 4], V3) {
    // Camera-to-world rotation in COLMAP's world, OpenCV axes (y, z flipped).
    let r_c2w = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| sim.rotation[i][k] * c2w[k][j]).sum::<f64>() * if j == 0 { 1.0 } else { -1.0 }));
    let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| r_c2w[j][i]));
    let centre = sim.point([c2w[0][3], c2w[1][3], c2w[2][3]]);
    let t = [0, 1, 2].map(|i| -(0..3).map(|k| r[i][k] * centre[k]).sum::<f64>());
    (quaternion(&r), t)
}

/// A rotation matrix as a unit quaternion (w, x, y, z), w >= 0 (Shepperd's
/// method: the largest of the four squares first, for accuracy).
fn quaternion(r: &[[f64; 3]; 3]) -> [f64; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [(r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [(r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [(r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s]
    };
    if q[0] < 0.0 {
        q.map(|v| -v)
    } else {
        q
    }
}

impl WrittenModel {
    /// `cameras.txt`, `images.txt`, `points3D.txt` as COLMAP writes them
    /// (`WriteCamerasText`, `WriteImagesText`, `WritePoints3DText`): `#`
    /// headers, one camera per line, two lines per image (the pose, then
    /// `X Y POINT3D_ID` triples, -1 for none), one point per line with its
    /// track as `IMAGE_ID POINT2D_IDX` pairs. Numbers in Rust's shortest
    /// round-trip form, so the text reads back to the same f64.
    pub fn text(&self) -> Vec<(&'static str, Vec<u8>)> {
        use std::fmt::Write;
        let join = |v: &[f64]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" ");
        let mut cameras = String::from("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n");
        let _ = writeln!(cameras, "1 {} {} {} {}", self.model, self.width, self.height, join(&self.params));
        let observations: usize = self.images.iter().map(|im| im.4.len()).sum();
        let mut images = format!(
            "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n# Number of images: {}, mean observations per image: {}\n",
            self.images.len(),
            observations as f64 / self.images.len().max(1) as f64
        );
        for (id, q, t, name, pts) in &self.images {
            let _ = writeln!(images, "{id} {} {} 1 {name}", join(q), join(t));
            let line: Vec<String> = pts.iter().map(|(xy, p)| format!("{} {} {p}", xy[0], xy[1])).collect();
            let _ = writeln!(images, "{}", line.join(" "));
        }
        let mut points = format!(
            "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n# Number of points: {}, mean track length: {}\n",
            self.points.len(),
            observations as f64 / self.points.len().max(1) as f64
        );
        for (id, p, c, track) in &self.points {
            let track: Vec<String> = track.iter().map(|(i, j)| format!("{i} {j}")).collect();
            // The exact surface: no reprojection error.
            let _ = writeln!(points, "{id} {} {} {} {} 0 {}", join(p), c[0], c[1], c[2], track.join(" "));
        }
        vec![("cameras.txt", cameras.into_bytes()), ("images.txt", images.into_bytes()), ("points3D.txt", points.into_bytes())]
    }

    /// `cameras.bin`, `images.bin`, `points3D.bin` (`WriteCamerasBinary`
    /// and friends; `read_write_model.py`): little-endian; counts u64;
    /// camera `i32 id, i32 model_id, u64 width, u64 height, f64 params[]`;
    /// image `i32 id, f64 qvec[4], f64 tvec[3], i32 camera_id, name\0,
    /// u64 n, (f64 x, f64 y, i64 point3D_id)[n]`; point `u64 id, f64
    /// xyz[3], u8 rgb[3], f64 error, u64 n, (i32 image_id, i32
    /// point2D_idx)[n]`.
    pub fn binary(&self) -> Vec<(&'static str, Vec<u8>)> {
        let mut cameras = Vec::new();
        cameras.extend(1u64.to_le_bytes());
        cameras.extend(1i32.to_le_bytes());
        cameras.extend(self.model_id.to_le_bytes());
        cameras.extend(self.width.to_le_bytes());
        cameras.extend(self.height.to_le_bytes());
        for p in &self.params {
            cameras.extend(p.to_le_bytes());
        }
        let mut images = Vec::new();
        images.extend((self.images.len() as u64).to_le_bytes());
        for (id, q, t, name, pts) in &self.images {
            images.extend((*id as i32).to_le_bytes());
            for v in q.iter().chain(t) {
                images.extend(v.to_le_bytes());
            }
            images.extend(1i32.to_le_bytes());
            images.extend(name.as_bytes());
            images.push(0);
            images.extend((pts.len() as u64).to_le_bytes());
            for (xy, p) in pts {
                images.extend(xy[0].to_le_bytes());
                images.extend(xy[1].to_le_bytes());
                images.extend(p.to_le_bytes());
            }
        }
        let mut points = Vec::new();
        points.extend((self.points.len() as u64).to_le_bytes());
        for (id, p, c, track) in &self.points {
            points.extend(id.to_le_bytes());
            for v in p {
                points.extend(v.to_le_bytes());
            }
            points.extend(c);
            points.extend(0f64.to_le_bytes());
            points.extend((track.len() as u64).to_le_bytes());
            for (i, j) in track {
                points.extend((*i as i32).to_le_bytes());
                points.extend((*j as i32).to_le_bytes());
            }
        }
        vec![("cameras.bin", cameras), ("images.bin", images), ("points3D.bin", points)]
    }
}

// ---- small linear algebra -------------------------------------------------

fn mat_vec(m: &[[f64; 3]; 3], v: V3) -> V3 {
    [0, 1, 2].map(|i| (0..3).map(|k| m[i][k] * v[k]).sum())
}

#[cfg(test)]
mod tests;
