//! A trained field as a triangle mesh, the way instant-ngp's "mesh" export
//! does it: the density on a lattice over the scene box, marching cubes at
//! a density threshold, and a colour per vertex from the network looking
//! at the surface head-on (the ray direction opposite the outward normal).

use super::marching_cubes::{extract, Lattice, Mesh};
use crate::field::Field;
use crate::train::Result;
use crate::error::RunError;

/// What `yamata export mesh` asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshOptions {
    /// Lattice points per axis over the scene box (voxel = box / res).
    pub res: u32,
    /// The surface: sigma = threshold, in 1 / world units (instant-ngp's
    /// default is 2.5).
    pub threshold: f32,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self { res: 256, threshold: 2.5 }
    }
}

impl MeshOptions {
    pub fn validate(&self) -> Result<()> {
        if !(8..=1024).contains(&self.res) {
            return Err(RunError::Invalid(format!("--res {}: expected 8 to 1024 lattice points per axis", self.res)));
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(RunError::Invalid(format!("--threshold {}: expected a density above 0", self.threshold)));
        }
        Ok(())
    }
}

/// The mesh and what it took.
#[derive(Clone, Debug)]
pub struct MeshExport {
    pub mesh: Mesh,
    /// Edge of one lattice cell per axis, world units.
    pub voxel: [f32; 3],
    /// Network evaluations: the lattice plus one per vertex.
    pub evaluations: u64,
}

/// The density of `field` on `res`^3 points at the centres of the cells of
/// a `res`^3 subdivision of the scene box, padded with a layer of zeros so
/// that surfaces the box cuts are closed (as a solid ends at the box for
/// the renderer too). `progress(done, total)` after every chunk.
pub fn density_lattice(field: &Field, res: u32, progress: &mut dyn FnMut(u64, u64)) -> Result<Lattice> {
    let r = res as usize;
    let n = r + 2;
    let size = [0, 1, 2].map(|a| field.scene.max[a] - field.scene.min[a]);
    let spacing = size.map(|s| s / res as f32);
    let origin = [0, 1, 2].map(|a| field.scene.min[a] - 0.5 * spacing[a]);
    let mut lattice = Lattice { dims: [n; 3], origin, spacing, values: vec![0.0; n * n * n] };
    let total = (r * r * r) as u64;
    // One z-slab range at a time, sized near the network's batch.
    let per_slab = r * r;
    let slabs = (field.network.max_batch() as usize / per_slab).max(1);
    let mut positions = Vec::with_capacity(3 * per_slab * slabs);
    let mut z0 = 0;
    while z0 < r {
        let z1 = (z0 + slabs).min(r);
        positions.clear();
        for z in z0..z1 {
            for y in 0..r {
                for x in 0..r {
                    positions.extend([x, y, z].map(|i| (i as f32 + 0.5) / res as f32));
                }
            }
        }
        let sigma = field.density_at(&positions)?;
        let mut k = 0;
        for z in z0..z1 {
            for y in 0..r {
                let row = lattice.index(1, y + 1, z + 1);
                lattice.values[row..row + r].copy_from_slice(&sigma[k..k + r]);
                k += r;
            }
        }
        z0 = z1;
        progress((z0 * per_slab) as u64, total);
    }
    Ok(lattice)
}

/// Colour every vertex: the network's rgb at the vertex, seen along the
/// inward normal (a camera facing the surface). Vertices whose normal is
/// unknown look down -z.
pub fn color_vertices(field: &Field, mesh: &mut Mesh) -> Result<()> {
    let mut positions = Vec::with_capacity(3 * mesh.positions.len());
    let mut directions = Vec::with_capacity(3 * mesh.positions.len());
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        positions.extend(field.to_unit(*p).map(|c| c.clamp(0.0, 1.0)));
        directions.extend(if *n == [0.0; 3] { [0.0, 0.0, -1.0] } else { n.map(|c| -c) });
    }
    let (_, rgb) = field.radiance_at(&positions, &directions)?;
    mesh.colors = rgb.chunks_exact(3).map(|c| [0, 1, 2].map(|a| (c[a].clamp(0.0, 1.0) * 255.0).round() as u8)).collect();
    Ok(())
}

/// The whole export: lattice, marching cubes, vertex colours, in the
/// field's world coordinates (the dataset's, for NeRF-synthetic and
/// instant-ngp data).
pub fn field_mesh(field: &Field, opts: MeshOptions, progress: &mut dyn FnMut(u64, u64)) -> Result<MeshExport> {
    opts.validate()?;
    if field.ndc {
        return Err(RunError::Invalid(
            "export mesh: this run lives in NDC space (a forward-facing scene); meshes are only exported from runs in world space".into(),
        ));
    }
    let lattice = density_lattice(field, opts.res, progress)?;
    let mut mesh = extract(&lattice, opts.threshold);
    color_vertices(field, &mut mesh)?;
    let evaluations = u64::from(opts.res).pow(3) + mesh.positions.len() as u64;
    Ok(MeshExport { mesh, voxel: lattice.spacing, evaluations })
}
