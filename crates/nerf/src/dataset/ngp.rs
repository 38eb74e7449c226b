//! instant-ngp: one `transforms.json`, split by [`NgpSplit`].

use std::path::Path;

use super::json::{self, NgpJson, Num};
use super::*;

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

/// Loads one split of an instant-ngp `transforms.json` (`file` is the JSON
/// itself). Intrinsics: `fl_x` (or `camera_angle_x`), `fl_y` (default `fl_x`,
/// or `camera_angle_y`), `cx`/`cy` (default the image center); `w`/`h` if
/// present must match the images. `k1/k2/p1/p2` default 0, `aabb_scale` 1,
/// `scale` 0.33, `offset` [0.5; 3] (stored, not applied). `file_path` is used
/// as written (with extension), relative to the JSON's folder. Per-frame
/// intrinsics overrides are not read.
pub fn load_ngp(file: &Path, split: Split, how: NgpSplit, opts: LoadOptions) -> Result<Dataset> {
    let json: NgpJson = json::read(file)?;
    let dir = file.parent().unwrap_or(Path::new("."));
    let frames = non_empty(file, &json.frames)?;
    let get = |n: Option<Num>| n.map(|n| n.0);
    let (fl_x, fl_y) = (get(json.fl_x), get(json.fl_y));
    let (angle_x, angle_y) = (get(json.camera_angle_x), get(json.camera_angle_y));
    let (cx, cy, w, h) = (get(json.cx), get(json.cy), get(json.w), get(json.h));
    let distortion = Distortion {
        k1: get(json.k1).unwrap_or(0.0),
        k2: get(json.k2).unwrap_or(0.0),
        p1: get(json.p1).unwrap_or(0.0),
        p2: get(json.p2).unwrap_or(0.0),
    };
    let aabb_scale = get(json.aabb_scale).unwrap_or(1.0);
    if aabb_scale <= 0.0 {
        return Err(field_err(
            file,
            "aabb_scale",
            format!("{aabb_scale} is not positive"),
        ));
    }
    let scale = get(json.scale).unwrap_or(0.33);
    let offset = json.offset.map_or([0.5; 3], |o| o.0);
    if fl_x.is_none() && angle_x.is_none() {
        return Err(field_err(file, "fl_x", "missing (and no camera_angle_x)"));
    }
    for (name, a) in [("camera_angle_x", angle_x), ("camera_angle_y", angle_y)] {
        if let Some(a) = a {
            if !(a > 0.0 && a < std::f32::consts::PI) {
                return Err(field_err(file, name, format!("{a} is not in (0, pi)")));
            }
        }
    }
    for (name, f) in [("fl_x", fl_x), ("fl_y", fl_y)] {
        if let Some(f) = f {
            if f <= 0.0 {
                return Err(field_err(file, name, format!("{f} is not positive")));
            }
        }
    }

    let total = frames.len();
    let mut images = Vec::new();
    let mut poses = Vec::new();
    let mut fields = Vec::new();
    for (i, frame) in frames.iter().enumerate() {
        let keep = match split {
            Split::Train => matches!(how, NgpSplit::All) || !how.held_out(i, total),
            Split::Val | Split::Test => matches!(how, NgpSplit::All) || how.held_out(i, total),
        };
        // Validate every frame's fields, load only the kept images.
        let (fp_field, rel, pose) = (file_path_field(i), frame.file_path.as_str(), frame.transform_matrix.0);
        if keep {
            images.push(load_image(file, &fp_field, &dir.join(rel))?);
            poses.push(pose);
            fields.push(fp_field);
        }
    }
    if images.is_empty() {
        return Err(field_err(
            file,
            "frames",
            format!("zero frames in split `{}`", split.name()),
        ));
    }
    let (fw, fh) = check_sizes(file, &images, &fields)?;
    for (name, v, actual) in [("w", w, fw), ("h", h, fh)] {
        if let Some(v) = v {
            if v.round() as i64 != actual as i64 {
                return Err(field_err(
                    file,
                    name,
                    format!("{v} does not match image size {fw}x{fh}"),
                ));
            }
        }
    }
    let (fwf, fhf) = (fw as f32, fh as f32);
    let fx = fl_x.unwrap_or_else(|| 0.5 * fwf / (0.5 * angle_x.unwrap_or(1.0)).tan());
    let fy = fl_y
        .or_else(|| angle_y.map(|a| 0.5 * fhf / (0.5 * a).tan()))
        .unwrap_or(fx);
    let (cx, cy) = (cx.unwrap_or(fwf * 0.5), cy.unwrap_or(fhf * 0.5));

    let n = opts.downscale.max(1);
    if n > 1 {
        images = images
            .into_iter()
            .zip(&fields)
            .map(|(img, field)| downscale_image(file, field, img, n))
            .collect::<Result<_>>()?;
    }
    let nf = n as f32;
    let cameras = poses
        .into_iter()
        .map(|c2w| Camera {
            c2w,
            fx: fx / nf,
            fy: fy / nf,
            cx: cx / nf,
            cy: cy / nf,
            distortion,
        })
        .collect();
    let (width, height) = (fw / n, fh / n);
    Ok(Dataset {
        width,
        height,
        images,
        cameras,
        aabb_scale,
        scale,
        offset,
    })
}
