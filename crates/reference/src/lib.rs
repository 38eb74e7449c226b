//! `reference`: every kernel of `kernels/*.wgsl` in plain Rust, straight from
//! the math — the oracle the conformance suite checks every backend against.
//!
//! One module per kernel family ([`primitives`], [`reduce`], [`scan`],
//! [`volume_render`], [`spherical_harmonics`], [`loss`], [`adam`], [`mlp`],
//! [`hash_grid`], [`network`], [`ray_march`], [`occupancy`]): functions on
//! slices that compute in f64 where accuracy matters and return f64 results
//! together with what a tolerance model needs (lengths, magnitudes, optical
//! depths, distances to decision thresholds). They know nothing of devices;
//! the `cpu` device (crate `yamata-backend-cpu`) runs the kernels through the
//! device API by calling them. Each module also holds the Rust twin of its
//! kernel's WGSL parameter struct.
//!
//! The oracle is not a fast path: it is written to be obviously right.

pub mod adam;
pub mod hash_grid;
pub mod loss;
pub mod mlp;
pub mod network;
pub mod occupancy;
pub mod primitives;
pub mod ray_march;
pub mod reduce;
pub mod scan;
pub mod spherical_harmonics;
pub mod volume_render;
