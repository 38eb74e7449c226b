//! Mesh and point-cloud files: binary little-endian PLY (Turk 1994; the
//! layout MeshLab, Blender and Open3D read, with `red green blue` as uchar
//! vertex properties) and Wavefront OBJ with the common `v x y z r g b`
//! vertex-colour extension. Written atomically, like every output.

use std::fmt::Write as _;
use std::path::Path;

use super::marching_cubes::Mesh;
use crate::io::{write_atomic, WriteError};

/// Points with a colour each (a point cloud).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
}

fn header(comment: &str, vertices: usize, normals: bool, faces: Option<usize>) -> String {
    let mut h = String::from("ply\nformat binary_little_endian 1.0\n");
    let _ = writeln!(h, "comment {comment}");
    let _ = writeln!(h, "element vertex {vertices}");
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if normals {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    if let Some(f) = faces {
        let _ = writeln!(h, "element face {f}");
        h.push_str("property list uchar int vertex_indices\n");
    }
    h.push_str("end_header\n");
    h
}

/// The mesh as binary PLY: positions, normals, colours, triangles.
pub fn mesh_ply(mesh: &Mesh, comment: &str) -> Vec<u8> {
    let mut out = header(comment, mesh.positions.len(), true, Some(mesh.triangles.len())).into_bytes();
    out.reserve(27 * mesh.positions.len() + 13 * mesh.triangles.len());
    for i in 0..mesh.positions.len() {
        for v in mesh.positions[i].iter().chain(&mesh.normals[i]) {
            out.extend(v.to_le_bytes());
        }
        out.extend(mesh.colors.get(i).copied().unwrap_or([255; 3]));
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            // PLY's `int`; vertex counts stay far below 2^31.
            out.extend((*i as i32).to_le_bytes());
        }
    }
    out
}

/// The mesh as OBJ: `v x y z r g b` (colours in [0, 1]), `vn`, and
/// 1-based `f a//a b//b c//c`.
pub fn mesh_obj(mesh: &Mesh, comment: &str) -> Vec<u8> {
    let mut s = format!("# {comment}\n");
    for i in 0..mesh.positions.len() {
        let [x, y, z] = mesh.positions[i];
        let c = mesh.colors.get(i).copied().unwrap_or([255; 3]).map(|v| f32::from(v) / 255.0);
        let _ = writeln!(s, "v {x} {y} {z} {:.4} {:.4} {:.4}", c[0], c[1], c[2]);
    }
    for [x, y, z] in &mesh.normals {
        let _ = writeln!(s, "vn {x} {y} {z}");
    }
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i + 1);
        let _ = writeln!(s, "f {a}//{a} {b}//{b} {c}//{c}");
    }
    s.into_bytes()
}

/// The points as binary PLY: positions and colours.
pub fn points_ply(points: &PointCloud, comment: &str) -> Vec<u8> {
    let mut out = header(comment, points.positions.len(), false, None).into_bytes();
    for (p, c) in points.positions.iter().zip(&points.colors) {
        for v in p {
            out.extend(v.to_le_bytes());
        }
        out.extend(c);
    }
    out
}

/// Write `bytes` to `path` atomically.
pub fn save(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_atomic(path, bytes)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A minimal reader of what [`mesh_ply`] / [`points_ply`] write, as a
    /// viewer would parse it: the header's counts and properties, then the
    /// records.
    /// Positions, colours, triangles.
    type Records = (Vec<[f32; 3]>, Vec<[u8; 3]>, Vec<[u32; 3]>);

    pub(crate) fn read_ply(bytes: &[u8]) -> Records {
        let end = b"end_header\n";
        let at = bytes.windows(end.len()).position(|w| w == end).expect("a PLY header") + end.len();
        let head = std::str::from_utf8(&bytes[..at]).expect("an ASCII header");
        let count = |name: &str| -> usize {
            head.lines()
                .find_map(|l| l.strip_prefix(&format!("element {name} ")))
                .map_or(0, |n| n.parse().expect("a count"))
        };
        let floats = head.lines().filter(|l| l.starts_with("property float")).count();
        let (nv, nf) = (count("vertex"), count("face"));
        let mut r = &bytes[at..];
        let mut take = |n: usize| {
            let (a, b) = r.split_at(n);
            r = b;
            a.to_vec()
        };
        let (mut pos, mut col, mut tri) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..nv {
            let f: Vec<f32> = take(4 * floats).chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            pos.push([f[0], f[1], f[2]]);
            let c = take(3);
            col.push([c[0], c[1], c[2]]);
        }
        for _ in 0..nf {
            assert_eq!(take(1)[0], 3);
            let i: Vec<u32> = take(12).chunks(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as u32).collect();
            tri.push([i[0], i[1], i[2]]);
        }
        assert!(r.is_empty(), "{} bytes after the last record", r.len());
        (pos, col, tri)
    }

    #[test]
    fn ply_and_obj_carry_every_vertex_and_triangle() {
        let mesh = Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255]],
            triangles: vec![[0, 1, 2]],
        };
        let (p, c, t) = read_ply(&mesh_ply(&mesh, "test"));
        assert_eq!((p, c, t), (mesh.positions.clone(), mesh.colors.clone(), mesh.triangles.clone()));
        let obj = String::from_utf8(mesh_obj(&mesh, "test")).unwrap();
        assert!(obj.contains("v 0 1 0.5 0.0000 0.0000 1.0000\n"), "{obj}");
        assert!(obj.contains("f 1//1 2//2 3//3\n"), "{obj}");
        let cloud = PointCloud { positions: mesh.positions.clone(), colors: mesh.colors.clone() };
        let (p, c, t) = read_ply(&points_ply(&cloud, "points"));
        assert_eq!((p, c), (cloud.positions, cloud.colors));
        assert!(t.is_empty());
    }
}
