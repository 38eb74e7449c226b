//! COLMAP sparse models (Schönberger & Frahm 2016; the formats of
//! `colmap/src/colmap/scene/reconstruction_io.cc`): `cameras`, `images` and
//! `points3D`, each as `.bin` or `.txt`, under `sparse/0`, `sparse` or the
//! dataset folder itself, with the images in `images/` (or beside the model).
//!
//! * Cameras: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL and OPENCV map
//!   onto the trainer's pinhole + radial-tangential model, FULL_OPENCV with
//!   k3..k6 zero too; OPENCV_FISHEYE, RADIAL_FISHEYE and
//!   SIMPLE_RADIAL_FISHEYE onto OpenCV's fisheye model (the ray kernel
//!   undistorts both, [`super::Distortion`]). The thin-prism and FOV
//!   models are refused by name.
//! * Poses: COLMAP stores world-to-camera, `x_cam = R(q) x_world + t`,
//!   with OpenCV axes (x right, y down, z forward). The camera-to-world
//!   pose is `[R^T | -R^T t]`, and its y and z axes are flipped into the
//!   trainer's OpenGL convention (y up, looking down -z).
//! * Normalisation as instant-ngp's `colmap2nerf.py` does it
//!   ([`super::normalise`], shared with nerfstudio's files): the world is
//!   rotated so the mean camera up vector is +z, moved so the point the
//!   optical axes pass closest to (least squares) is the origin, and
//!   scaled so the mean camera distance is 4. `aabb_scale` is the smallest
//!   power of two in [1, 128] whose box holds 90% of the sparse points
//!   (16 without points), at instant-ngp's `scale` 0.33 and `offset` 0.5.
//! * Split: images sorted by name; every 8th from the first is held out
//!   for val/test (the mip-NeRF 360 convention nerfstudio uses), unless the
//!   folder has split files as nerfstudio's COLMAP parser reads them
//!   ([`SplitRule`]): `train_list.txt`, and `test_list.txt` or
//!   `val_list.txt`, one image name per line.
//!
//! Every malformed input is a one-line [`DatasetError`] naming the file and
//! the line or record.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use super::{check_sizes, field_err, load_image, validate, warn_if_deep, Camera, Dataset, DatasetError, Distortion, LoadOptions, Result, Split};

pub use super::normalise::Normalisation;
use super::normalise::{aabb_scale_for, NGP_OFFSET, NGP_SCALE};

/// Every 8th image (sorted by name, from the first) is held out.
pub const HOLDOUT_EVERY: usize = 8;

/// One COLMAP camera: the model's name and parameters in COLMAP's order.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub model: String,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

/// One registered image.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// World-to-camera rotation, (w, x, y, z).
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
}

/// A sparse model: cameras by id, images, and the 3D points' positions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    pub cameras: BTreeMap<u32, ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<[f64; 3]>,
}

/// COLMAP's camera models: id, name, parameter count.
const MODELS: [(i32, &str, usize); 11] = [
    (0, "SIMPLE_PINHOLE", 3),
    (1, "PINHOLE", 4),
    (2, "SIMPLE_RADIAL", 4),
    (3, "RADIAL", 5),
    (4, "OPENCV", 8),
    (5, "OPENCV_FISHEYE", 8),
    (6, "FULL_OPENCV", 12),
    (7, "FOV", 5),
    (8, "SIMPLE_RADIAL_FISHEYE", 4),
    (9, "RADIAL_FISHEYE", 5),
    (10, "THIN_PRISM_FISHEYE", 12),
];

fn model_by_name(name: &str) -> Option<(i32, &'static str, usize)> {
    MODELS.iter().copied().find(|m| m.1 == name)
}

/// The folder holding the model: `root/sparse/0`, `root/sparse` or `root`,
/// whichever has `cameras.bin` or `cameras.txt`.
pub fn find_model(root: &Path) -> Option<PathBuf> {
    [root.join("sparse").join("0"), root.join("sparse"), root.to_path_buf()]
        .into_iter()
        .find(|d| d.join("cameras.bin").is_file() || d.join("cameras.txt").is_file())
}

/// Read the model in `dir`: the binary files where present, else the text.
pub fn read_model(dir: &Path) -> Result<ColmapModel> {
    let pick = |stem: &str| -> Result<(PathBuf, bool)> {
        let bin = dir.join(format!("{stem}.bin"));
        let txt = dir.join(format!("{stem}.txt"));
        if bin.is_file() {
            Ok((bin, true))
        } else if txt.is_file() {
            Ok((txt, false))
        } else {
            Err(DatasetError::Io { file: txt, msg: format!("no {stem}.bin or {stem}.txt in the COLMAP model") })
        }
    };
    let (cameras_file, bin) = pick("cameras")?;
    let cameras = if bin { binary::cameras(&cameras_file)? } else { text::cameras(&cameras_file)? };
    let (images_file, bin) = pick("images")?;
    let images = if bin { binary::images(&images_file)? } else { text::images(&images_file)? };
    // The points only place the box: a model without them is still usable.
    let points = match pick("points3D") {
        Ok((f, true)) => binary::points(&f)?,
        Ok((f, false)) => text::points(&f)?,
        Err(_) => Vec::new(),
    };
    for im in &images {
        if !cameras.contains_key(&im.camera_id) {
            return Err(field_err(&images_file, &format!("image {} ({})", im.id, im.name), format!("camera {} is not in {}", im.camera_id, cameras_file.display())));
        }
    }
    if images.is_empty() {
        return Err(field_err(&images_file, "images", "no registered images"));
    }
    Ok(ColmapModel { cameras, images, points })
}

/// The trainer's intrinsics and distortion for a COLMAP camera.
fn intrinsics(file: &Path, id: u32, cam: &ColmapCamera) -> Result<([f32; 4], Distortion)> {
    let p = |i: usize| cam.params[i] as f32;
    let field = format!("camera {id} ({})", cam.model);
    let k = match cam.model.as_str() {
        "SIMPLE_PINHOLE" => ([p(0), p(0), p(1), p(2)], Distortion::default()),
        "PINHOLE" => ([p(0), p(1), p(2), p(3)], Distortion::default()),
        "SIMPLE_RADIAL" => ([p(0), p(0), p(1), p(2)], Distortion::radial(p(3), 0.0)),
        "RADIAL" => ([p(0), p(0), p(1), p(2)], Distortion::radial(p(3), p(4))),
        "OPENCV" => ([p(0), p(1), p(2), p(3)], Distortion::RadialTangential { k1: p(4), k2: p(5), p1: p(6), p2: p(7) }),
        "FULL_OPENCV" if cam.params[8..].iter().all(|&x| x == 0.0) => {
            ([p(0), p(1), p(2), p(3)], Distortion::RadialTangential { k1: p(4), k2: p(5), p1: p(6), p2: p(7) })
        }
        "FULL_OPENCV" => return Err(field_err(file, &field, "k3..k6 are not zero: the ray kernel models k1 k2 p1 p2 only")),
        // COLMAP's fisheye models (`sensor/models.h`) are all OpenCV's
        // fisheye polynomial with fewer terms.
        "SIMPLE_RADIAL_FISHEYE" => ([p(0), p(0), p(1), p(2)], Distortion::Fisheye { k1: p(3), k2: 0.0, k3: 0.0, k4: 0.0 }),
        "RADIAL_FISHEYE" => ([p(0), p(0), p(1), p(2)], Distortion::Fisheye { k1: p(3), k2: p(4), k3: 0.0, k4: 0.0 }),
        "OPENCV_FISHEYE" => ([p(0), p(1), p(2), p(3)], Distortion::Fisheye { k1: p(4), k2: p(5), k3: p(6), k4: p(7) }),
        other => {
            return Err(field_err(
                file,
                &field,
                format!("camera model {other} is not supported yet (the ray kernel has OpenCV's radial-tangential and fisheye models); undistort the images with `colmap image_undistorter` first"),
            ))
        }
    };
    Ok(k)
}

/// Unit quaternion (w, x, y, z) to a rotation matrix (row-major).
fn rotation(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// Camera-to-world in the trainer's OpenGL convention, 3 rows of 4.
pub fn camera_to_world(qvec: [f64; 4], tvec: [f64; 3]) -> [[f64; 4]; 3] {
    let r = rotation(qvec);
    // R^T and the centre -R^T t; then the camera's y and z axes flipped.
    let mut m = [[0.0; 4]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let flip = if j == 0 { 1.0 } else { -1.0 };
            m[i][j] = r[j][i] * flip;
        }
        m[i][3] = -(0..3).map(|k| r[k][i] * tvec[k]).sum::<f64>();
    }
    m
}


/// The normalisation [`load_colmap`] applies to the capture in `root`,
/// from its model alone (no image is read): what exports undo to give
/// their points in COLMAP's own world coordinates.
pub fn normalisation(root: &Path) -> Result<Normalisation> {
    let dir = find_model(root).ok_or_else(|| DatasetError::Io {
        file: root.join("sparse/0/cameras.bin"),
        msg: "no COLMAP model (cameras.bin or cameras.txt under sparse/0, sparse or the folder)".into(),
    })?;
    let model = read_model(&dir)?;
    Ok(Normalisation::of_poses(&sorted_poses(&model)))
}

/// Camera-to-world poses of the model's images, sorted by name (the order
/// every split is taken in).
fn sorted_poses(model: &ColmapModel) -> Vec<[[f64; 4]; 3]> {
    let mut images: Vec<&ColmapImage> = model.images.iter().collect();
    images.sort_by(|a, b| a.name.cmp(&b.name));
    images.iter().map(|im| camera_to_world(im.qvec, im.tvec)).collect()
}

/// How a COLMAP capture is split into training and held-out images.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SplitRule {
    /// Every [`HOLDOUT_EVERY`]th image by name, from the first, is held out.
    EveryEighth,
    /// The names listed in `train_list.txt` train; those in `held_out`
    /// (`test_list.txt`, else `val_list.txt`) are the val and test split,
    /// or, with neither file, every image not listed for training.
    Lists { train: PathBuf, held_out: Option<PathBuf> },
}

impl SplitRule {
    /// The rule for the capture in `root`: its split files if it has them.
    pub fn of(root: &Path) -> SplitRule {
        let train = root.join("train_list.txt");
        if !train.is_file() {
            return SplitRule::EveryEighth;
        }
        let held_out = ["test_list.txt", "val_list.txt"].iter().map(|f| root.join(f)).find(|f| f.is_file());
        SplitRule::Lists { train, held_out }
    }

    /// One line for the user.
    pub fn describe(&self) -> String {
        let name = |p: &Path| p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
        match self {
            SplitRule::EveryEighth => "every 8th image by name is the test split".into(),
            SplitRule::Lists { train, held_out: Some(h) } => format!("the split files: {} trains, {} is the test split", name(train), name(h)),
            SplitRule::Lists { train, held_out: None } => format!("the split file {}: the images it lists train, the rest are the test split", name(train)),
        }
    }

    /// Whether each of `names` (sorted) is held out, or a one-line error
    /// naming the list file and line.
    fn held_out(&self, names: &[&str]) -> Result<Vec<bool>> {
        let (train, held) = match self {
            SplitRule::EveryEighth => return Ok((0..names.len()).map(|i| i % HOLDOUT_EVERY == 0 && names.len() > 1).collect()),
            SplitRule::Lists { train, held_out } => (train, held_out),
        };
        let in_train = read_list(train, names)?;
        let held_out = match held {
            Some(h) => {
                let listed = read_list(h, names)?;
                if let Some(i) = (0..names.len()).find(|&i| listed[i] && in_train[i]) {
                    return Err(field_err(h, names[i], format!("is listed in {} too: an image trains or is held out, not both", train.display())));
                }
                listed
            }
            None => in_train.iter().map(|&t| !t).collect(),
        };
        Ok(held_out)
    }
}

/// Which of `names` a split file lists: one name per line (surrounding
/// space and empty lines ignored), as the model names the image or by its
/// file name alone.
fn read_list(file: &Path, names: &[&str]) -> Result<Vec<bool>> {
    let text = std::fs::read_to_string(file).map_err(|e| DatasetError::Io { file: file.to_path_buf(), msg: e.to_string() })?;
    let mut listed = vec![false; names.len()];
    for (line_no, line) in text.lines().enumerate() {
        let entry = line.trim();
        if entry.is_empty() {
            continue;
        }
        let file_name = |n: &str| Path::new(n).file_name().map(|f| f.to_string_lossy().into_owned());
        let found = names.iter().position(|n| *n == entry).or_else(|| {
            let matches: Vec<usize> = (0..names.len()).filter(|&i| file_name(names[i]).as_deref() == Some(entry)).collect();
            (matches.len() == 1).then(|| matches[0])
        });
        match found {
            Some(i) => listed[i] = true,
            None => return Err(field_err(file, &format!("line {}", line_no + 1), format!("`{entry}` is not an image of the COLMAP model"))),
        }
    }
    Ok(listed)
}

/// Load one split of the COLMAP capture in `root` (see the module docs).
pub fn load_colmap(root: &Path, split: Split, opts: LoadOptions) -> Result<Dataset> {
    let dir = find_model(root).ok_or_else(|| DatasetError::Io {
        file: root.join("sparse/0/cameras.bin"),
        msg: "no COLMAP model (cameras.bin or cameras.txt under sparse/0, sparse or the folder)".into(),
    })?;
    let model = read_model(&dir)?;
    let images_file = if dir.join("images.bin").is_file() { dir.join("images.bin") } else { dir.join("images.txt") };
    let file = images_file.as_path();
    let mut images_sorted: Vec<&ColmapImage> = model.images.iter().collect();
    images_sorted.sort_by(|a, b| a.name.cmp(&b.name));
    let poses = sorted_poses(&model);
    let norm = Normalisation::of_poses(&poses);
    let points: Vec<[f64; 3]> = model.points.iter().map(|&p| norm.point(p)).collect();
    let aabb_scale = aabb_scale_for(&points);
    let image_dir = if root.join("images").is_dir() { root.join("images") } else { dir.clone() };

    let names: Vec<&str> = images_sorted.iter().map(|im| im.name.as_str()).collect();
    let held_out = SplitRule::of(root).held_out(&names)?;

    let (mut images, mut cameras, mut fields, mut kept) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, (im, pose)) in images_sorted.iter().zip(&poses).enumerate() {
        let held_out = held_out[i];
        let keep = match split {
            Split::Train => !held_out,
            Split::Val | Split::Test => held_out,
        };
        let field = format!("image {} ({})", im.id, im.name);
        let cam = &model.cameras[&im.camera_id];
        let (k, distortion) = intrinsics(file, im.camera_id, cam)?;
        if !keep {
            continue;
        }
        let path = validate::image_path(file, &field, &image_dir, &im.name, opts.allow_outside_paths)?;
        let img = load_image(file, &field, &path)?;
        if (u64::from(img.width), u64::from(img.height)) != (cam.width, cam.height) {
            return Err(field_err(file, &field, format!("the image is {}x{}, camera {} says {}x{}", img.width, img.height, im.camera_id, cam.width, cam.height)));
        }
        validate::intrinsics(file, [field.as_str(); 4], k, img.width, img.height)?;
        validate::distortion(file, &field, distortion, k, img.width, img.height)?;
        let c2w = norm.pose(*pose).map(|row| row.map(|v| v as f32));
        cameras.push(Camera { c2w, fx: k[0], fy: k[1], cx: k[2], cy: k[3], distortion });
        images.push(img);
        fields.push(field);
        kept.push(i);
    }
    if images.is_empty() {
        return Err(field_err(file, "images", format!("zero images in split `{}`", split.name())));
    }
    let (w, h) = check_sizes(file, &images, &fields)?;
    warn_if_deep(file, &images);
    let n = opts.downscale.max(1);
    let images = super::downscale_views(file, images, &fields, &mut cameras, n)?;
    let ds = Dataset { width: w / n, height: h / n, images, cameras, aabb_scale, scale: NGP_SCALE, offset: NGP_OFFSET };
    validate::scene(file, &ds, |i| format!("image {} ({})", images_sorted[kept[i]].id, images_sorted[kept[i]].name))?;
    Ok(ds)
}

/// The text format: `#` comments, whitespace-separated fields.
mod text {
    use super::*;

    fn lines(file: &Path) -> Result<Vec<(usize, String)>> {
        let text = std::fs::read_to_string(file).map_err(|e| DatasetError::Io { file: file.to_path_buf(), msg: super::super::one_line(e) })?;
        Ok(text.lines().enumerate().map(|(i, l)| (i + 1, l.trim().to_string())).collect())
    }

    fn parse<T: std::str::FromStr>(file: &Path, line: usize, what: &str, s: Option<&str>) -> Result<T> {
        let s = s.ok_or_else(|| field_err(file, &format!("line {line}"), format!("{what} is missing")))?;
        s.parse().map_err(|_| field_err(file, &format!("line {line}"), format!("{what} `{s}` is not a valid number")))
    }

    pub(super) fn cameras(file: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
        let mut out = BTreeMap::new();
        for (n, l) in lines(file)? {
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let mut it = l.split_whitespace();
            let id: u32 = parse(file, n, "CAMERA_ID", it.next())?;
            let model = it.next().ok_or_else(|| field_err(file, &format!("line {n}"), "MODEL is missing"))?.to_string();
            let (_, name, count) = model_by_name(&model)
                .ok_or_else(|| field_err(file, &format!("line {n}"), format!("unknown camera model `{model}`")))?;
            let width: u64 = parse(file, n, "WIDTH", it.next())?;
            let height: u64 = parse(file, n, "HEIGHT", it.next())?;
            let params = it.map(|s| parse::<f64>(file, n, "a parameter", Some(s))).collect::<Result<Vec<_>>>()?;
            if params.len() != count {
                return Err(field_err(file, &format!("line {n}"), format!("{name} takes {count} parameters, the line has {}", params.len())));
            }
            if out.insert(id, ColmapCamera { model: name.to_string(), width, height, params }).is_some() {
                return Err(field_err(file, &format!("line {n}"), format!("camera {id} is listed twice")));
            }
        }
        Ok(out)
    }

    pub(super) fn images(file: &Path) -> Result<Vec<ColmapImage>> {
        let mut out = Vec::new();
        // Two lines per image; the second (its 2D points) may be empty,
        // so only comments are skipped.
        let all: Vec<(usize, String)> = lines(file)?.into_iter().filter(|(_, l)| !l.starts_with('#')).collect();
        let mut i = 0;
        while i < all.len() {
            let (n, l) = &all[i];
            if l.is_empty() {
                i += 1;
                continue;
            }
            let mut it = l.split_whitespace();
            let id: u32 = parse(file, *n, "IMAGE_ID", it.next())?;
            let mut q = [0.0; 4];
            for (k, v) in q.iter_mut().enumerate() {
                *v = parse(file, *n, ["QW", "QX", "QY", "QZ"][k], it.next())?;
            }
            let mut t = [0.0; 3];
            for (k, v) in t.iter_mut().enumerate() {
                *v = parse(file, *n, ["TX", "TY", "TZ"][k], it.next())?;
            }
            let camera_id: u32 = parse(file, *n, "CAMERA_ID", it.next())?;
            // A name may contain spaces: the rest of the line.
            let name = it.collect::<Vec<_>>().join(" ");
            if name.is_empty() {
                return Err(field_err(file, &format!("line {n}"), "NAME is missing"));
            }
            check_pose(file, &format!("line {n}"), q, t)?;
            out.push(ColmapImage { id, qvec: q, tvec: t, camera_id, name });
            i += 2;
        }
        Ok(out)
    }

    pub(super) fn points(file: &Path) -> Result<Vec<[f64; 3]>> {
        let mut out = Vec::new();
        for (n, l) in lines(file)? {
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let mut it = l.split_whitespace();
            let _id: u64 = parse(file, n, "POINT3D_ID", it.next())?;
            let mut p = [0.0; 3];
            for (k, v) in p.iter_mut().enumerate() {
                *v = parse(file, n, ["X", "Y", "Z"][k], it.next())?;
            }
            out.push(p);
        }
        Ok(out)
    }
}

/// A pose must be finite with a non-zero quaternion.
fn check_pose(file: &Path, field: &str, q: [f64; 4], t: [f64; 3]) -> Result<()> {
    if !q.iter().chain(&t).all(|v| v.is_finite()) {
        return Err(field_err(file, field, "the pose holds a non-finite number"));
    }
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(n > 1e-6) {
        return Err(field_err(file, field, "the rotation quaternion is zero"));
    }
    Ok(())
}

/// The binary format: little-endian, counts as u64.
mod binary {
    use super::*;

    /// A reader that names the file and the record in every error.
    struct Reader {
        file: PathBuf,
        bytes: Vec<u8>,
        at: usize,
    }

    impl Reader {
        fn open(file: &Path) -> Result<Self> {
            let mut bytes = Vec::new();
            std::fs::File::open(file)
                .and_then(|mut f| f.read_to_end(&mut bytes))
                .map_err(|e| DatasetError::Io { file: file.to_path_buf(), msg: super::super::one_line(e) })?;
            Ok(Self { file: file.to_path_buf(), bytes, at: 0 })
        }
        fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
            let end = self.at.checked_add(N).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
                field_err(&self.file, what, format!("the file ends at byte {} (truncated)", self.bytes.len()))
            })?;
            let mut out = [0u8; N];
            out.copy_from_slice(&self.bytes[self.at..end]);
            self.at = end;
            Ok(out)
        }
        fn u64(&mut self, what: &str) -> Result<u64> {
            Ok(u64::from_le_bytes(self.take(what)?))
        }
        fn i32(&mut self, what: &str) -> Result<i32> {
            Ok(i32::from_le_bytes(self.take(what)?))
        }
        fn f64(&mut self, what: &str) -> Result<f64> {
            Ok(f64::from_le_bytes(self.take(what)?))
        }
        /// A count of records of at least `min_bytes` each, checked
        /// against what is left (a damaged count cannot allocate the world).
        fn count(&mut self, what: &str, min_bytes: usize) -> Result<usize> {
            let n = self.u64(what)?;
            let left = (self.bytes.len() - self.at) as u64;
            if n > left / min_bytes.max(1) as u64 {
                return Err(field_err(&self.file, what, format!("{n} records do not fit in the {left} bytes left")));
            }
            Ok(n as usize)
        }
        fn skip(&mut self, bytes: u64, what: &str) -> Result<()> {
            let end = u64::try_from(self.at).ok().and_then(|a| a.checked_add(bytes)).filter(|&e| e <= self.bytes.len() as u64);
            match end {
                Some(e) => {
                    self.at = e as usize;
                    Ok(())
                }
                None => Err(field_err(&self.file, what, "the file ends inside this record (truncated)")),
            }
        }
    }

    pub(super) fn cameras(file: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
        let mut r = Reader::open(file)?;
        let n = r.count("num_cameras", 24)?;
        let mut out = BTreeMap::new();
        for i in 0..n {
            let what = format!("camera record {i}");
            let id = r.i32(&what)?;
            let model_id = r.i32(&what)?;
            let (_, name, count) = MODELS
                .iter()
                .copied()
                .find(|m| m.0 == model_id)
                .ok_or_else(|| field_err(file, &what, format!("unknown camera model id {model_id}")))?;
            let width = r.u64(&what)?;
            let height = r.u64(&what)?;
            let params = (0..count).map(|_| r.f64(&what)).collect::<Result<Vec<_>>>()?;
            let id = u32::try_from(id).map_err(|_| field_err(file, &what, format!("camera id {id} is negative")))?;
            if out.insert(id, ColmapCamera { model: name.to_string(), width, height, params }).is_some() {
                return Err(field_err(file, &what, format!("camera {id} is listed twice")));
            }
        }
        Ok(out)
    }

    pub(super) fn images(file: &Path) -> Result<Vec<ColmapImage>> {
        let mut r = Reader::open(file)?;
        let n = r.count("num_reg_images", 64)?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let what = format!("image record {i}");
            let id = r.i32(&what)?;
            let mut q = [0.0; 4];
            for v in &mut q {
                *v = r.f64(&what)?;
            }
            let mut t = [0.0; 3];
            for v in &mut t {
                *v = r.f64(&what)?;
            }
            let camera_id = r.i32(&what)?;
            let mut name = Vec::new();
            loop {
                let [b] = r.take::<1>(&what)?;
                if b == 0 {
                    break;
                }
                name.push(b);
            }
            let name = String::from_utf8(name).map_err(|_| field_err(file, &what, "the image name is not UTF-8"))?;
            let points2d = r.u64(&what)?;
            r.skip(points2d.saturating_mul(24), &what)?;
            let to_u32 = |v: i32, f: &str| u32::try_from(v).map_err(|_| field_err(file, &what, format!("{f} {v} is negative")));
            check_pose(file, &what, q, t)?;
            out.push(ColmapImage { id: to_u32(id, "image id")?, qvec: q, tvec: t, camera_id: to_u32(camera_id, "camera id")?, name });
        }
        Ok(out)
    }

    pub(super) fn points(file: &Path) -> Result<Vec<[f64; 3]>> {
        let mut r = Reader::open(file)?;
        let n = r.count("num_points3D", 43)?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let what = format!("point record {i}");
            let _id = r.u64(&what)?;
            let p = [r.f64(&what)?, r.f64(&what)?, r.f64(&what)?];
            r.skip(3 + 8, &what)?; // rgb, error
            let track = r.u64(&what)?;
            r.skip(track.saturating_mul(8), &what)?;
            out.push(p);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::normalise::{norm, tests::look_at, DEFAULT_AABB_SCALE};

    /// World-to-camera (q, t) of a camera-to-world pose in the trainer's
    /// OpenGL convention: the inverse of [`camera_to_world`].
    fn colmap_pose(c2w: [[f64; 4]; 3]) -> ([f64; 4], [f64; 3]) {
        // Back to OpenCV axes, then R = R_c2w^T, t = -R C.
        let r_c2w = [0, 1, 2].map(|i| [c2w[i][0], -c2w[i][1], -c2w[i][2]]);
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| r_c2w[j][i]));
        let c = [c2w[0][3], c2w[1][3], c2w[2][3]];
        let t = [0, 1, 2].map(|i| -(0..3).map(|k| r[i][k] * c[k]).sum::<f64>());
        // Shepperd's method.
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
        (q, t)
    }

    #[test]
    fn poses_round_trip_through_colmaps_convention() {
        for eye in [[3.0, 1.0, 2.0], [-2.0, 4.0, 0.5], [0.1, -3.0, -1.0]] {
            let m = look_at(eye);
            let (q, t) = colmap_pose(m);
            let back = camera_to_world(q, t);
            for i in 0..3 {
                for j in 0..4 {
                    assert!((back[i][j] - m[i][j]).abs() < 1e-9, "{eye:?} [{i}][{j}]: {} vs {}", back[i][j], m[i][j]);
                }
            }
        }
    }

    #[test]
    fn text_and_binary_models_read_the_same() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(
            d.join("cameras.txt"),
            "# Camera list\n1 OPENCV 64 48 50 51 32 24 0.01 -0.002 0.0005 0.0001\n2 SIMPLE_RADIAL 64 48 50 32 24 0.02\n",
        )
        .unwrap();
        let m = look_at([3.0, 1.0, 2.0]);
        let (q, t) = colmap_pose(m);
        std::fs::write(
            d.join("images.txt"),
            format!(
                "# Image list\n1 {} {} {} {} {} {} {} 1 a b.png\n10.0 20.0 -1 30.0 40.0 7\n2 {} {} {} {} {} {} {} 2 c.png\n\n",
                q[0], q[1], q[2], q[3], t[0], t[1], t[2], q[0], q[1], q[2], q[3], t[0], t[1], t[2]
            ),
        )
        .unwrap();
        std::fs::write(d.join("points3D.txt"), "# points\n1 0.5 0.25 -1 255 0 0 0.5 1 0 2 1\n2 1 2 3 0 0 0 0.1\n").unwrap();
        let text = read_model(d).unwrap();
        assert_eq!(text.images.len(), 2);
        assert_eq!(text.images[0].name, "a b.png");
        assert_eq!(text.cameras[&1].params.len(), 8);
        assert_eq!(text.points, vec![[0.5, 0.25, -1.0], [1.0, 2.0, 3.0]]);

        // The same model in COLMAP's binary layout.
        let mut cams = Vec::new();
        cams.extend(2u64.to_le_bytes());
        for (id, model, params) in [(1i32, 4i32, vec![50.0, 51.0, 32.0, 24.0, 0.01, -0.002, 0.0005, 0.0001]), (2, 2, vec![50.0, 32.0, 24.0, 0.02])] {
            cams.extend(id.to_le_bytes());
            cams.extend(model.to_le_bytes());
            cams.extend(64u64.to_le_bytes());
            cams.extend(48u64.to_le_bytes());
            for p in params {
                cams.extend(f64::to_le_bytes(p));
            }
        }
        let mut ims = Vec::new();
        ims.extend(2u64.to_le_bytes());
        for (id, cam, name, pts) in [(1i32, 1i32, "a b.png", 2u64), (2, 2, "c.png", 0)] {
            ims.extend(id.to_le_bytes());
            for v in q.iter().chain(&t) {
                ims.extend(v.to_le_bytes());
            }
            ims.extend(cam.to_le_bytes());
            ims.extend(name.as_bytes());
            ims.push(0);
            ims.extend(pts.to_le_bytes());
            ims.extend(vec![0u8; 24 * pts as usize]);
        }
        let mut pts = Vec::new();
        pts.extend(2u64.to_le_bytes());
        for (id, p, track) in [(1u64, [0.5, 0.25, -1.0], 2u64), (2, [1.0, 2.0, 3.0], 0)] {
            pts.extend(id.to_le_bytes());
            for v in p {
                pts.extend(f64::to_le_bytes(v));
            }
            pts.extend([255u8, 0, 0]);
            pts.extend(0.5f64.to_le_bytes());
            pts.extend(track.to_le_bytes());
            pts.extend(vec![0u8; 8 * track as usize]);
        }
        let b = tempfile::tempdir().unwrap();
        std::fs::write(b.path().join("cameras.bin"), &cams).unwrap();
        std::fs::write(b.path().join("images.bin"), &ims).unwrap();
        std::fs::write(b.path().join("points3D.bin"), &pts).unwrap();
        assert_eq!(read_model(b.path()).unwrap(), text);

        // Every truncation of a binary file is a one-line error naming it.
        for len in 0..ims.len() {
            std::fs::write(b.path().join("images.bin"), &ims[..len]).unwrap();
            let e = read_model(b.path()).unwrap_err().to_string();
            assert!(e.contains("images.bin") && !e.contains('\n'), "{len}: {e}");
        }
    }

    #[test]
    fn camera_models_map_onto_the_kernels_lenses_and_the_rest_are_named() {
        let f = Path::new("cameras.txt");
        let prism = ColmapCamera { model: "THIN_PRISM_FISHEYE".into(), width: 8, height: 8, params: vec![1.0; 12] };
        let e = intrinsics(f, 3, &prism).unwrap_err().to_string();
        assert!(e.contains("THIN_PRISM_FISHEYE") && e.contains("camera 3") && e.contains("not supported yet"), "{e}");
        let radial = ColmapCamera { model: "RADIAL".into(), width: 8, height: 8, params: vec![9.0, 4.0, 4.0, 0.1, 0.01] };
        let (k, d) = intrinsics(f, 1, &radial).unwrap();
        assert_eq!(k, [9.0, 9.0, 4.0, 4.0]);
        assert_eq!(d, Distortion::radial(0.1, 0.01));
        let params = vec![9.0, 8.5, 4.0, 3.5, 0.1, 0.01, -0.002, 0.0003];
        let fisheye = ColmapCamera { model: "OPENCV_FISHEYE".into(), width: 8, height: 8, params };
        let (k, d) = intrinsics(f, 2, &fisheye).unwrap();
        assert_eq!(k, [9.0, 8.5, 4.0, 3.5]);
        assert_eq!(d, Distortion::Fisheye { k1: 0.1, k2: 0.01, k3: -0.002, k4: 0.0003 });
        let simple = ColmapCamera { model: "SIMPLE_RADIAL_FISHEYE".into(), width: 8, height: 8, params: vec![9.0, 4.0, 4.0, 0.1] };
        assert_eq!(intrinsics(f, 4, &simple).unwrap().1, Distortion::Fisheye { k1: 0.1, k2: 0.0, k3: 0.0, k4: 0.0 });
        let two = ColmapCamera { model: "RADIAL_FISHEYE".into(), width: 8, height: 8, params: vec![9.0, 4.0, 4.0, 0.1, 0.02] };
        assert_eq!(intrinsics(f, 5, &two).unwrap().1, Distortion::Fisheye { k1: 0.1, k2: 0.02, k3: 0.0, k4: 0.0 });
    }

    /// nerfstudio's split files replace the every-8th rule: names as the
    /// model writes them or by file name; a name the model lacks, and an
    /// image in both lists, are one-line errors naming the file and line.
    #[test]
    fn split_files_choose_the_held_out_images() {
        use crate::scene::capture::{render_capture, write_capture, CaptureFormat, CaptureLens, CaptureOptions};
        let dir = tempfile::tempdir().unwrap();
        let opts = CaptureOptions { width: 16, height: 12, n_views: 16, n_points: 200, seed: 2, lens: CaptureLens::Pinhole };
        write_capture(dir.path(), &render_capture(&opts).unwrap(), CaptureFormat::ColmapText).unwrap();
        let root = dir.path();
        let names = |split| -> Vec<String> {
            let ds = load_colmap(root, split, LoadOptions::default()).unwrap();
            ds.images.iter().map(|im| im.path.file_name().unwrap().to_string_lossy().into_owned()).collect()
        };
        assert_eq!(SplitRule::of(root), SplitRule::EveryEighth);
        assert_eq!(names(Split::Test), ["view_000.png", "view_008.png"]);
        let train: String = (1..12).map(|k| format!("view_{k:03}.png\n")).collect();
        std::fs::write(root.join("train_list.txt"), format!("{train}\n")).unwrap();
        // Only a training list: the rest is held out.
        assert!(SplitRule::of(root).describe().contains("train_list.txt"), "{}", SplitRule::of(root).describe());
        assert_eq!(names(Split::Test), ["view_000.png", "view_012.png", "view_013.png", "view_014.png", "view_015.png"]);
        assert_eq!(names(Split::Train).len(), 11);
        // A test list, one name by its model path (the model names them bare).
        std::fs::write(root.join("test_list.txt"), "  view_013.png\nview_000.png\n").unwrap();
        assert!(SplitRule::of(root).describe().contains("test_list.txt"));
        assert_eq!(names(Split::Test), ["view_000.png", "view_013.png"]);
        assert_eq!(names(Split::Val), ["view_000.png", "view_013.png"]);
        std::fs::write(root.join("test_list.txt"), "view_013.png\nview_003.png\n").unwrap();
        let e = load_colmap(root, Split::Train, LoadOptions::default()).unwrap_err().to_string();
        assert!(e.contains("test_list.txt") && e.contains("view_003.png") && e.contains("not both"), "{e}");
        std::fs::write(root.join("train_list.txt"), "view_001.png\nview_002.png\nphoto.jpg\n").unwrap();
        let e = load_colmap(root, Split::Train, LoadOptions::default()).unwrap_err().to_string();
        assert!(e.contains("train_list.txt") && e.contains("line 3") && e.contains("photo.jpg") && !e.contains('\n'), "{e}");
    }

    /// The built-in scene (NeRF-synthetic, exact poses) written as a COLMAP
    /// text model: the COLMAP loader's cameras are the same rig up to one
    /// similarity (the normalisation): every relative rotation equal, every
    /// distance between camera centres scaled by one factor, and the same
    /// intrinsics and pixels.
    #[test]
    fn the_built_in_scene_as_a_colmap_model_is_the_same_rig() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("scene");
        crate::scene::write_nerf_synthetic(&scene, crate::scene::SceneOptions { width: 16, height: 16, n_train: 9, n_val: 1, n_test: 1, seed: 1 }).unwrap();
        let exact = super::super::load_blender(&scene, Split::Train, LoadOptions::default()).unwrap();
        let capture = dir.path().join("capture");
        std::fs::create_dir_all(capture.join("sparse/0")).unwrap();
        std::fs::create_dir_all(capture.join("images")).unwrap();
        let c = exact.cameras[0];
        std::fs::write(
            capture.join("sparse/0/cameras.txt"),
            format!("1 PINHOLE {} {} {} {} {} {}\n", exact.width, exact.height, c.fx, c.fy, c.cx, c.cy),
        )
        .unwrap();
        let mut images = String::new();
        for (i, (cam, img)) in exact.cameras.iter().zip(&exact.images).enumerate() {
            let name = format!("{i:03}.png");
            std::fs::copy(&img.path, capture.join("images").join(&name)).unwrap();
            let m = cam.c2w.map(|r| r.map(f64::from));
            let (q, t) = colmap_pose(m);
            images += &format!("{} {} {} {} {} {} {} {} 1 {name}\n\n", i + 1, q[0], q[1], q[2], q[3], t[0], t[1], t[2]);
        }
        std::fs::write(capture.join("sparse/0/images.txt"), images).unwrap();
        // Every 8th image from the first is held out: of 9, images 0 and 8.
        let loaded = load_colmap(&capture, Split::Train, LoadOptions::default()).unwrap();
        let test = load_colmap(&capture, Split::Test, LoadOptions::default()).unwrap();
        assert_eq!((loaded.images.len(), test.images.len()), (7, 2));
        assert_eq!(loaded.aabb_scale, DEFAULT_AABB_SCALE, "no sparse points");
        let exact_kept: Vec<usize> = (0..9).filter(|i| i % HOLDOUT_EVERY != 0).collect();
        let centre = |m: &[[f32; 4]; 3]| [0, 1, 2].map(|i| f64::from(m[i][3]));
        let rot = |m: &[[f32; 4]; 3]| [0, 1, 2].map(|i| [0, 1, 2].map(|j| f64::from(m[i][j])));
        let dist = |a: [f64; 3], b: [f64; 3]| norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
        let ratio = dist(centre(&loaded.cameras[0].c2w), centre(&loaded.cameras[1].c2w))
            / dist(centre(&exact.cameras[exact_kept[0]].c2w), centre(&exact.cameras[exact_kept[1]].c2w));
        for (a, &ea) in exact_kept.iter().enumerate() {
            assert_eq!(loaded.images[a].rgba(5), exact.images[ea].rgba(5));
            assert_eq!((loaded.cameras[a].fx, loaded.cameras[a].cx), (exact.cameras[ea].fx, exact.cameras[ea].cx));
            for (b, &eb) in exact_kept.iter().enumerate() {
                let d = dist(centre(&loaded.cameras[a].c2w), centre(&loaded.cameras[b].c2w));
                let e = dist(centre(&exact.cameras[ea].c2w), centre(&exact.cameras[eb].c2w));
                assert!((d - ratio * e).abs() < 1e-4, "{a} {b}: {d} vs {}", ratio * e);
                // R_a^T R_b is the same relative rotation.
                let (ra, rb, xa, xb) = (rot(&loaded.cameras[a].c2w), rot(&loaded.cameras[b].c2w), rot(&exact.cameras[ea].c2w), rot(&exact.cameras[eb].c2w));
                for i in 0..3 {
                    for j in 0..3 {
                        let l: f64 = (0..3).map(|k| ra[k][i] * rb[k][j]).sum();
                        let x: f64 = (0..3).map(|k| xa[k][i] * xb[k][j]).sum();
                        assert!((l - x).abs() < 1e-4, "{a} {b} [{i}][{j}]: {l} vs {x}");
                    }
                }
            }
        }
    }
}
