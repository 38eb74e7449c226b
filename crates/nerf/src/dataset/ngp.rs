//! instant-ngp: one `transforms.json`, split by [`NgpSplit`].

use std::path::Path;

use super::json::{self, NgpJson, Num};
use super::*;
use super::{mask, nerfstudio, normalise};

/// How the single instant-ngp file is split. `Val` and `Test` both return the
/// held-out frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NgpSplit {
    /// Every frame in every split.
    All,
    /// Frame `i` (file order) is held out when `i % n == n - 1`; `n >= 2`.
    EveryNth(u32),
    /// The last `ceil(fraction * frames)` frames (file order) are held out;
    /// `fraction` in `(0, 1)`, at least one frame is left for training.
    HeldOutFraction(f32),
}

impl NgpSplit {
    fn held_out(self, i: usize, total: usize) -> bool {
        match self {
            NgpSplit::All => false,
            NgpSplit::EveryNth(n) => {
                let n = n.max(2) as usize;
                i % n == n - 1
            }
            NgpSplit::HeldOutFraction(f) => {
                let f = if f.is_finite() {
                    f.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let k = ((f as f64 * total as f64).ceil() as usize).min(total.saturating_sub(1));
                i >= total - k
            }
        }
    }
}

/// Loads one split of an instant-ngp or nerfstudio `transforms.json`
/// (`file` is the JSON itself). Intrinsics: `fl_x` (or `camera_angle_x`),
/// `fl_y` (default `fl_x`, or `camera_angle_y`), `cx`/`cy` (default the
/// image center); `w`/`h` if present must match the images; `k1/k2/p1/p2`
/// default 0. nerfstudio's per-frame intrinsics (any of those fields on a
/// frame) override the file's. `camera_model` OPENCV (the default,
/// `k1 k2 p1 p2`), OPENCV_FISHEYE (`k1 k2 k3 k4`; also instant-ngp's
/// `is_fisheye: true`) or PINHOLE; the equirectangular model, and a
/// coefficient the model lacks, are refused by name.
/// A frame's `mask_path` (nerfstudio; relative to the JSON's folder like
/// `file_path`) names a mask the size of its image, first channel 0 = do
/// not train on or score this pixel ([`super::mask`]); frames without one
/// use every pixel. `aabb_scale` defaults
/// to 1, `scale` to 0.33, `offset` to [0.5; 3] (stored, not applied).
/// `file_path` is used as written (with extension), relative to the JSON's
/// folder.
///
/// Which of the two a file is: one with instant-ngp's `aabb_scale`,
/// `scale` or `offset`, or with `camera_angle_x` / `camera_angle_y`, is
/// instant-ngp's, and its poses are used as written; otherwise one with
/// nerfstudio's `camera_model`, `applied_transform` or `ply_file_path` is
/// nerfstudio's (what `ns-process-data` writes), and its poses are
/// normalised as the COLMAP loader normalises COLMAP's world, with
/// `applied_transform` undone first and `aabb_scale` chosen from the
/// points of `ply_file_path` ([`super::nerfstudio`]); a file with neither
/// is read as instant-ngp's.
pub fn load_ngp(file: &Path, split: Split, how: NgpSplit, opts: LoadOptions) -> Result<Dataset> {
    let json: NgpJson = json::read(file)?;
    let dir = file.parent().unwrap_or(Path::new("."));
    let frames = non_empty(file, &json.frames)?;
    let nerfstudio = if nerfstudio::is_nerfstudio(&json) { Some(nerfstudio::frame_of(file, &json)?) } else { None };
    let get = |n: Option<Num>| n.map(|n| n.0);
    let (angle_x, angle_y) = (get(json.camera_angle_x), get(json.camera_angle_y));
    let aabb_scale = get(json.aabb_scale).unwrap_or(1.0);
    if !(1.0..=128.0).contains(&aabb_scale) {
        return Err(field_err(file, "aabb_scale", format!("{aabb_scale} is not in [1, 128] (instant-ngp's range)")));
    }
    let scale = get(json.scale).unwrap_or(0.33);
    let offset = json.offset.map_or([0.5; 3], |o| o.0);
    for (name, a) in [("camera_angle_x", angle_x), ("camera_angle_y", angle_y)] {
        if let Some(a) = a {
            if !(a > 0.0 && a < std::f32::consts::PI) {
                return Err(field_err(file, name, format!("{a} is not in (0, pi)")));
            }
        }
    }

    let total = frames.len();
    let (mut images, mut poses, mut fields, mut kept, mut lenses) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, frame) in frames.iter().enumerate() {
        let keep = match split {
            Split::Train => matches!(how, NgpSplit::All) || !how.held_out(i, total),
            Split::Val | Split::Test => matches!(how, NgpSplit::All) || how.held_out(i, total),
        };
        // Validate every frame's fields, load only the kept images.
        let (fp_field, rel, pose) = (file_path_field(i), frame.file_path.as_str(), frame.transform_matrix);
        let path = validate::image_path(file, &fp_field, dir, rel, opts.allow_outside_paths)?;
        let mask_field = format!("frames[{i}].mask_path");
        let mask_path = match &frame.mask_path {
            Some(m) => Some(validate::image_path(file, &mask_field, dir, m, opts.allow_outside_paths)?),
            None => None,
        };
        let lens = lens_model(file, &json, frame, i)?;
        if keep {
            let mut image = load_image(file, &fp_field, &path)?;
            if let Some(m) = mask_path {
                image.mask = Some(mask::load_mask(file, &mask_field, &m, image.width, image.height)?);
            }
            images.push(image);
            poses.push(match &nerfstudio {
                Some(ns) => ns.normalisation.pose(pose.1).map(|row| row.map(|v| v as f32)),
                None => pose.0,
            });
            fields.push(fp_field);
            kept.push(i);
            lenses.push(lens);
        }
    }
    if images.is_empty() {
        return Err(field_err(file, "frames", format!("zero frames in split `{}`", split.name())));
    }
    let (fw, fh) = check_sizes(file, &images, &fields)?;
    warn_if_deep(file, &images);
    let (fwf, fhf) = (fw as f32, fh as f32);
    let mut cameras = Vec::with_capacity(kept.len());
    for ((&i, c2w), lens) in kept.iter().zip(poses).zip(lenses) {
        let frame = &frames[i];
        // A frame's own value, else the file's; the field it came from.
        let pick = |own: Option<Num>, global: Option<Num>, name: &'static str| match (own, global) {
            (Some(v), _) => (Some(v.0), format!("frames[{i}].{name}")),
            (None, g) => (g.map(|v| v.0), name.to_string()),
        };
        let (fl_x, fx_field) = pick(frame.fl_x, json.fl_x, "fl_x");
        let (fl_y, fy_field) = pick(frame.fl_y, json.fl_y, "fl_y");
        let (cx, cx_field) = pick(frame.cx, json.cx, "cx");
        let (cy, cy_field) = pick(frame.cy, json.cy, "cy");
        for (v, field, actual) in [(pick(frame.w, json.w, "w"), "w", fw), (pick(frame.h, json.h, "h"), "h", fh)] {
            if let (Some(v), name) = v {
                if v.round() as i64 != i64::from(actual) {
                    return Err(field_err(file, &name, format!("{v} does not match image size {fw}x{fh} ({field})")));
                }
            }
        }
        let fx = match (fl_x, angle_x) {
            (Some(f), _) => f,
            (None, Some(a)) => 0.5 * fwf / (0.5 * a).tan(),
            (None, None) => return Err(field_err(file, &fx_field, "missing (and no camera_angle_x)")),
        };
        let fy = fl_y.or_else(|| angle_y.map(|a| 0.5 * fhf / (0.5 * a).tan())).unwrap_or(fx);
        let (cx, cy) = (cx.unwrap_or(fwf * 0.5), cy.unwrap_or(fhf * 0.5));
        let names = [
            if fl_x.is_some() { fx_field.as_str() } else { "camera_angle_x" },
            if fl_y.is_some() { fy_field.as_str() } else if angle_y.is_some() { "camera_angle_y" } else { fx_field.as_str() },
            cx_field.as_str(),
            cy_field.as_str(),
        ];
        validate::intrinsics(file, names, [fx, fy, cx, cy], fw, fh)?;
        let terms = match lens {
            Lens::Fisheye => [(frame.k1, json.k1, "k1"), (frame.k2, json.k2, "k2"), (frame.k3, json.k3, "k3"), (frame.k4, json.k4, "k4")],
            Lens::Pinhole | Lens::RadialTangential => [(frame.k1, json.k1, "k1"), (frame.k2, json.k2, "k2"), (frame.p1, json.p1, "p1"), (frame.p2, json.p2, "p2")],
        };
        let mut first_k = "k1".to_string();
        let mut k = [0.0f32; 4];
        for (j, (own, global, name)) in terms.into_iter().enumerate() {
            let (v, field) = pick(own, global, name);
            if let Some(v) = v.filter(|_| lens != Lens::Pinhole) {
                if k == [0.0; 4] {
                    first_k = field;
                }
                k[j] = v;
            }
        }
        let distortion = match lens {
            Lens::Fisheye => Distortion::Fisheye { k1: k[0], k2: k[1], k3: k[2], k4: k[3] },
            Lens::Pinhole | Lens::RadialTangential => Distortion::RadialTangential { k1: k[0], k2: k[1], p1: k[2], p2: k[3] },
        };
        validate::distortion(file, &first_k, distortion, [fx, fy, cx, cy], fw, fh)?;
        cameras.push(Camera { c2w, fx, fy, cx, cy, distortion });
    }

    let (aabb_scale, scale, offset) = match &nerfstudio {
        Some(ns) => (nerfstudio::aabb_scale(file, &json, ns, opts.allow_outside_paths)?.0, normalise::NGP_SCALE, normalise::NGP_OFFSET),
        None => (aabb_scale, scale, offset),
    };
    let n = opts.downscale.max(1);
    let images = downscale_views(file, images, &fields, &mut cameras, n)?;
    let (width, height) = (fw / n, fh / n);
    // Masks that leave no pixel of the split (after the downscale's
    // all-or-nothing blocks) leave nothing to train on or score.
    if images.iter().any(|im| im.mask.is_some()) && images.iter().all(|im| im.mask.as_ref().is_some_and(|m| m.kept() == 0)) {
        let field = format!("frames[{}].mask_path", kept[0]);
        return Err(field_err(file, &field, format!("the masks exclude every pixel of split `{}` (downscale {n})", split.name())));
    }
    let ds = Dataset { width, height, images, cameras, aabb_scale, scale, offset };
    validate::scene(file, &ds, |i| format!("frames[{}].transform_matrix", kept[i]))?;
    Ok(ds)
}

/// Which of the ray kernel's lenses a frame's coefficients belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lens {
    /// PINHOLE / SIMPLE_PINHOLE: the coefficients are ignored.
    Pinhole,
    /// OPENCV (the default): `k1 k2 p1 p2`.
    RadialTangential,
    /// OPENCV_FISHEYE (nerfstudio), or instant-ngp's `is_fisheye`: `k1 k2
    /// k3 k4`.
    Fisheye,
}

/// The frame's lens, from its `camera_model` (or the file's) and
/// instant-ngp's `is_fisheye` (what its `colmap2nerf.py` writes for an
/// OPENCV_FISHEYE camera): a model the ray kernel has, and no coefficient
/// the model lacks (`k3` / `k4` for OPENCV, `p1` / `p2` for the fisheye).
fn lens_model(file: &Path, json: &NgpJson, frame: &json::Frame, i: usize) -> Result<Lens> {
    let (model, field) = match (&frame.camera_model, &json.camera_model) {
        (Some(m), _) => (Some(m.as_str()), format!("frames[{i}].camera_model")),
        (None, Some(m)) => (Some(m.as_str()), "camera_model".to_string()),
        (None, None) => (None, String::new()),
    };
    let (is_fisheye, fisheye_field) = match (frame.is_fisheye, json.is_fisheye) {
        (Some(f), _) => (f, format!("frames[{i}].is_fisheye")),
        (None, Some(f)) => (f, "is_fisheye".to_string()),
        (None, None) => (false, String::new()),
    };
    let lens = match model {
        Some("OPENCV_FISHEYE") => Lens::Fisheye,
        Some(m @ ("OPENCV" | "PINHOLE" | "SIMPLE_PINHOLE")) if is_fisheye => {
            return Err(field_err(file, &fisheye_field, format!("true, but the camera model is {m}")));
        }
        Some("OPENCV") => Lens::RadialTangential,
        Some("PINHOLE" | "SIMPLE_PINHOLE") => Lens::Pinhole,
        Some(other) => {
            return Err(field_err(
                file,
                &field,
                format!("camera model {other} is not supported yet (the ray kernel has OPENCV, OPENCV_FISHEYE and the pinholes)"),
            ))
        }
        None if is_fisheye => Lens::Fisheye,
        None => Lens::RadialTangential,
    };
    let absent: [(Option<Num>, Option<Num>, &str); 2] = match lens {
        Lens::RadialTangential => [(frame.k3, json.k3, "k3"), (frame.k4, json.k4, "k4")],
        Lens::Fisheye => [(frame.p1, json.p1, "p1"), (frame.p2, json.p2, "p2")],
        Lens::Pinhole => return Ok(lens),
    };
    for (own, global, name) in absent {
        let (v, field) = match (own, global) {
            (Some(v), _) => (v.0, format!("frames[{i}].{name}")),
            (None, Some(v)) => (v.0, name.to_string()),
            (None, None) => continue,
        };
        if v != 0.0 {
            let has = if lens == Lens::Fisheye { "the fisheye model has k1 k2 k3 k4 only" } else { "the OPENCV model has k1 k2 p1 p2 only" };
            return Err(field_err(file, &field, format!("{v}: {has}")));
        }
    }
    Ok(lens)
}
