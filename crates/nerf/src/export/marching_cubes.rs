//! Marching cubes (Lorensen and Cline 1987) over a scalar lattice, with the
//! ambiguous faces resolved per face so that neighbouring cubes always
//! agree: the mesh of a surface that stays inside the lattice is closed and
//! consistently oriented (every edge shared by exactly two triangles, in
//! opposite directions).
//!
//! Instead of the classic 256-entry triangle table (whose ambiguous cases
//! can leave holes between cubes), each case's polygons are derived from the
//! cube's faces when the table is first used:
//! - a corner is *inside* when its value is >= the iso value;
//! - on each face, walked counter-clockwise as seen from outside the cube,
//!   every run of inside corners is cut off by one segment, from the edge
//!   where the walk leaves the run to the edge where it entered it. A face
//!   with two diagonal inside corners therefore cuts off each corner on its
//!   own (the "separated" resolution); the decision depends on the face's
//!   four values only, so the cube on the other side makes the same one;
//! - every crossed cube edge ends exactly one face segment and starts
//!   exactly one (the two faces that share it walk it in opposite
//!   directions), so the segments form closed loops around the inside
//!   corners; each loop is one polygon, fanned into triangles.
//!
//! A vertex lies on a lattice edge where the linear interpolation of the two
//! end values meets the iso value; its normal is the interpolated central-
//! difference gradient, pointing to lower values (out of the solid).

use std::collections::HashMap;
use std::sync::OnceLock;

/// Values on a regular lattice, x fastest: `values[x + nx (y + ny z)]`,
/// point `(x, y, z)` at `origin + (x, y, z) * spacing`.
#[derive(Clone, Debug)]
pub struct Lattice {
    pub dims: [usize; 3],
    pub origin: [f32; 3],
    pub spacing: [f32; 3],
    pub values: Vec<f32>,
}

impl Lattice {
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    pub fn point(&self, x: usize, y: usize, z: usize) -> [f32; 3] {
        let i = [x, y, z];
        [0, 1, 2].map(|a| self.origin[a] + i[a] as f32 * self.spacing[a])
    }

    /// The value, with NaN read as "nothing here" (-inf) and infinities
    /// bounded, so interpolation stays finite.
    fn value(&self, x: usize, y: usize, z: usize) -> f64 {
        let v = self.values[self.index(x, y, z)];
        if v.is_nan() {
            -1e30
        } else {
            f64::from(v).clamp(-1e30, 1e30)
        }
    }

    /// Central differences (one-sided at the border), per unit length.
    fn gradient(&self, x: usize, y: usize, z: usize) -> [f64; 3] {
        let p = [x, y, z];
        let mut g = [0.0; 3];
        for a in 0..3 {
            let lo = p[a].saturating_sub(1);
            let hi = (p[a] + 1).min(self.dims[a] - 1);
            if hi == lo {
                continue;
            }
            let (mut pl, mut ph) = (p, p);
            pl[a] = lo;
            ph[a] = hi;
            let d = self.value(ph[0], ph[1], ph[2]) - self.value(pl[0], pl[1], pl[2]);
            g[a] = d / ((hi - lo) as f64 * f64::from(self.spacing[a]));
        }
        g
    }
}

/// A triangle mesh: per-vertex positions, unit normals and colours;
/// triangles wound counter-clockwise seen from outside (right-hand normal
/// pointing out of the solid).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Twice the area of triangle `t`, and its (unnormalised) normal.
    pub fn triangle_normal(&self, t: [u32; 3]) -> [f64; 3] {
        let p = t.map(|i| self.positions[i as usize].map(f64::from));
        let (u, v) = ([0, 1, 2].map(|a| p[1][a] - p[0][a]), [0, 1, 2].map(|a| p[2][a] - p[0][a]));
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    }

    pub fn triangle_area(&self, t: [u32; 3]) -> f64 {
        let n = self.triangle_normal(t);
        0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
    }
}

/// The cube's corners: corner `c` is at offset `(c & 1, c >> 1 & 1, c >> 2 & 1)`.
const fn corner_offset(c: usize) -> [usize; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1]
}

/// The 12 cube edges as (lower corner, axis): corner `c` to `c | 1 << axis`.
fn cube_edges() -> [(usize, usize); 12] {
    let mut e = [(0, 0); 12];
    let mut k = 0;
    for axis in 0..3 {
        for c in 0..8 {
            if c >> axis & 1 == 0 {
                e[k] = (c, axis);
                k += 1;
            }
        }
    }
    e
}

/// Index in [`cube_edges`] of the edge between corners `a` and `b`.
fn edge_between(a: usize, b: usize) -> usize {
    let (lo, diff) = (a.min(b), a ^ b);
    let axis = diff.trailing_zeros() as usize;
    cube_edges().iter().position(|&e| e == (lo, axis)).unwrap_or(usize::MAX)
}

/// The six faces' corners, counter-clockwise seen from outside the cube.
fn faces() -> [[usize; 4]; 6] {
    let mut out = [[0; 4]; 6];
    for axis in 0..3 {
        // (u, v, axis) right-handed: counter-clockwise about +axis is
        // (0,0) (1,0) (1,1) (0,1) in (u, v).
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2 {
            let mut q = [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(a, b)| a << u | b << v | side << axis);
            if side == 0 {
                // Seen from -axis the turn is the other way.
                q.reverse();
            }
            out[2 * axis + side] = q;
        }
    }
    out
}

/// The polygons of one case: loops of cube-edge indices, wound so that
/// their right-hand normal points out of the inside corners.
type Case = Vec<Vec<u8>>;

fn case_polygons(case: u8) -> Case {
    let inside = |c: usize| case >> c & 1 == 1;
    // next[e] = the edge the loop goes to from crossed edge e.
    let mut next = [u8::MAX; 12];
    for q in faces() {
        for k in 0..4 {
            let (a, b) = (q[k], q[(k + 1) % 4]);
            // Only where the walk leaves the inside.
            if !inside(a) || inside(b) {
                continue;
            }
            // The walk leaves a run of inside corners on edge (a, b); find
            // where it entered the run, walking back.
            let mut j = k;
            while inside(q[j]) {
                j = (j + 3) % 4;
            }
            let entry = edge_between(q[j], q[(j + 1) % 4]);
            next[edge_between(a, b)] = entry as u8;
        }
    }
    // Follow the loops. Each face segment has the inside on its left seen
    // from outside the cube, so a loop turns counter-clockwise around the
    // inside corners seen from them: its right-hand normal points into the
    // solid. Reversed, it points out (the tests check both).
    let mut seen = [false; 12];
    let mut loops = Vec::new();
    for start in 0..12 {
        if next[start] == u8::MAX || seen[start] {
            continue;
        }
        let mut l = Vec::new();
        let mut e = start;
        while !seen[e] {
            seen[e] = true;
            l.push(e as u8);
            e = next[e] as usize;
        }
        l.reverse();
        loops.push(l);
    }
    loops
}

fn case_table() -> &'static [Case; 256] {
    static TABLE: OnceLock<[Case; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|c| case_polygons(c as u8)))
}

/// The interpolation parameter along an edge is kept in
/// [EDGE_MARGIN, 1 - EDGE_MARGIN]: a corner at exactly the iso value would
/// otherwise put the vertices of its three edges on one point (a triangle
/// of zero area). It moves a vertex by at most 1% of a voxel.
pub const EDGE_MARGIN: f64 = 0.01;

/// The iso-surface `value = iso` of `lattice`, inside where `value >= iso`.
/// Vertices lie on lattice edges (shared between cubes, so the mesh is
/// welded); no vertex comes closer to a lattice point than
/// [`EDGE_MARGIN`] of the edge, so no triangle collapses where a value
/// equals the iso value exactly.
pub fn extract(lattice: &Lattice, iso: f32) -> Mesh {
    let [nx, ny, nz] = lattice.dims;
    let mut mesh = Mesh::default();
    if nx < 2 || ny < 2 || nz < 2 {
        return mesh;
    }
    let iso = f64::from(iso);
    let edges = cube_edges();
    let table = case_table();
    // Vertex of lattice edge (point index, axis) -> mesh vertex.
    let mut vertex_of: HashMap<(usize, usize), u32> = HashMap::new();
    let mut vertex = |mesh: &mut Mesh, p: [usize; 3], axis: usize| -> u32 {
        let key = (lattice.index(p[0], p[1], p[2]), axis);
        if let Some(&v) = vertex_of.get(&key) {
            return v;
        }
        let mut q = p;
        q[axis] += 1;
        let (va, vb) = (lattice.value(p[0], p[1], p[2]), lattice.value(q[0], q[1], q[2]));
        let t = ((iso - va) / (vb - va)).clamp(EDGE_MARGIN, 1.0 - EDGE_MARGIN);
        let (pa, pb) = (lattice.point(p[0], p[1], p[2]), lattice.point(q[0], q[1], q[2]));
        let pos = [0, 1, 2].map(|a| (f64::from(pa[a]) + t * f64::from(pb[a] - pa[a])) as f32);
        let (ga, gb) = (lattice.gradient(p[0], p[1], p[2]), lattice.gradient(q[0], q[1], q[2]));
        let g = [0, 1, 2].map(|a| -(ga[a] + t * (gb[a] - ga[a])));
        let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let normal = if len > 0.0 && len.is_finite() { g.map(|c| (c / len) as f32) } else { [0.0; 3] };
        let v = mesh.positions.len() as u32;
        mesh.positions.push(pos);
        mesh.normals.push(normal);
        vertex_of.insert(key, v);
        v
    };
    for z in 0..nz - 1 {
        for y in 0..ny - 1 {
            for x in 0..nx - 1 {
                let mut case = 0u8;
                for c in 0..8 {
                    let o = corner_offset(c);
                    if lattice.value(x + o[0], y + o[1], z + o[2]) >= iso {
                        case |= 1 << c;
                    }
                }
                for polygon in &table[case as usize] {
                    let ids: Vec<u32> = polygon
                        .iter()
                        .map(|&e| {
                            let (c, axis) = edges[e as usize];
                            let o = corner_offset(c);
                            vertex(&mut mesh, [x + o[0], y + o[1], z + o[2]], axis)
                        })
                        .collect();
                    for i in 1..ids.len().saturating_sub(1) {
                        mesh.triangles.push([ids[0], ids[i], ids[i + 1]]);
                    }
                }
            }
        }
    }
    // Where the gradient vanished, the normal of the faces around the vertex.
    let missing: Vec<bool> = mesh.normals.iter().map(|n| *n == [0.0; 3]).collect();
    if missing.iter().any(|&m| m) {
        let mut acc = vec![[0f64; 3]; mesh.positions.len()];
        for &t in &mesh.triangles {
            let n = mesh.triangle_normal(t);
            for i in t {
                if missing[i as usize] {
                    acc[i as usize] = [0, 1, 2].map(|a| acc[i as usize][a] + n[a]);
                }
            }
        }
        for (i, a) in acc.iter().enumerate() {
            let len = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if missing[i] && len > 0.0 {
                mesh.normals[i] = a.map(|c| (c / len) as f32);
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lattice of `n^3` points over [-1, 1]^3 from `f`.
    pub(crate) fn lattice(n: usize, f: impl Fn([f32; 3]) -> f32) -> Lattice {
        let spacing = 2.0 / (n - 1) as f32;
        let mut l = Lattice { dims: [n; 3], origin: [-1.0; 3], spacing: [spacing; 3], values: Vec::new() };
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    l.values.push(f(l.point(x, y, z)));
                }
            }
        }
        l
    }

    /// Every undirected edge in exactly two triangles, once in each
    /// direction; the Euler characteristic V - E + F.
    fn closed_and_oriented(mesh: &Mesh) -> i64 {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "edge {a}->{b} used {n} times in one direction");
            assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no opposite: a hole");
        }
        let used: std::collections::HashSet<u32> = mesh.triangles.iter().flatten().copied().collect();
        used.len() as i64 - (directed.len() / 2) as i64 + mesh.triangles.len() as i64
    }

    #[test]
    fn every_case_closes_its_loops_and_keeps_the_inside_apart() {
        for case in 0..=255u8 {
            let polygons = case_polygons(case);
            let crossed = cube_edges()
                .iter()
                .filter(|&&(c, axis)| (case >> c & 1) != (case >> (c | 1 << axis) & 1))
                .count();
            let used: usize = polygons.iter().map(Vec::len).sum();
            assert_eq!(used, crossed, "case {case:08b}: every crossed edge in exactly one loop");
            assert!(polygons.iter().all(|p| p.len() >= 3), "case {case:08b}: {polygons:?}");
        }
        // One corner: one triangle; the complement too, wound the other way.
        assert_eq!(case_polygons(1).len(), 1);
        assert_eq!(case_polygons(1)[0].len(), 3);
        assert!(case_polygons(0).is_empty() && case_polygons(255).is_empty());
        // Two diagonal corners of a face stay apart: two triangles.
        assert_eq!(case_polygons(0b0000_1001).len(), 2);
    }

    #[test]
    fn a_sphere_is_watertight_outward_and_on_the_surface() {
        let r = 0.6f32;
        let n = 41;
        let l = lattice(n, |p| r - (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
        let mesh = extract(&l, 0.0);
        assert!(mesh.triangles.len() > 1000, "{} triangles", mesh.triangles.len());
        assert_eq!(closed_and_oriented(&mesh), 2, "a sphere has Euler characteristic 2");
        let voxel = l.spacing[0] as f64;
        let errors: Vec<f64> =
            mesh.positions.iter().map(|p| (p.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt() - f64::from(r)).abs()).collect();
        let (mean, max) = (errors.iter().sum::<f64>() / errors.len() as f64, errors.iter().cloned().fold(0.0, f64::max));
        // Linear interpolation of a distance field along an edge errs by
        // about h^2 f'' / (8 f'), f'' <= 1/r: a few hundredths of a voxel,
        // more where an edge grazes the sphere.
        assert!(mean < 0.02 * voxel && max < 0.25 * voxel, "distance to the sphere: mean {mean}, max {max} (voxel {voxel})");
        for (i, p) in mesh.positions.iter().enumerate() {
            let d = p.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
            let outward = p.map(|c| f64::from(c) / d);
            let dot: f64 = (0..3).map(|a| outward[a] * f64::from(mesh.normals[i][a])).sum();
            assert!(dot > 0.99, "vertex {i}: normal {:?} not outward", mesh.normals[i]);
        }
        for &t in &mesh.triangles {
            let nrm = mesh.triangle_normal(t);
            let c = t.iter().fold([0f64; 3], |acc, &i| [0, 1, 2].map(|a| acc[a] + f64::from(mesh.positions[i as usize][a])));
            assert!((0..3).map(|a| nrm[a] * c[a]).sum::<f64>() > 0.0, "triangle {t:?} wound inward");
            assert!(mesh.triangle_area(t) > 1e-6 * voxel * voxel, "degenerate triangle {t:?}");
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
        }
    }

    #[test]
    fn ambiguous_saddles_stay_closed() {
        // Many small blobs on a coarse lattice: plenty of ambiguous faces
        // and cubes. Every blob stays inside, so the mesh must be closed
        // and consistently wound whatever each ambiguity resolved to.
        let l = lattice(23, |p| {
            let s = (7.0 * p[0]).sin() * (7.0 * p[1]).sin() * (7.0 * p[2]).sin();
            let fade = 1.0 - p.iter().map(|c| c * c).fold(0.0f32, f32::max);
            s * fade - 0.05
        });
        let mesh = extract(&l, 0.0);
        assert!(mesh.triangles.len() > 500);
        closed_and_oriented(&mesh);
    }

    #[test]
    fn surfaces_cut_by_the_lattice_are_open_and_nan_is_empty() {
        // A half-space: the plane z = 0.1 crossing the whole lattice.
        let mut l = lattice(9, |p| 0.1 - p[2]);
        let mesh = extract(&l, 0.0);
        assert_eq!(mesh.triangles.len(), 2 * 8 * 8, "two triangles per cube the plane crosses");
        assert!(mesh.positions.iter().all(|p| (p[2] - 0.1).abs() < 1e-5));
        assert!(mesh.normals.iter().all(|n| (n[2] - 1.0).abs() < 1e-5), "out of the solid is +z");
        // NaN counts as empty, not as inside or a crash.
        l.values.iter_mut().for_each(|v| *v = f32::NAN);
        assert!(extract(&l, 0.0).triangles.is_empty());
        l.values[0] = f32::INFINITY;
        let m = extract(&l, 0.0);
        assert_eq!(m.triangles.len(), 1);
        assert!(m.positions.iter().flatten().all(|c| c.is_finite()));
    }
}
