//! Datasets (docs/design.md, "Dataset formats"): NeRF-synthetic / Blender and instant-ngp
//! `transforms.json`, decoded to linear-as-stored `f32` RGBA in `[0, 1]`.
//!
//! * [`load_blender`] reads `transforms_{train,val,test}.json` of a directory.
//! * [`load_ngp`] reads one instant-ngp or nerfstudio `transforms.json`
//!   and splits it with [`NgpSplit`]; a nerfstudio file
//!   ([`nerfstudio`]) is normalised like a COLMAP model.
//! * [`load_colmap`] reads a COLMAP sparse model ([`colmap`]), normalised
//!   as instant-ngp's colmap2nerf does ([`normalise`]).
//! * [`Background`] composites the kept alpha onto a fixed color for
//!   evaluation (`Random` is per ray in training; the loader keeps alpha).
//!
//! Poses are camera-to-world, OpenGL convention (camera looks down -Z, +Y
//! up), as given in NeRF-synthetic and instant-ngp files; COLMAP models and
//! nerfstudio files are normalised first. The instant-ngp
//! `scale`/`offset`/`aabb_scale` are kept on the [`Dataset`] and *not*
//! applied to the poses.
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
//! A mask ([`mask`]) is downscaled with its image: a block is kept only if
//! all its pixels are.

mod blender;
pub mod colmap;
mod json;
pub mod mask;
pub mod nerfstudio;
mod ngp;
pub mod normalise;
mod ply;
pub mod validate;
#[cfg(test)]
mod tests;

pub use blender::load_blender;
pub use mask::Mask;
pub use colmap::load_colmap;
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
    /// Read `file_path`s that leave the dataset folder (absolute, `..`, or a
    /// symbolic link out of it); refused by default.
    pub allow_outside_paths: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { downscale: 1, allow_outside_paths: false }
    }
}

/// How a camera's lens bends its rays away from the pinhole's: the lens
/// models of OpenCV that COLMAP, nerfstudio and instant-ngp write, and the
/// ray kernel undistorts (`kernels/ray_march.wgsl`). With (x, y) the
/// normalised pinhole point of a ray (OpenCV axes: x right, y down, z
/// forward; x = X/Z, y = Y/Z) and r its radius:
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// OpenCV's radial-tangential model (Brown-Conrady; COLMAP's OPENCV,
    /// RADIAL and SIMPLE_RADIAL, instant-ngp's `k1 k2 p1 p2`): seen at
    /// x_d = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2), and y_d
    /// alike. All zero (the default): a plain pinhole (Blender).
    RadialTangential { k1: f32, k2: f32, p1: f32, p2: f32 },
    /// OpenCV's fisheye model (Kannala & Brandt 2006, equidistant with a
    /// polynomial; COLMAP's OPENCV_FISHEYE, RADIAL_FISHEYE and
    /// SIMPLE_RADIAL_FISHEYE, nerfstudio's OPENCV_FISHEYE): theta =
    /// atan(r) the angle off the optical axis, seen at radius
    /// theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    /// along the same direction. Unlike a pinhole it images rays at 90
    /// degrees and beyond.
    Fisheye { k1: f32, k2: f32, k3: f32, k4: f32 },
}

impl Default for Distortion {
    fn default() -> Self {
        Distortion::NONE
    }
}

impl Distortion {
    /// A plain pinhole.
    pub const NONE: Distortion = Distortion::RadialTangential { k1: 0.0, k2: 0.0, p1: 0.0, p2: 0.0 };

    /// Radial terms only (COLMAP's SIMPLE_RADIAL and RADIAL).
    pub fn radial(k1: f32, k2: f32) -> Distortion {
        Distortion::RadialTangential { k1, k2, p1: 0.0, p2: 0.0 }
    }

    /// The four coefficients in the model's own order: `k1 k2 p1 p2`, or
    /// `k1 k2 k3 k4` for the fisheye.
    pub fn coefficients(&self) -> [f32; 4] {
        match *self {
            Distortion::RadialTangential { k1, k2, p1, p2 } => [k1, k2, p1, p2],
            Distortion::Fisheye { k1, k2, k3, k4 } => [k1, k2, k3, k4],
        }
    }

    /// The coefficients' names, in [`Distortion::coefficients`]' order.
    pub fn names(&self) -> [&'static str; 4] {
        match self {
            Distortion::RadialTangential { .. } => ["k1", "k2", "p1", "p2"],
            Distortion::Fisheye { .. } => ["k1", "k2", "k3", "k4"],
        }
    }

    pub fn is_fisheye(&self) -> bool {
        matches!(self, Distortion::Fisheye { .. })
    }

    /// `k1 0.1 k2 -0.02 ...`, for messages.
    pub fn describe(&self) -> String {
        let terms: Vec<String> = self.names().iter().zip(self.coefficients()).map(|(n, v)| format!("{n} {v}")).collect();
        let model = if self.is_fisheye() { "fisheye " } else { "" };
        format!("{model}{}", terms.join(" "))
    }
}

/// A camera: camera-to-world rows 0..3 of the 4x4 matrix (OpenGL
/// convention), intrinsics in pixels of the (downscaled) image, and its
/// lens's [`Distortion`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub c2w: [[f32; 4]; 3],
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub distortion: Distortion,
}

impl Camera {
    /// The direction, in the camera's own OpenGL axes (looking down -z, +y
    /// up), of the ray through the image point `(px, py)` (pixels, y down):
    /// the ray kernel's camera model in f64 (its undistortion iterations,
    /// `yamata_reference::ray_march`). Not unit length.
    pub fn ray_direction(&self, px: f64, py: f64) -> [f64; 3] {
        use yamata_reference::ray_march::lens_direction;
        let seen = [(px - f64::from(self.cx)) / f64::from(self.fx), (py - f64::from(self.cy)) / f64::from(self.fy)];
        let k = self.distortion.coefficients().map(f64::from);
        // Every `Distortion` has a kernel lens id.
        lens_direction(seen, k, crate::march::rays::lens_id(&self.distortion)).unwrap_or([0.0, 0.0, -1.0])
    }
}

/// Straight (non-premultiplied) RGBA, row-major, top row first, 4
/// channels per pixel, at the file's depth: 8 bits, or 16 for 16-bit (and
/// float) files and for downscaled images (a box filter's means need more
/// than 8 bits). A quarter (or half) of the f32 an image used to take on
/// the host.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    Rgba8(Vec<u8>),
    Rgba16(Vec<u16>),
}

/// One image and the file it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Pixels,
    /// Bits per channel of the file (8 or 16; 32 for a float file).
    pub file_bits: u32,
    /// The file it was decoded from.
    pub path: PathBuf,
    /// Which pixels to train on and score (nerfstudio's `mask_path`); `None`:
    /// all of them.
    pub mask: Option<Mask>,
}

impl Image {
    /// Whether pixel `i` may be trained on and scored (no mask: every pixel).
    pub fn kept(&self, i: usize) -> bool {
        self.mask.as_ref().is_none_or(|m| m.keep.get(i).copied().unwrap_or(false))
    }

    pub fn pixel_count(&self) -> usize {
        match &self.pixels {
            Pixels::Rgba8(v) => v.len() / 4,
            Pixels::Rgba16(v) => v.len() / 4,
        }
    }

    /// Pixel `i` (row-major) as straight RGBA in `[0, 1]`.
    pub fn rgba(&self, i: usize) -> [f32; 4] {
        match &self.pixels {
            Pixels::Rgba8(v) => [0, 1, 2, 3].map(|c| f32::from(v[4 * i + c]) / 255.0),
            Pixels::Rgba16(v) => [0, 1, 2, 3].map(|c| f32::from(v[4 * i + c]) / 65535.0),
        }
    }

    /// Pixel `i` as the device stores it: RGBA8 packed into a word, red in
    /// the low byte (16-bit channels rounded to 8 bits).
    pub fn rgba8_word(&self, i: usize) -> u32 {
        let c: [u32; 4] = match &self.pixels {
            Pixels::Rgba8(v) => [0, 1, 2, 3].map(|c| u32::from(v[4 * i + c])),
            Pixels::Rgba16(v) => [0, 1, 2, 3].map(|c| (u32::from(v[4 * i + c]) * 255 + 32767) / 65535),
        };
        c[0] | c[1] << 8 | c[2] << 16 | c[3] << 24
    }

    /// The raw channel bytes (little-endian for 16 bits), for fingerprints.
    fn channel_bytes(&self) -> std::borrow::Cow<'_, [u8]> {
        match &self.pixels {
            Pixels::Rgba8(v) => std::borrow::Cow::Borrowed(v),
            Pixels::Rgba16(v) => std::borrow::Cow::Owned(v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        }
    }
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

impl Dataset {
    /// The same data with only its first `n` views (all of them when it has
    /// no more): the size, box and normalisation unchanged.
    pub fn first_views(&self, n: usize) -> Dataset {
        let n = n.min(self.images.len());
        Dataset {
            images: self.images[..n].to_vec(),
            cameras: self.cameras[..n.min(self.cameras.len())].to_vec(),
            ..*self
        }
    }

    /// What identifies the data a run trained on: FNV-1a 64 over the image
    /// size, every camera (pose, intrinsics, distortion), the box
    /// parameters and every pixel. Stored in the checkpoint; a resume on
    /// data with another fingerprint is refused.
    pub fn fingerprint(&self) -> String {
        use crate::checkpoint::{fnv1a64_continue, FNV_OFFSET_BASIS};
        let mut h = fnv1a64_continue(FNV_OFFSET_BASIS, &self.width.to_le_bytes());
        h = fnv1a64_continue(h, &self.height.to_le_bytes());
        let floats = |h: u64, v: &[f32]| v.iter().fold(h, |h, x| fnv1a64_continue(h, &x.to_le_bytes()));
        h = floats(h, &[self.aabb_scale, self.scale]);
        h = floats(h, &self.offset);
        for c in &self.cameras {
            h = floats(h, c.c2w.as_flattened());
            h = floats(h, &[c.fx, c.fy, c.cx, c.cy]);
            h = floats(h, &c.distortion.coefficients());
            // A mark for the fisheye, so that it and the radial-tangential
            // model with the same coefficients differ (none for the latter:
            // a dataset keeps the fingerprint it had before fisheye lenses).
            if c.distortion.is_fisheye() {
                h = fnv1a64_continue(h, b"fisheye");
            }
        }
        for img in &self.images {
            h = fnv1a64_continue(h, &img.channel_bytes());
        }
        // Masks only where given, so an unmasked dataset keeps the
        // fingerprint it had before masks existed.
        for (i, m) in self.images.iter().enumerate().filter_map(|(i, img)| img.mask.as_ref().map(|m| (i, m))) {
            h = fnv1a64_continue(h, &(i as u64).to_le_bytes());
            h = fnv1a64_continue(h, &m.keep.iter().map(|&k| u8::from(k)).collect::<Vec<u8>>());
        }
        format!("fnv1a64:{h:016x}")
    }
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
    /// Any fixed color, written `#rrggbb`.
    Color([u8; 3]),
}

impl Background {
    pub fn name(self) -> std::borrow::Cow<'static, str> {
        match self {
            Background::White => "white".into(),
            Background::Black => "black".into(),
            Background::Random => "random".into(),
            Background::Color([r, g, b]) => format!("#{r:02x}{g:02x}{b:02x}").into(),
        }
    }

    /// The fixed color, `None` for `Random`.
    pub fn color(self) -> Option<[f32; 3]> {
        match self {
            Background::White => Some([1.0; 3]),
            Background::Black => Some([0.0; 3]),
            Background::Random => None,
            Background::Color(c) => Some(c.map(|v| f32::from(v) / 255.0)),
        }
    }

    /// The training background a capture needs when none is asked for:
    /// `Random` when some training pixel is transparent (the NeRF-synthetic
    /// case: a random colour behind the object teaches the field that
    /// empty space is empty), else the images' backdrop as a fixed colour,
    /// the per-channel median of every image's border pixels. A random
    /// background behind opaque images only teaches the field to fill the
    /// box: measured on a white-backdrop capture, 18.1 dB with random
    /// against 32.7 dB with white, 120 s each (issue 12).
    pub fn default_for(ds: &Dataset) -> Background {
        let transparent = ds.images.iter().any(|im| (0..im.pixel_count()).any(|i| im.rgba(i)[3] < 1.0));
        if transparent {
            return Background::Random;
        }
        let mut channels: [Vec<u8>; 3] = Default::default();
        for im in &ds.images {
            let (w, h) = (im.width as usize, im.height as usize);
            let border = (0..w).flat_map(|x| [x, (h - 1) * w + x]).chain((0..h).flat_map(|y| [y * w, y * w + w - 1]));
            for i in border {
                let p = im.rgba(i);
                for c in 0..3 {
                    channels[c].push((p[c] * 255.0).round() as u8);
                }
            }
        }
        let median = |v: &mut Vec<u8>| {
            v.sort_unstable();
            v.get(v.len() / 2).copied().unwrap_or(255)
        };
        let [r, g, b] = &mut channels;
        Background::Color([median(r), median(g), median(b)])
    }

    /// Composites straight RGBA onto this background: `rgb * a + bg * (1 - a)`.
    /// Returns packed RGB, 3 floats per pixel. `seed` is used only by `Random`.
    pub fn composite(self, image: &Image, seed: u64) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
        let mut out = Vec::with_capacity(image.pixel_count() * 3);
        for px in (0..image.pixel_count()).map(|i| image.rgba(i)) {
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
            hex if hex.len() == 7 && hex.starts_with('#') && hex[1..].bytes().all(|b| b.is_ascii_hexdigit()) => {
                let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).unwrap_or(0);
                Ok(Background::Color([byte(1), byte(3), byte(5)]))
            }
            _ => Err(format!("unknown background `{s}` (white, black, random or #rrggbb)")),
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
    // Kept at the file's depth: 8 bits stay 8, deeper files keep 16.
    let file_bits = u32::from(img.color().bits_per_pixel()) / u32::from(img.color().channel_count());
    let (width, height) = (img.width(), img.height());
    let pixels = if file_bits <= 8 { Pixels::Rgba8(img.to_rgba8().into_raw()) } else { Pixels::Rgba16(img.to_rgba16().into_raw()) };
    Ok(Image { width, height, pixels, file_bits, path: path.to_path_buf(), mask: None })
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
    let mut out = vec![0u16; (nw * nh * 4) as usize];
    let inv = 1.0 / (n * n) as f32;
    for y in 0..nh {
        for x in 0..nw {
            let mut acc = [0f32; 4];
            for dy in 0..n {
                for dx in 0..n {
                    let px = img.rgba(((y * n + dy) * w + x * n + dx) as usize);
                    let a = px[3];
                    for c in 0..3 {
                        acc[c] += px[c] * a;
                    }
                    acc[3] += a;
                }
            }
            let o = ((y * nw + x) * 4) as usize;
            let q = |v: f32| (v.clamp(0.0, 1.0) * 65535.0).round() as u16;
            for c in 0..3 {
                // Un-premultiply; fully transparent blocks keep color 0.
                out[o + c] = if acc[3] > 0.0 { q(acc[c] / acc[3]) } else { 0 };
            }
            out[o + 3] = q(acc[3] * inv);
        }
    }
    let mask = img.mask.as_ref().map(|m| m.downscale(n));
    Ok(Image { width: nw, height: nh, pixels: Pixels::Rgba16(out), file_bits: img.file_bits, path: img.path, mask })
}

/// Every image downscaled by `n` ([`downscale_image`]) and each camera's
/// intrinsics with it; `fields` names each image's field for errors.
pub(crate) fn downscale_views(file: &Path, images: Vec<Image>, fields: &[String], cameras: &mut [Camera], n: u32) -> Result<Vec<Image>> {
    if n <= 1 {
        return Ok(images);
    }
    let nf = n as f32;
    for c in cameras.iter_mut() {
        (c.fx, c.fy, c.cx, c.cy) = (c.fx / nf, c.fy / nf, c.cx / nf, c.cy / nf);
    }
    images.into_iter().zip(fields).map(|(img, field)| downscale_image(file, field, img, n)).collect()
}

/// One warning per load when some file had more than 8 bits per channel:
/// the device holds RGBA8, so the training targets are rounded to 8 bits.
pub(crate) fn warn_if_deep(file: &Path, images: &[Image]) {
    if let Some(deep) = images.iter().find(|i| i.file_bits > 8) {
        tracing::warn!(
            "{}: {} has {} bits per channel (and maybe others): the device holds 8 bits per channel, so training and evaluation use the values rounded to 8 bits",
            file.display(),
            deep.path.display(),
            deep.file_bits
        );
    }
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
