//! `scene`: the built-in demo scene for `yamata demo`, generated with no
//! download.
//!
//! [`tracer`] is an independent analytic ray tracer (spheres and a box with
//! procedural textures, Lambertian light + ambient, hard shadows). This
//! module places NeRF-synthetic style cameras on a sphere around the scene
//! and [`write_nerf_synthetic`] writes exactly the Blender layout:
//!
//! ```text
//! DIR/transforms_{train,val,test}.json   camera_angle_x, frames[{file_path, transform_matrix}]
//! DIR/{train,val,test}/r_{i}.png          RGBA 8-bit, alpha 0 on the background
//! ```
//!
//! `file_path` is relative and has no extension (`./train/r_0`), and
//! `transform_matrix` is camera-to-world in the OpenGL convention (camera
//! looks down -Z, +Y up in the image). The world is Z up, like the Blender
//! scenes. Pixels take [`SAMPLES_PER_AXIS`]^2 stratified, seeded-jittered
//! samples, so alpha is fractional at silhouette edges; straight (not
//! premultiplied) alpha. Same options and seed give identical bytes.
//!
//! [`capture`] is the second built-in scene, unbounded ([`Scene::unbounded`]:
//! a ground and a sky dome around the objects), written as instant-ngp,
//! nerfstudio and COLMAP (text and binary) captures, optionally through
//! lens distortion.

pub mod capture;
pub mod tracer;

#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use tracer::{cross, normalize, scale, Ray, Scene, V3};

/// Camera distance from the origin, as in the Blender scenes.
pub const CAMERA_RADIUS: f64 = 4.0;
/// Horizontal field of view in radians, as in the Blender scenes.
pub const CAMERA_ANGLE_X: f64 = 0.6911112070083618;
/// Camera elevation range (radians above the horizon) for random views;
/// kept away from the pole so the look-at frame is well defined.
pub const ELEVATION_RANGE: (f64, f64) = (0.15, 1.3);
/// Elevation of the test orbit.
pub const TEST_ELEVATION: f64 = 0.5;
/// Anti-aliasing: this many stratified samples per pixel axis.
pub const SAMPLES_PER_AXIS: usize = 3;

/// What [`write_nerf_synthetic`] generates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SceneOptions {
    pub width: u32,
    pub height: u32,
    pub n_train: usize,
    pub n_val: usize,
    pub n_test: usize,
    pub seed: u64,
}

impl Default for SceneOptions {
    /// The demo size: 200x200, 60 train, 10 val, 20 test views, seed 0.
    fn default() -> Self {
        SceneOptions {
            width: 200,
            height: 200,
            n_train: 60,
            n_val: 10,
            n_test: 20,
            seed: 0,
        }
    }
}

/// Failures of [`write_nerf_synthetic`]; each names the path involved.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error("{}: {source}", path.display())]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("invalid scene options: {0}")]
    Options(String),
}

/// One frame of a `transforms_*.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Frame {
    pub file_path: String,
    pub transform_matrix: [[f64; 4]; 4],
}

/// A `transforms_*.json` file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Transforms {
    pub camera_angle_x: f64,
    pub frames: Vec<Frame>,
}

/// Camera-to-world matrix (OpenGL: the camera looks down its -Z) for a
/// camera at `eye` looking at the origin, with world +Z as up.
pub fn look_at_origin(eye: V3) -> [[f64; 4]; 4] {
    let z = normalize(eye); // camera +Z points away from the target
    let x = normalize(cross([0.0, 0.0, 1.0], z));
    let y = cross(z, x);
    [
        [x[0], y[0], z[0], eye[0]],
        [x[1], y[1], z[1], eye[1]],
        [x[2], y[2], z[2], eye[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// The camera position at `azimuth`, `elevation` (radians) on the sphere.
pub fn spherical(azimuth: f64, elevation: f64, radius: f64) -> V3 {
    let (se, ce) = elevation.sin_cos();
    let (sa, ca) = azimuth.sin_cos();
    [radius * ce * ca, radius * ce * sa, radius * se]
}

/// Camera poses for each split: train and val uniform at random on the
/// upper spherical band (area-uniform in [`ELEVATION_RANGE`]), test an even
/// orbit at [`TEST_ELEVATION`]. Deterministic in `seed`.
pub fn camera_poses(opts: &SceneOptions) -> [Vec<[[f64; 4]; 4]>; 3] {
    let random = |n: usize, stream: u64| {
        let mut rng = Pcg64::seed_from_u64(opts.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream);
        let (lo, hi) = (ELEVATION_RANGE.0.sin(), ELEVATION_RANGE.1.sin());
        (0..n)
            .map(|_| {
                let az = rng.random::<f64>() * std::f64::consts::TAU;
                let el = (lo + (hi - lo) * rng.random::<f64>()).asin();
                look_at_origin(spherical(az, el, CAMERA_RADIUS))
            })
            .collect::<Vec<_>>()
    };
    let test = (0..opts.n_test)
        .map(|i| {
            let az = std::f64::consts::TAU * i as f64 / opts.n_test as f64;
            look_at_origin(spherical(az, TEST_ELEVATION, CAMERA_RADIUS))
        })
        .collect();
    [random(opts.n_train, 1), random(opts.n_val, 2), test]
}

/// The world-space ray through image point (`px`, `py`) (pixels, origin at
/// the top-left corner) of a `width` x `height` pinhole camera.
pub fn camera_ray(c2w: &[[f64; 4]; 4], width: u32, height: u32, px: f64, py: f64) -> Ray {
    let focal = 0.5 * width as f64 / (0.5 * CAMERA_ANGLE_X).tan();
    let d = [
        (px - 0.5 * width as f64) / focal,
        -(py - 0.5 * height as f64) / focal,
        -1.0,
    ];
    let dir = [
        c2w[0][0] * d[0] + c2w[0][1] * d[1] + c2w[0][2] * d[2],
        c2w[1][0] * d[0] + c2w[1][1] * d[1] + c2w[1][2] * d[2],
        c2w[2][0] * d[0] + c2w[2][1] * d[1] + c2w[2][2] * d[2],
    ];
    Ray {
        origin: [c2w[0][3], c2w[1][3], c2w[2][3]],
        dir,
    }
}

/// Renders one RGBA 8-bit view (row-major, top row first) of `scene`.
/// `seed` drives the sub-pixel jitter.
pub fn render_view(
    scene: &Scene,
    c2w: &[[f64; 4]; 4],
    width: u32,
    height: u32,
    seed: u64,
) -> image::RgbaImage {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = SAMPLES_PER_AXIS;
    let mut img = image::RgbaImage::new(width, height);
    for py in 0..height {
        for px in 0..width {
            let mut sum = [0.0f64; 3];
            let mut hits = 0usize;
            for sy in 0..n {
                for sx in 0..n {
                    let jx = (sx as f64 + rng.random::<f64>()) / n as f64;
                    let jy = (sy as f64 + rng.random::<f64>()) / n as f64;
                    let ray = camera_ray(c2w, width, height, px as f64 + jx, py as f64 + jy);
                    if let Some(c) = scene.shade(&ray) {
                        sum = tracer::add(sum, c);
                        hits += 1;
                    }
                }
            }
            let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            let pixel = if hits == 0 {
                [0, 0, 0, 0]
            } else {
                let c = scale(sum, 1.0 / hits as f64);
                [q(c[0]), q(c[1]), q(c[2]), q(hits as f64 / (n * n) as f64)]
            };
            img.put_pixel(px, py, image::Rgba(pixel));
        }
    }
    img
}

/// Renders the built-in scene and writes it to `dir` in the NeRF-synthetic
/// layout (see the module docs). Creates `dir` if needed; overwrites files.
pub fn write_nerf_synthetic(dir: &Path, opts: SceneOptions) -> Result<(), SceneError> {
    if opts.width == 0 || opts.height == 0 {
        return Err(SceneError::Options(format!(
            "image size {}x{} is empty",
            opts.width, opts.height
        )));
    }
    let scene = Scene::builtin();
    let poses = camera_poses(&opts);
    for (split_idx, (split, poses)) in ["train", "val", "test"]
        .iter()
        .zip(poses.iter())
        .enumerate()
    {
        let sub = dir.join(split);
        std::fs::create_dir_all(&sub).map_err(|source| SceneError::Io {
            path: sub.clone(),
            source,
        })?;
        let mut frames = Vec::with_capacity(poses.len());
        for (i, c2w) in poses.iter().enumerate() {
            let view_seed = opts.seed
                ^ ((split_idx as u64) << 56)
                ^ (i as u64).wrapping_mul(0x2545_F491_4F6C_DD1D);
            let img = render_view(&scene, c2w, opts.width, opts.height, view_seed);
            let path = sub.join(format!("r_{i}.png"));
            img.save_with_format(&path, image::ImageFormat::Png)
                .map_err(|source| SceneError::Image {
                    path: path.clone(),
                    source,
                })?;
            frames.push(Frame {
                file_path: format!("./{split}/r_{i}"),
                transform_matrix: *c2w,
            });
        }
        let transforms = Transforms {
            camera_angle_x: CAMERA_ANGLE_X,
            frames,
        };
        let path = dir.join(format!("transforms_{split}.json"));
        let text =
            serde_json::to_string_pretty(&transforms).map_err(|source| SceneError::Json {
                path: path.clone(),
                source,
            })?;
        std::fs::write(&path, text).map_err(|source| SceneError::Io {
            path: path.clone(),
            source,
        })?;
    }
    Ok(())
}
