//! Cameras to render a trained field from: an orbit around the scene,
//! cameras scaled to another image size, and rendering a camera path to
//! PNG frames (and a GIF; [`video`] makes MP4s).

use std::path::Path;

use super::{video, Result, RunError};
use crate::dataset::{self, Dataset};
use crate::eval;
use crate::field::Field;
use crate::march::Views;

/// `n` cameras on a circle around the scene: centered on the box, at the
/// training cameras' mean distance and elevation, around their mean up
/// vector (+z for NeRF-synthetic), with the first training camera's
/// intrinsics and image size.
pub fn orbit_cameras(train: &Dataset, scene: &crate::march::SceneBox, n: usize) -> Vec<dataset::Camera> {
    use glam::Vec3;
    let center = Vec3::from(scene.min).lerp(Vec3::from(scene.max), 0.5);
    let count = train.cameras.len().max(1) as f32;
    let mut up = Vec3::ZERO;
    let mut radius = 0.0;
    let mut height = 0.0;
    let pos = |c: &dataset::Camera| Vec3::new(c.c2w[0][3], c.c2w[1][3], c.c2w[2][3]);
    for c in &train.cameras {
        up += Vec3::new(c.c2w[0][1], c.c2w[1][1], c.c2w[2][1]);
    }
    let up = up.try_normalize().unwrap_or(Vec3::Z);
    for c in &train.cameras {
        let d = pos(c) - center;
        height += d.dot(up) / count;
        radius += (d - d.dot(up) * up).length() / count;
    }
    // A basis of the orbit's plane.
    let a = up.any_orthonormal_vector();
    let b = up.cross(a);
    let template = train.cameras.first().copied();
    (0..n)
        .map(|i| {
            let phi = std::f32::consts::TAU * i as f32 / n.max(1) as f32;
            let eye = center + up * height + (a * phi.cos() + b * phi.sin()) * radius;
            // OpenGL camera: looks down -z, so z points from the center to the eye.
            let z = (eye - center).try_normalize().unwrap_or(Vec3::Z);
            let x = up.cross(z).try_normalize().unwrap_or(a);
            let y = z.cross(x);
            let c2w = [[x.x, y.x, z.x, eye.x], [x.y, y.y, z.y, eye.y], [x.z, y.z, z.z, eye.z]];
            match template {
                Some(t) => dataset::Camera { c2w, ..t },
                None => dataset::Camera {
                    c2w,
                    fx: train.width as f32,
                    fy: train.width as f32,
                    cx: train.width as f32 * 0.5,
                    cy: train.height as f32 * 0.5,
                    distortion: dataset::Distortion::default(),
                },
            }
        })
        .collect()
}

/// The same camera for an image `s` times the size (intrinsics scaled).
pub fn scaled_camera(c: &dataset::Camera, s: f32) -> dataset::Camera {
    dataset::Camera { fx: c.fx * s, fy: c.fy * s, cx: c.cx * s, cy: c.cy * s, ..*c }
}

/// Render `cameras` (`width x height`) to `dir/frame_NNNN.png` and
/// `dir/GIF_NAME`; returns the frames' mean samples per ray.
pub fn render_path(
    field: &Field,
    cameras: &[dataset::Camera],
    width: u32,
    height: u32,
    background: [f32; 3],
    dir: &Path,
    gif_name: &str,
) -> Result<f64> {
    let spr = render_frames(field, cameras, width, height, background, dir, &mut |_, _| {})?;
    video::gif_from_frames(dir, &dir.join(gif_name), cameras.len(), width, height, 80)?;
    Ok(spr)
}

/// Render `cameras` (`width x height`, each with its own intrinsics) to
/// `dir/frame_0000.png` ... ([`video::frame_name`]), calling
/// `on_frame(done, total)` before the first frame and after each (for a
/// progress bar); returns the frames' mean samples per ray. Each frame is
/// on disk before the next is rendered, so an interrupted render keeps
/// what it did.
pub fn render_frames(
    field: &Field,
    cameras: &[dataset::Camera],
    width: u32,
    height: u32,
    background: [f32; 3],
    dir: &Path,
    on_frame: &mut dyn FnMut(usize, usize),
) -> Result<f64> {
    if cameras.is_empty() {
        return Err(RunError::Invalid("a camera path needs at least one frame".into()));
    }
    std::fs::create_dir_all(dir).map_err(|e| RunError::File { path: dir.into(), msg: e.to_string() })?;
    let (mut rays, mut samples) = (0u64, 0u64);
    on_frame(0, cameras.len());
    for (i, camera) in cameras.iter().enumerate() {
        // One camera's views at a time: views of every camera hold a
        // pixel buffer per frame (gigabytes for a long HD path).
        let views = Views::cameras_only(field.device.as_ref(), std::slice::from_ref(camera), width, height)?;
        let r = field.render_image(&views, 0, background, true)?;
        eval::save_png(&dir.join(video::frame_name(i)), width, height, &r.rgb)?;
        rays += r.rays() as u64;
        samples += r.samples;
        on_frame(i + 1, cameras.len());
    }
    Ok(samples as f64 / rays.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::march::SceneBox;

    #[test]
    fn orbit_cameras_circle_the_box_and_look_at_its_center() {
        let scene = SceneBox { min: [-1.0; 3], max: [1.0; 3] };
        let mut ds = Dataset { width: 8, height: 8, images: Vec::new(), cameras: Vec::new(), aabb_scale: 1.0, scale: 1.0, offset: [0.0; 3] };
        // Training cameras at height 1 over the xy plane, radius 3, +z up.
        for eye in [[3.0f32, 0.0, 1.0], [-3.0, 0.0, 1.0]] {
            let c = orbit_like(eye);
            ds.cameras.push(c);
        }
        let cams = orbit_cameras(&ds, &scene, 4);
        assert_eq!(cams.len(), 4);
        for c in &cams {
            let eye = glam::Vec3::new(c.c2w[0][3], c.c2w[1][3], c.c2w[2][3]);
            assert!((eye.z - 1.0).abs() < 1e-4, "{eye}");
            assert!(((eye.x * eye.x + eye.y * eye.y).sqrt() - 3.0).abs() < 1e-4, "{eye}");
            // The view direction (-z column) points at the center.
            let forward = -glam::Vec3::new(c.c2w[0][2], c.c2w[1][2], c.c2w[2][2]);
            assert!(forward.dot((-eye).normalize()) > 0.9999);
            assert_eq!((c.fx, c.cx), (8.0, 4.0), "the first training camera's intrinsics");
        }
        let half = scaled_camera(&cams[0], 0.5);
        assert_eq!((half.fx, half.cx, half.c2w), (4.0, 2.0, cams[0].c2w));
    }

    fn orbit_like(eye: [f32; 3]) -> dataset::Camera {
        use glam::Vec3;
        let e = Vec3::from(eye);
        let z = e.normalize();
        let x = Vec3::Z.cross(z).normalize();
        let y = z.cross(x);
        dataset::Camera {
            c2w: [[x.x, y.x, z.x, e.x], [x.y, y.y, z.y, e.y], [x.z, y.z, z.z, e.z]],
            fx: 8.0,
            fy: 8.0,
            cx: 4.0,
            cy: 4.0,
            distortion: dataset::Distortion::default(),
        }
    }
}
