//! Datasets (docs/design.md, "Dataset formats"): NeRF-synthetic / Blender and instant-ngp
//! `transforms.json`, decoded to linear-as-stored `f32` RGBA in `[0, 1]`.
//!
//! * [`load_blender`] reads `transforms_{train,val,test}.json` of a directory.
//! * [`load_ngp`] reads one instant-ngp `transforms.json` and splits it with
//!   [`NgpSplit`].
//! * [`Background`] composites the kept alpha onto a fixed color for
//!   evaluation (`Random` is per ray in training; the loader keeps alpha).
//!
//! Poses are stored as given in the file: camera-to-world, OpenGL convention
//! (camera looks down -Z, +Y up). The instant-ngp `scale`/`offset`/`aabb_scale`
//! are kept on the [`Dataset`] and *not* applied to the poses.
//!
//! Validation: the files are read through serde (the `json` module); every malformed
//! input is a one-line [`DatasetError`] naming the file and the field. Pose checks: the last row must be `[0,0,0,1]` within
//! [`POSE_TOLERANCE`]; the 3x3 rotation must have `|det| >= 1e-6`
//! (invertible) and `R^T R` must equal the identity within
//! [`POSE_TOLERANCE`] per entry (orthonormal; reflections are accepted).
//!
//! `downscale: N` is an N x N box filter over premultiplied RGBA (so transparent
//! pixels do not bleed color), stored back as straight alpha; the image is
//! cropped to `floor(w / N) x floor(h / N)` and the intrinsics are divided by N.

mod blender;
mod json;
mod ngp;
#[cfg(test)]
mod tests;

pub use blender::load_blender;
pub use ngp::{load_ngp, NgpSplit};

use std::path::{Path, PathBuf};

/// Per-entry tolerance of the pose checks (last row and `R^T R = I`).
pub const POSE_TOLERANCE: f32 = 1e-3;

/// A malformed or unreadable dataset. Always one line; names the file and,
/// where there is one, the field.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{}: cannot read file: {msg}", file.display())]
    Io { file: PathBuf, msg: String },
    #[error("{}: bad JSON: {msg}", file.display())]
    Json { file: PathBuf, msg: String },
    #[error("{}: field `{field}`: {msg}", file.display())]
    Field {
        file: PathBuf,
        field: String,
        msg: String,
    },
    #[error("{}: field `{field}`: image {}: {msg}", file.display(), image.display())]
    Image {
        file: PathBuf,
        field: String,
        image: PathBuf,
        msg: String,
    },
}

pub type Result<T> = std::result::Result<T, DatasetError>;

fn one_line(s: impl std::fmt::Display) -> String {
    s.to_string().replace(['\n', '\r'], " ")
}

/// Which split of a dataset to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// Loader options.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadOptions {
    /// Integer box-filter downscale factor; 0 and 1 mean full resolution.
    pub downscale: u32,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { downscale: 1 }
    }
}

/// Lens distortion (instant-ngp / OpenCV radial-tangential); zero for Blender.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f32,
    pub k2: f32,
    pub p1: f32,
    pub p2: f32,
}

/// A pinhole camera: camera-to-world rows 0..3 of the 4x4 matrix (OpenGL
/// convention) and intrinsics in pixels of the (downscaled) image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub c2w: [[f32; 4]; 3],
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub distortion: Distortion,
}

/// One image, straight (non-premultiplied) RGBA `f32` in `[0, 1]`, row-major,
/// top row first, 4 floats per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<f32>,
    /// The file it was decoded from.
    pub path: PathBuf,
}

/// One split: images and cameras in the same order, all images `width x height`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub width: u32,
    pub height: u32,
    pub images: Vec<Image>,
    pub cameras: Vec<Camera>,
    /// instant-ngp `aabb_scale` (1 for Blender).
    pub aabb_scale: f32,
    /// instant-ngp `scale` (0.33 default, also for Blender). Not applied to
    /// poses: it places the scene box (`march::SceneBox::of_dataset`).
    pub scale: f32,
    /// instant-ngp `offset` ([0.5; 3] default, also for Blender). Not applied.
    pub offset: [f32; 3],
}

/// Background for compositing alpha images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Background {
    #[default]
    White,
    Black,
    /// A new color per ray (training). [`Background::composite`] draws one
    /// uniform color per pixel from a seed.
    Random,
}

impl Background {
    pub fn name(self) -> &'static str {
        match self {
            Background::White => "white",
            Background::Black => "black",
            Background::Random => "random",
        }
    }

    /// The fixed color, `None` for `Random`.
    pub fn color(self) -> Option<[f32; 3]> {
        match self {
            Background::White => Some([1.0; 3]),
            Background::Black => Some([0.0; 3]),
            Background::Random => None,
        }
    }

    /// Composites straight RGBA onto this background: `rgb * a + bg * (1 - a)`.
    /// Returns packed RGB, 3 floats per pixel. `seed` is used only by `Random`.
    pub fn composite(self, image: &Image, seed: u64) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
        let mut out = Vec::with_capacity(image.rgba.len() / 4 * 3);
        for px in image.rgba.chunks_exact(4) {
            let bg = match self.color() {
                Some(c) => c,
                None => [
                    rng.random::<f32>(),
                    rng.random::<f32>(),
                    rng.random::<f32>(),
                ],
            };
            let a = px[3];
            for c in 0..3 {
                out.push(px[c] * a + bg[c] * (1.0 - a));
            }
        }
        out
    }
}

impl std::str::FromStr for Background {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "white" => Ok(Background::White),
            "black" => Ok(Background::Black),
            "random" => Ok(Background::Random),
            _ => Err(format!("unknown background `{s}` (white|black|random)")),
        }
    }
}

// ---- shared helpers -------------------------------------------------------

pub(crate) fn field_err(file: &Path, field: &str, msg: impl std::fmt::Display) -> DatasetError {
    DatasetError::Field {
        file: file.to_path_buf(),
        field: field.to_string(),
        msg: one_line(msg),
    }
}

/// The `frames` both formats have, checked non-empty.
pub(crate) fn non_empty<'f>(file: &Path, frames: &'f [json::Frame]) -> Result<&'f [json::Frame]> {
    if frames.is_empty() {
        return Err(field_err(file, "frames", "zero frames"));
    }
    Ok(frames)
}

/// Frame `i`'s `file_path`, for errors about its image.
pub(crate) fn file_path_field(i: usize) -> String {
    format!("frames[{i}].file_path")
}

/// Decodes an image (8/16-bit, gray/RGB/RGBA; alpha 1 if absent).
pub(crate) fn load_image(file: &Path, field: &str, path: &Path) -> Result<Image> {
    let err = |msg: String| DatasetError::Image {
        file: file.to_path_buf(),
        field: field.to_string(),
        image: path.to_path_buf(),
        msg,
    };
    let reader =
        image::ImageReader::open(path).map_err(|e| err(format!("cannot read: {}", one_line(e))))?;
    let reader = reader
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read: {}", one_line(e))))?;
    let img = reader
        .decode()
        .map_err(|e| err(format!("cannot decode: {}", one_line(e))))?;
    let buf = img.to_rgba32f();
    let (width, height) = buf.dimensions();
    Ok(Image {
        width,
        height,
        rgba: buf.into_raw(),
        path: path.to_path_buf(),
    })
}

/// N x N box filter over premultiplied RGBA, stored back as straight alpha;
/// crops to `floor(w / n) x floor(h / n)`.
pub(crate) fn downscale_image(file: &Path, field: &str, img: Image, n: u32) -> Result<Image> {
    let n = n.max(1);
    if n == 1 {
        return Ok(img);
    }
    let (w, h) = (img.width, img.height);
    let (nw, nh) = (w / n, h / n);
    if nw == 0 || nh == 0 {
        return Err(DatasetError::Image {
            file: file.to_path_buf(),
            field: field.to_string(),
            image: img.path,
            msg: format!("{w}x{h} is smaller than downscale {n}"),
        });
    }
    let rgba = &img.rgba;
    let mut out = vec![0f32; (nw * nh * 4) as usize];
    let inv = 1.0 / (n * n) as f32;
    for y in 0..nh {
        for x in 0..nw {
            let mut acc = [0f32; 4];
            for dy in 0..n {
                for dx in 0..n {
                    let i = (((y * n + dy) * w + x * n + dx) * 4) as usize;
                    let a = rgba[i + 3];
                    for c in 0..3 {
                        acc[c] += rgba[i + c] * a;
                    }
                    acc[3] += a;
                }
            }
            let o = ((y * nw + x) * 4) as usize;
            for c in 0..3 {
                // Un-premultiply; fully transparent blocks keep color 0.
                out[o + c] = if acc[3] > 0.0 {
                    (acc[c] / acc[3]).clamp(0.0, 1.0)
                } else {
                    0.0
                };
            }
            out[o + 3] = acc[3] * inv;
        }
    }
    Ok(Image {
        width: nw,
        height: nh,
        rgba: out,
        path: img.path,
    })
}

/// Checks all images share one size; the error names the first mismatch.
pub(crate) fn check_sizes(file: &Path, images: &[Image], fields: &[String]) -> Result<(u32, u32)> {
    let first = images
        .first()
        .ok_or_else(|| field_err(file, "frames", "zero frames"))?;
    for (img, field) in images.iter().zip(fields) {
        if img.width != first.width || img.height != first.height {
            return Err(DatasetError::Image {
                file: file.to_path_buf(),
                field: field.clone(),
                image: img.path.clone(),
                msg: format!(
                    "size {}x{} differs from {}x{} of {}",
                    img.width,
                    img.height,
                    first.width,
                    first.height,
                    first.path.display()
                ),
            });
        }
    }
    Ok((first.width, first.height))
}
