//! A look at a mesh without a viewer: a z-buffered rasterisation of its
//! triangles through a dataset camera, vertex colours interpolated across
//! each triangle and lit by a headlight, `c (0.35 + 0.65 |n . v|)`, so
//! that a headless machine can still show what `export mesh` made.

use super::marching_cubes::Mesh;
use crate::dataset::Camera;

/// The mesh seen by `camera` (`width x height`), straight RGB in [0, 1]
/// row-major, top row first, on `background`. The projection inverts the
/// ray generator's pinhole (`kernels/ray_march.wgsl`):
/// `d_cam = ((px - cx) / fx, -(py - cy) / fy, -1)`, `d = R d_cam`.
pub fn render(mesh: &Mesh, camera: &Camera, width: u32, height: u32, background: [f32; 3]) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let mut rgb: Vec<f32> = (0..w * h).flat_map(|_| background).collect();
    let mut depth = vec![f32::INFINITY; w * h];
    let m = camera.c2w;
    let eye = [m[0][3], m[1][3], m[2][3]];
    // Camera space: p_cam = R^T (p - eye); the camera looks down -z.
    let to_camera = |p: [f32; 3]| {
        let d = [p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]];
        [0, 1, 2].map(|c| (0..3).map(|r| m[r][c] * d[r]).sum::<f32>())
    };
    let projected: Vec<Option<[f32; 3]>> = mesh
        .positions
        .iter()
        .map(|&p| {
            let q = to_camera(p);
            let z = -q[2];
            (z > 1e-6).then(|| [camera.cx + camera.fx * q[0] / z, camera.cy - camera.fy * q[1] / z, z])
        })
        .collect();
    let shade = |i: usize| -> [f32; 3] {
        let p = mesh.positions[i];
        let v = [eye[0] - p[0], eye[1] - p[1], eye[2] - p[2]];
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
        let n = mesh.normals[i];
        let lambert = ((n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) / len).abs();
        let c = mesh.colors.get(i).copied().unwrap_or([200; 3]);
        c.map(|x| f32::from(x) / 255.0 * (0.35 + 0.65 * lambert))
    };
    for t in &mesh.triangles {
        let [Some(a), Some(b), Some(c)] = t.map(|i| projected[i as usize]) else { continue };
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let colors = t.map(|i| shade(i as usize));
        let x0 = a[0].min(b[0]).min(c[0]).floor().max(0.0) as usize;
        let x1 = (a[0].max(b[0]).max(c[0]).ceil() as isize).clamp(0, w as isize) as usize;
        let y0 = a[1].min(b[1]).min(c[1]).floor().max(0.0) as usize;
        let y1 = (a[1].max(b[1]).max(c[1]).ceil() as isize).clamp(0, h as isize) as usize;
        for y in y0..y1 {
            for x in x0..x1 {
                // Barycentric coordinates of the pixel centre.
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let wa = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                let wb = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                let wc = 1.0 - wa - wb;
                if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                    continue;
                }
                // Perspective-correct depth: 1/z is linear in the image.
                let z = 1.0 / (wa / a[2] + wb / b[2] + wc / c[2]);
                let k = x + w * y;
                if z < depth[k] {
                    depth[k] = z;
                    for ch in 0..3 {
                        rgb[3 * k + ch] = wa * colors[0][ch] + wb * colors[1][ch] + wc * colors[2][ch];
                    }
                }
            }
        }
    }
    rgb
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Distortion;

    #[test]
    fn the_nearer_triangle_covers_the_farther_where_it_projects() {
        // Camera at z = 5 looking down -z (identity rotation), 20x20, 90°.
        let camera = Camera { c2w: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 5.0]], fx: 10.0, fy: 10.0, cx: 10.0, cy: 10.0, distortion: Distortion::default() };
        let square = |z: f32, s: f32, color: [u8; 3]| Mesh {
            positions: vec![[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]],
            normals: vec![[0.0, 0.0, 1.0]; 4],
            colors: vec![color; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let (far, near) = (square(0.0, 4.0, [255, 0, 0]), square(2.0, 1.0, [0, 0, 255]));
        // Both in one mesh, the far one first.
        let mut both = far.clone();
        both.positions.extend(&near.positions);
        both.normals.extend(&near.normals);
        both.colors.extend(&near.colors);
        both.triangles.extend(near.triangles.iter().map(|t| t.map(|i| i + 4)));
        let img = render(&both, &camera, 20, 20, [1.0; 3]);
        let at = |x: usize, y: usize| [0, 1, 2].map(|c| img[3 * (x + 20 * y) + c]);
        // Centre: the near (blue) square, lit at its corners by
        // 0.35 + 0.65 n.v with n.v = 3 / sqrt(11) (corner to eye).
        let lit = |nv: f32| 0.35 + 0.65 * nv;
        let c = at(10, 10);
        assert!(c[0] == 0.0 && c[1] == 0.0 && (c[2] - lit(3.0 / 11f32.sqrt())).abs() < 1e-5, "{c:?}");
        // The near square spans +-1 at distance 3: +-10/3 pixels around the
        // centre; outside it, the far (red) one, n.v = 5 / sqrt(57).
        let c = at(10, 5);
        assert!((c[0] - lit(5.0 / 57f32.sqrt())).abs() < 1e-5 && c[1] == 0.0 && c[2] == 0.0, "{c:?}");
        // The far square spans +-4 at distance 5: +-8 pixels; beyond, background.
        assert_eq!(at(0, 0), [1.0; 3]);
        // Top of the image is +y: a triangle only at +y shows in the top rows.
        let top = Mesh { positions: vec![[-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 4.0, 0.0]], normals: vec![[0.0, 0.0, 1.0]; 3], colors: vec![[0, 255, 0]; 3], triangles: vec![[0, 1, 2]] };
        let img = render(&top, &camera, 20, 20, [1.0; 3]);
        let c = [0, 1, 2].map(|c| img[3 * (10 + 20 * 5) + c]);
        assert!(c[0] == 0.0 && c[1] > 0.5 && c[2] == 0.0, "{c:?}");
        assert_eq!([0, 1, 2].map(|c| img[3 * (10 + 20 * 15) + c]), [1.0; 3]);
    }
}
