//! `nerf`: the radiance field. Speaks only the `compute` device API, so it
//! runs on every backend.
//!
//! [`model`]: the learnable part of instant NeRF as separate components
//! configured by JSON in the style of tiny-cuda-nn: encodings (hash grid,
//! spherical harmonics), networks (fully fused MLP), losses and optimizers.
//!
//! [`dataset`]: NeRF-synthetic and instant-ngp loaders, validation, backgrounds.
//!
//! [`scene`]: the built-in scene (an analytic ray tracer) in the
//! NeRF-synthetic layout.
//!
//! [`march`]: rays from cameras, the occupancy grid and the marcher that
//! packs each ray's samples.
//!
//! [`render`]: compositing over packed samples, forward and backward.
//!
//! [`field`]: the network, scene box and occupancy grid as one renderable
//! field, and chunked inference through it.
//!
//! [`train`]: the training step and the run's state as a checkpoint.
//!
//! [`run`]: a whole train / eval run (the budget loop, cameras, the report).
//!
//! [`eval`]: PSNR / SSIM, PNG and GIF output, the curve's plot.
//!
//! [`checkpoint`]: the safetensors + JSON pair a run is saved as.
//!
//! [`io`]: atomic file writes, for every output.
//!
//! [`error`]: what stops a run (training, loading, writing), in one type.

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

pub mod camera_path;
pub mod checkpoint;
pub mod dataset;
pub mod error;
pub mod eval;
pub mod export;
pub mod field;
pub mod io;
pub mod march;
pub mod model;
pub mod render;
pub mod run;
pub mod scene;
pub mod train;
