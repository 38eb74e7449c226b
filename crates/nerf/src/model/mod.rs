//! Model components, one module per concept. Each wraps the kernels of one
//! `kernels/*.wgsl` family: it owns its device buffers and records its
//! dispatches into a [`yamata_compute::Recording`], so a whole training step
//! is one submission and nothing round-trips through the host.
//!
//! [`config`]: how every component's JSON config is read (serde, the
//! field's path in every error).

pub mod adam;
pub mod config;
pub mod hash_grid;
pub mod loss;
pub mod mlp;
pub mod network;
pub mod spherical_harmonics;
