//! `nerf`: the radiance field. Speaks only the `compute` device API, so it
//! runs on every backend.
//!
//! [`model`]: the learnable part of instant NeRF as separate components
//! configured by JSON in the style of tiny-cuda-nn: encodings (hash grid,
//! spherical harmonics), networks (fully fused MLP), losses and optimizers.
//!
//! [`dataset`]: NeRF-synthetic and instant-ngp loaders, validation, backgrounds.

/// `impl From<Cause> for Error` storing the cause boxed in
/// `Error::Variant(Box<Cause>)`: large causes boxed keep every `Result`
/// small on the hot path, and `?` still converts.
macro_rules! boxed_from {
    ($error:ident: $($variant:ident($cause:ty)),* $(,)?) => {$(
        impl From<$cause> for $error {
            fn from(e: $cause) -> Self {
                $error::$variant(Box::new(e))
            }
        }
    )*};
}

pub mod checkpoint;
pub mod dataset;
pub mod eval;
pub mod job;
pub mod march;
pub mod model;
pub mod scene;
pub mod train;
