//! The physical checks every loader makes after parsing, so a dataset that
//! would train to garbage (or to zero samples per ray) is refused before
//! any step, in one line naming the file and the field:
//!
//! * image paths stay inside the dataset folder (no absolute path, no
//!   `..`, no symbolic link out of it) unless the user allows it;
//! * intrinsics: focal lengths giving a field of view between
//!   [`MIN_FOV_DEGREES`] and [`MAX_FOV_DEGREES`], square-ish pixels
//!   (`fx / fy` within [`MAX_PIXEL_ASPECT`]), the principal point inside
//!   the image;
//! * distortion: the radial (or fisheye) model is monotonic over the
//!   image (so it has one inverse), a fisheye image stays within
//!   [`MAX_FISHEYE_THETA`] of its axis, and the kernel's fixed-point
//!   undistortion (`yamata_reference::ray_march::undistort` and
//!   `fisheye_direction`, the same iteration count) lands within
//!   [`UNDISTORT_TOLERANCE_PX`] of every border pixel;
//! * the scene box: `scale` positive, the box at most [`MAX_BOX_TO_RIG`]
//!   times the spread of the cameras, and every camera
//!   sees the box (some ray of a grid over its image hits it), from no
//!   farther than [`MAX_CAMERA_DISTANCE`] box diagonals.

use std::path::{Component, Path, PathBuf};

use yamata_reference::ray_march::{distort, fisheye_direction, fisheye_distort, fisheye_radius, undistort};

use super::{field_err, Camera, Dataset, DatasetError, Distortion, Result};
use crate::march::SceneBox;

pub const MIN_FOV_DEGREES: f64 = 0.5;
pub const MAX_FOV_DEGREES: f64 = 179.0;
pub const MAX_PIXEL_ASPECT: f64 = 5.0;
/// The widest angle off the optical axis a fisheye image may reach (a
/// full sphere; the ray kernel's sine and cosine polynomials are exact to
/// 4e-9 up to here).
pub const MAX_FISHEYE_THETA: f64 = std::f64::consts::PI;
/// Undistortion residual allowed at the image border, in pixels.
pub const UNDISTORT_TOLERANCE_PX: f64 = 0.1;
/// Cameras farther than this many box diagonals from the box are a
/// wrong `scale` or `offset`, not a capture.
pub const MAX_CAMERA_DISTANCE: f64 = 1000.0;
/// The box's diagonal may be at most this many times the largest distance
/// between two cameras (instant-ngp's largest box, `aabb_scale` 128, is
/// about 50 times a ring of cameras of radius 4).
pub const MAX_BOX_TO_RIG: f64 = 1000.0;
/// Rays per image side of the visibility test.
const VISIBILITY_GRID: u32 = 9;

/// `rel` (a frame's `file_path`) resolved against `dir`, refused when it
/// leaves the dataset folder and `allow_outside` is false.
pub(crate) fn image_path(file: &Path, field: &str, dir: &Path, rel: &str, allow_outside: bool) -> Result<PathBuf> {
    let p = Path::new(rel);
    if allow_outside {
        return Ok(dir.join(p));
    }
    if p.is_absolute() || p.components().any(|c| matches!(c, Component::ParentDir | Component::RootDir | Component::Prefix(_))) {
        return Err(field_err(
            file,
            field,
            format!("`{rel}` leaves the dataset folder (an absolute path or `..`); pass --allow-outside-paths to read it"),
        ));
    }
    let path = dir.join(p);
    // A symbolic link inside the folder may still point out of it. A path
    // that does not resolve is left to the image loader's error.
    if let (Ok(real), Ok(root)) = (std::fs::canonicalize(&path), std::fs::canonicalize(dir)) {
        if !real.starts_with(&root) {
            return Err(field_err(
                file,
                field,
                format!("`{rel}` resolves to {}, outside the dataset folder {}; pass --allow-outside-paths to read it", real.display(), root.display()),
            ));
        }
    }
    Ok(path)
}

/// Intrinsics of a `width x height` image; `fields` names the file's
/// fields for `[fx, fy, cx, cy]`.
pub(crate) fn intrinsics(file: &Path, fields: [&str; 4], [fx, fy, cx, cy]: [f32; 4], width: u32, height: u32) -> Result<()> {
    let (w, h) = (f64::from(width), f64::from(height));
    for (field, f, side) in [(fields[0], f64::from(fx), w), (fields[1], f64::from(fy), h)] {
        if !(f > 0.0) {
            return Err(field_err(file, field, format!("{f} is not a positive focal length")));
        }
        let fov = 2.0 * (0.5 * side / f).atan().to_degrees();
        if !(MIN_FOV_DEGREES..=MAX_FOV_DEGREES).contains(&fov) {
            return Err(field_err(
                file,
                field,
                format!("{f} px gives a {fov:.3} degree field of view over {side} px, outside [{MIN_FOV_DEGREES}, {MAX_FOV_DEGREES}]"),
            ));
        }
    }
    let aspect = f64::from(fx) / f64::from(fy);
    if !(1.0 / MAX_PIXEL_ASPECT..=MAX_PIXEL_ASPECT).contains(&aspect) {
        return Err(field_err(file, fields[1], format!("fx / fy = {aspect:.3}: pixels that far from square are a unit mix-up")));
    }
    for (field, c, side) in [(fields[2], f64::from(cx), w), (fields[3], f64::from(cy), h)] {
        if !(0.0..=side).contains(&c) {
            return Err(field_err(file, field, format!("principal point {c} is outside the image (0 to {side} px)")));
        }
    }
    Ok(())
}

/// The distortion `d` of a camera with intrinsics `[fx, fy, cx, cy]` over
/// a `width x height` image (see the module docs). `field` names the
/// first distortion field of the file.
pub(crate) fn distortion(file: &Path, field: &str, d: Distortion, [fx, fy, cx, cy]: [f32; 4], width: u32, height: u32) -> Result<()> {
    if d == Distortion::NONE {
        return Ok(());
    }
    let k = d.coefficients().map(f64::from);
    if k.iter().any(|v| !v.is_finite()) {
        return Err(field_err(file, field, format!("{}: a coefficient is not finite", d.describe())));
    }
    let [fx, fy, cx, cy] = [fx, fy, cx, cy].map(f64::from);
    let (w, h) = (f64::from(width), f64::from(height));
    let normalised = |px: f64, py: f64| [(px - cx) / fx, (py - cy) / fy];
    // The farthest normalised radius any pixel has (a corner).
    let r_max = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
        .iter()
        .map(|&(x, y)| {
            let [u, v] = normalised(x, y);
            (u * u + v * v).sqrt()
        })
        .fold(0.0, f64::max);
    let fisheye = d.is_fisheye();
    if fisheye {
        fisheye_reach(file, field, &d, k, r_max)?;
    } else {
        // d/dr [r (1 + k1 r^2 + k2 r^4)] = 1 + 3 k1 r^2 + 5 k2 r^4 > 0 on
        // [0, r_max]: the radial map folds over otherwise and two radii
        // image to one.
        for i in 0..=256 {
            let r = r_max * f64::from(i) / 256.0;
            let slope = 1.0 + 3.0 * k[0] * r * r + 5.0 * k[1] * r.powi(4);
            if slope <= 0.0 {
                return Err(field_err(
                    file,
                    field,
                    format!("{}: the radial distortion folds over at radius {r:.3} (inside the image's {r_max:.3}): it has no single inverse", d.describe()),
                ));
            }
        }
    }
    // The kernel's undistortion at border and interior pixels, distorted
    // back: the residual is how far from its pixel the ray starts.
    let steps = 16u32;
    for i in 0..=steps {
        for j in 0..=steps {
            let (px, py) = (w * f64::from(i) / f64::from(steps), h * f64::from(j) / f64::from(steps));
            let observed = normalised(px, py);
            let back = if fisheye { fisheye_distort(fisheye_direction(observed, k), k) } else { distort(undistort(observed, k), k) };
            let err_px = ((back[0] - observed[0]) * fx).hypot((back[1] - observed[1]) * fy);
            if !(err_px <= UNDISTORT_TOLERANCE_PX) {
                return Err(field_err(
                    file,
                    field,
                    format!(
                        "{}: undistortion does not converge at pixel ({px:.0}, {py:.0}) (off by {err_px:.3} px after the kernel's iterations)",
                        d.describe()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The fisheye's theta_d(theta) = theta (1 + k1 theta^2 + ... + k4 theta^8)
/// must rise from the centre until it reaches the image's farthest
/// distorted radius `r_max` (else two angles image to one radius), and
/// reach it before theta = [`MAX_FISHEYE_THETA`].
fn fisheye_reach(file: &Path, field: &str, d: &Distortion, k: [f64; 4], r_max: f64) -> Result<()> {
    let steps = 4096;
    for i in 0..=steps {
        let theta = MAX_FISHEYE_THETA * f64::from(i) / f64::from(steps);
        let theta_d = fisheye_radius(theta, k);
        if theta_d >= r_max {
            return Ok(());
        }
        let t = theta * theta;
        let slope = 1.0 + t * (3.0 * k[0] + t * (5.0 * k[1] + t * (7.0 * k[2] + t * 9.0 * k[3])));
        if slope <= 0.0 {
            return Err(field_err(
                file,
                field,
                format!(
                    "{}: the fisheye's radius stops growing {:.1} degrees off the axis (radius {theta_d:.3}, inside the image's {r_max:.3}): it has no single inverse",
                    d.describe(),
                    theta.to_degrees()
                ),
            ));
        }
    }
    Err(field_err(
        file,
        field,
        format!("{}: the image's corners would lie more than 180 degrees off the optical axis (radius {r_max:.3}): check fl_x / fl_y and the coefficients", d.describe()),
    ))
}

/// Whether the ray `o + t d`, t > 0, meets the box.
fn hits(b: &SceneBox, o: [f64; 3], d: [f64; 3]) -> bool {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        let (lo, hi) = (f64::from(b.min[a]), f64::from(b.max[a]));
        if d[a].abs() < 1e-12 {
            if o[a] < lo || o[a] > hi {
                return false;
            }
            continue;
        }
        let (mut near, mut far) = ((lo - o[a]) / d[a], (hi - o[a]) / d[a]);
        if near > far {
            std::mem::swap(&mut near, &mut far);
        }
        t0 = t0.max(near);
        t1 = t1.min(far);
    }
    t0 <= t1
}

/// Whether some ray of a grid over `cam`'s image meets the box (the
/// camera model of `kernels/ray_march.wgsl`, lens included).
fn sees(b: &SceneBox, cam: &Camera, width: u32, height: u32) -> bool {
    let o = cam.c2w.map(|row| f64::from(row[3]));
    let n = VISIBILITY_GRID;
    (0..n * n).any(|i| {
        let px = f64::from(width) * (f64::from(i % n) + 0.5) / f64::from(n);
        let py = f64::from(height) * (f64::from(i / n) + 0.5) / f64::from(n);
        let d_cam = cam.ray_direction(px, py);
        let d = cam.c2w.map(|row| (0..3).map(|a| f64::from(row[a]) * d_cam[a]).sum::<f64>());
        hits(b, o, d)
    })
}

/// `scale` and the cameras against the scene box; `pose_field(i)` names
/// camera `i`'s pose field.
pub(crate) fn scene(file: &Path, ds: &Dataset, pose_field: impl Fn(usize) -> String) -> Result<()> {
    if !(ds.scale > 0.0 && ds.scale.is_finite()) {
        return Err(field_err(file, "scale", format!("{} is not positive: it sizes the scene box", ds.scale)));
    }
    let b = SceneBox::of_dataset(ds);
    if !(b.min.iter().chain(&b.max).all(|v| v.is_finite())) {
        return Err(field_err(file, "scale", format!("{} with aabb_scale {} gives a box of infinite size", ds.scale, ds.aabb_scale)));
    }
    let diagonal = f64::from(b.diagonal());
    let centre = [0, 1, 2].map(|a| 0.5 * f64::from(b.min[a] + b.max[a]));
    // A box far larger than the rig that photographed it (a `scale` many
    // times too small) spreads the march's steps over nothing.
    let position = |c: &Camera| [0, 1, 2].map(|a| f64::from(c.c2w[a][3]));
    let spread = ds
        .cameras
        .iter()
        .enumerate()
        .flat_map(|(i, a)| ds.cameras[i + 1..].iter().map(move |b| (position(a), position(b))))
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    if spread > 0.0 && diagonal > MAX_BOX_TO_RIG * spread {
        return Err(field_err(
            file,
            "scale",
            format!(
                "{}: the scene box is {:.0} times the spread of the cameras (at most {MAX_BOX_TO_RIG}): the scale is far too small",
                ds.scale,
                diagonal / spread
            ),
        ));
    }
    for (i, cam) in ds.cameras.iter().enumerate() {
        let o = cam.c2w.map(|row| f64::from(row[3]));
        let distance = (0..3).map(|a| (o[a] - centre[a]).powi(2)).sum::<f64>().sqrt();
        if distance > MAX_CAMERA_DISTANCE * diagonal {
            return Err(field_err(
                file,
                &pose_field(i),
                format!(
                    "the camera is {:.0} scene-box diagonals from the box (at most {MAX_CAMERA_DISTANCE}): check `scale` ({}) and `offset`",
                    distance / diagonal,
                    ds.scale
                ),
            ));
        }
        if !sees(&b, cam, ds.width, ds.height) {
            return Err(DatasetError::Field {
                file: file.to_path_buf(),
                field: pose_field(i),
                msg: format!(
                    "the camera at ({:.3}, {:.3}, {:.3}) sees none of the scene box {:?} to {:?}: no ray would reach the scene (check `scale`, `offset` and the pose convention)",
                    o[0], o[1], o[2], b.min, b.max
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_unit() -> SceneBox {
        SceneBox { min: [-1.0; 3], max: [1.0; 3] }
    }

    #[test]
    fn rays_hit_the_box_only_in_front() {
        let b = box_unit();
        assert!(hits(&b, [0.0, 0.0, 5.0], [0.0, 0.0, -1.0]));
        assert!(!hits(&b, [0.0, 0.0, 5.0], [0.0, 0.0, 1.0]), "behind the camera");
        assert!(hits(&b, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]), "from inside");
        assert!(!hits(&b, [0.0, 3.0, 5.0], [0.0, 0.0, -1.0]), "parallel and beside");
    }

    #[test]
    fn the_kernels_undistortion_is_accepted_where_it_converges_and_refused_where_it_does_not() {
        let file = Path::new("transforms.json");
        let k = [500.0, 500.0, 320.0, 240.0];
        let mild = Distortion::RadialTangential { k1: -0.1, k2: 0.01, p1: 0.001, p2: -0.001 };
        assert!(distortion(file, "k1", mild, k, 640, 480).is_ok());
        let folds = Distortion::radial(-2.0, 0.0);
        let e = distortion(file, "k1", folds, k, 640, 480).unwrap_err().to_string();
        assert!(e.contains("folds over") && e.contains("transforms.json") && e.contains("`k1`"), "{e}");
        let diverges = Distortion::radial(3.0, 5.0);
        let e = distortion(file, "k1", diverges, k, 640, 480).unwrap_err().to_string();
        assert!(e.contains("does not converge"), "{e}");
    }

    #[test]
    fn a_fisheye_is_accepted_out_past_90_degrees_and_refused_where_it_folds_or_wraps() {
        let file = Path::new("cameras.txt");
        // 640x480 at fx 250: the corners are 1.6 rad (92 degrees) off the axis.
        let k = [250.0, 250.0, 320.0, 240.0];
        let gopro = Distortion::Fisheye { k1: 0.05, k2: -0.01, k3: 0.004, k4: -0.0005 };
        assert!(distortion(file, "camera 1", gopro, k, 640, 480).is_ok());
        let equidistant = Distortion::Fisheye { k1: 0.0, k2: 0.0, k3: 0.0, k4: 0.0 };
        assert!(distortion(file, "camera 1", equidistant, k, 640, 480).is_ok(), "an undistorted fisheye is still a fisheye");
        let folds = Distortion::Fisheye { k1: -0.5, k2: 0.0, k3: 0.0, k4: 0.0 };
        let e = distortion(file, "camera 1", folds, k, 640, 480).unwrap_err().to_string();
        assert!(e.contains("stops growing") && e.contains("cameras.txt") && e.contains("`camera 1`"), "{e}");
        let wraps = distortion(file, "camera 1", equidistant, [100.0, 100.0, 320.0, 240.0], 640, 480).unwrap_err().to_string();
        assert!(wraps.contains("more than 180 degrees"), "{wraps}");
        let diverges = Distortion::Fisheye { k1: 0.6, k2: 0.3, k3: 0.0, k4: 0.0 };
        let e = distortion(file, "camera 1", diverges, k, 640, 480).unwrap_err().to_string();
        assert!(e.contains("does not converge") && e.contains("fisheye k1 0.6"), "{e}");
    }

    #[test]
    fn intrinsics_outside_physical_ranges_name_the_field() {
        let file = Path::new("t.json");
        let f = ["fl_x", "fl_y", "cx", "cy"];
        assert!(intrinsics(file, f, [500.0, 500.0, 320.0, 240.0], 640, 480).is_ok());
        for (k, field) in [([0.01, 500.0, 320.0, 240.0], "fl_x"), ([5e6, 5e6, 320.0, 240.0], "fl_x"), ([500.0, 50.0, 320.0, 240.0], "fl_y"), ([500.0, 500.0, 900.0, 240.0], "cx"), ([500.0, 500.0, 320.0, -1.0], "cy")] {
            let e = intrinsics(file, f, k, 640, 480).unwrap_err().to_string();
            assert!(e.contains(&format!("`{field}`")), "{k:?}: {e}");
        }
    }

    #[test]
    fn paths_out_of_the_dataset_folder_are_refused_unless_allowed() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("transforms.json");
        let f = "frames[0].file_path";
        assert!(image_path(&file, f, dir.path(), "./images/a.png", false).is_ok());
        for bad in ["../a.png", "/etc/passwd", "images/../../a.png"] {
            let e = image_path(&file, f, dir.path(), bad, false).unwrap_err().to_string();
            assert!(e.contains("leaves the dataset folder") && e.contains(f), "{bad}: {e}");
            assert!(image_path(&file, f, dir.path(), bad, true).is_ok());
        }
        #[cfg(unix)]
        {
            let outside = tempfile::tempdir().unwrap();
            std::fs::write(outside.path().join("x.png"), b"x").unwrap();
            std::os::unix::fs::symlink(outside.path().join("x.png"), dir.path().join("link.png")).unwrap();
            let e = image_path(&file, f, dir.path(), "link.png", false).unwrap_err().to_string();
            assert!(e.contains("outside the dataset folder"), "{e}");
        }
    }
}
