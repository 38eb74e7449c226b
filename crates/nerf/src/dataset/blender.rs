//! NeRF-synthetic / Blender: `<dir>/transforms_<split>.json`.

use std::path::Path;

use super::json::{self, BlenderJson};
use super::*;

/// Loads one split of a NeRF-synthetic scene. `fx = fy = 0.5 * w / tan(0.5 *
/// camera_angle_x)`, principal point at the image center; `file_path` gets
/// `.png` appended (unless it already ends in `.png`) and is resolved
/// relative to `dir`.
pub fn load_blender(dir: &Path, split: Split, opts: LoadOptions) -> Result<Dataset> {
    let file = dir.join(format!("transforms_{}.json", split.name()));
    let file = file.as_path();
    let json: BlenderJson = json::read(file)?;
    let angle = json.camera_angle_x.0;
    if !(angle > 0.0 && angle < std::f32::consts::PI) {
        return Err(field_err(
            file,
            "camera_angle_x",
            format!("{angle} is not in (0, pi)"),
        ));
    }
    let frames = non_empty(file, &json.frames)?;
    let mut images = Vec::with_capacity(frames.len());
    let mut poses = Vec::with_capacity(frames.len());
    let mut fields = Vec::with_capacity(frames.len());
    for (i, frame) in frames.iter().enumerate() {
        let (fp_field, rel, pose) = (file_path_field(i), frame.file_path.as_str(), frame.transform_matrix.0);
        let rel = if rel.to_ascii_lowercase().ends_with(".png") { rel.to_string() } else { format!("{rel}.png") };
        let path = validate::image_path(file, &fp_field, dir, &rel, opts.allow_outside_paths)?;
        images.push(load_image(file, &fp_field, &path)?);
        poses.push(pose);
        fields.push(fp_field);
    }
    let (full_w, full_h) = check_sizes(file, &images, &fields)?;
    warn_if_deep(file, &images);
    let f_full = 0.5 * full_w as f32 / (0.5 * angle).tan();
    validate::intrinsics(
        file,
        ["camera_angle_x", "camera_angle_x", "camera_angle_x", "camera_angle_x"],
        [f_full, f_full, 0.5 * full_w as f32, 0.5 * full_h as f32],
        full_w,
        full_h,
    )?;
    let n = opts.downscale.max(1);
    if n > 1 {
        images = images
            .into_iter()
            .zip(&fields)
            .map(|(img, field)| downscale_image(file, field, img, n))
            .collect::<Result<_>>()?;
    }
    let (width, height) = (images[0].width, images[0].height);
    // Focal length from the full-resolution width, then scaled like the image.
    let f = 0.5 * full_w as f32 / (0.5 * angle).tan() / n as f32;
    let cameras = poses
        .into_iter()
        .map(|c2w| Camera {
            c2w,
            fx: f,
            fy: f,
            cx: width as f32 * 0.5,
            cy: height as f32 * 0.5,
            distortion: Distortion::default(),
        })
        .collect();
    let ds = Dataset {
        width,
        height,
        images,
        cameras,
        // instant-ngp's defaults for NeRF-synthetic: the box [-1.515, 1.515]^3.
        aabb_scale: 1.0,
        scale: 0.33,
        offset: [0.5; 3],
    };
    validate::scene(file, &ds, |i| format!("frames[{i}].transform_matrix"))?;
    Ok(ds)
}
