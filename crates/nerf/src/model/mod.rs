//! Model components, one module per concept. Each wraps the kernels of one
//! `kernels/*.wgsl` family: it owns its device buffers and records its
//! dispatches into a [`yamata_compute::Recording`], so a whole training step
//! is one submission and nothing round-trips through the host.
//!
//! [`autotune`]: the on-disk choice among a component's kernel variants,
//! timed on first use per device and driver.
//!
//! [`config`]: how every component's JSON config is read (serde, the
//! field's path in every error).
//!
//! [`error`]: what a component's build or call can get wrong
//! ([`ModelError`], naming the component and the field or buffer).
//!
//! [`precision`]: how a component stores the parameters its kernels read
//! (f32, or f16 beside an f32 master copy).
//!
//! The kernels are the typed entry points of `yamata_kernels` (one binding
//! struct per entry point, buffers bound by name), and the parameter
//! blocks are that crate's `#[repr(C)]` twins of the WGSL structs.

pub mod adam;
pub mod autotune;
pub mod config;
pub mod error;
pub mod hash_grid;
pub mod loss;
pub mod mlp;
pub mod network;
pub mod precision;
pub mod spherical_harmonics;

pub use error::{Component, ModelError};
