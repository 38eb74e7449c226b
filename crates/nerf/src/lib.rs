//! `nerf`: the radiance field. Speaks only the `compute` device API, so it
//! runs on every backend.
//!
//! [`model`]: the learnable part of instant NeRF as separate components
//! configured by JSON in the style of tiny-cuda-nn: encodings (hash grid,
//! spherical harmonics), networks (fully fused MLP), losses and optimizers.
//!
//! [`dataset`]: NeRF-synthetic and instant-ngp loaders, validation, backgrounds.

pub mod checkpoint;
pub mod dataset;
pub mod eval;
pub mod job;
pub mod march;
pub mod model;
pub mod scene;
pub mod train;
