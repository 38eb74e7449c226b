//! What a trained run is exported as: a triangle mesh of its density field
//! ([`mesh`], by [`marching_cubes`]) and the point cloud of its training
//! views' expected surface points ([`points`]), written as PLY or OBJ
//! ([`ply`]).

pub mod marching_cubes;
pub mod mesh;
pub mod ply;
pub mod points;
pub mod preview;

pub use marching_cubes::{Lattice, Mesh};
pub use mesh::{field_mesh, MeshExport, MeshOptions};
pub use ply::PointCloud;
pub use points::{surface_points, PointOptions};

use crate::dataset::colmap::Normalisation;

/// Back from the trainer's coordinates to the data's own (COLMAP's world,
/// for a COLMAP capture): positions through [`Normalisation::unpoint`],
/// normals rotated back by R^T (the scale does not turn a direction).
pub fn mesh_to_source(mesh: &mut Mesh, n: &Normalisation) {
    for p in &mut mesh.positions {
        *p = n.unpoint(p.map(f64::from)).map(|c| c as f32);
    }
    for v in &mut mesh.normals {
        let d = v.map(f64::from);
        *v = [0, 1, 2].map(|a| (0..3).map(|k| n.rotation[k][a] * d[k]).sum::<f64>() as f32);
    }
}

/// [`mesh_to_source`] for a point cloud.
pub fn points_to_source(cloud: &mut PointCloud, n: &Normalisation) {
    for p in &mut cloud.positions {
        *p = n.unpoint(p.map(f64::from)).map(|c| c as f32);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_go_back_to_the_source_frame_rigidly() {
        // A quarter turn about z, centre (1, 2, 3), scale 2.
        let n = Normalisation { rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], centre: [1.0, 2.0, 3.0], scale: 2.0 };
        let world = [4.0, -1.0, 0.5];
        let q = n.point(world).map(|c| c as f32);
        let mut mesh = Mesh { positions: vec![q], normals: vec![[1.0, 0.0, 0.0]], colors: vec![[0; 3]], triangles: vec![] };
        mesh_to_source(&mut mesh, &n);
        assert!((0..3).all(|a| (f64::from(mesh.positions[0][a]) - world[a]).abs() < 1e-5), "{:?}", mesh.positions);
        // Trainer +x is the source's R^T e_x = -y.
        assert!((mesh.normals[0][1] + 1.0).abs() < 1e-6 && mesh.normals[0][0].abs() < 1e-6, "{:?}", mesh.normals);
    }
}
