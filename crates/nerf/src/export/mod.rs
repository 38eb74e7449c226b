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
