//! `kernels/volume_render.wgsl`: compositing along rays (NeRF eq. 3),
//! forward and backward, one invocation per ray.

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;

wgsl_struct! {
    /// One sample along a ray (24 bytes). `ray_march.wgsl` declares the
    /// same struct; the reflection test checks this type against both.
    pub struct Sample {
        pub sigma: f32,
        pub r: f32,
        pub g: f32,
        pub b: f32,
        pub delta: f32,
        pub t: f32,
    }

    /// The forward's output per ray (32 bytes). `r, g, b` include the
    /// background term `transmittance * background`.
    pub struct RayResult {
        pub r: f32,
        pub g: f32,
        pub b: f32,
        pub opacity: f32,
        pub depth: f32,
        pub transmittance: f32,
        pub samples_used: u32,
        pub pad: u32,
    }

    pub struct RenderParams {
        pub n_rays: u32,
        /// Early termination threshold on transmittance (0 disables it).
        pub min_transmittance: f32,
    }

    /// A ray's samples (WGSL `vec2<u32>`: first sample, sample count).
    #[derive(Eq)]
    pub struct RayRange {
        /// Index of the ray's first sample.
        pub first: u32,
        /// Number of samples.
        pub count: u32,
    }

    /// The loss gradient w.r.t. one ray's outputs (WGSL `vec4<f32>`:
    /// dL/dC rgb, dL/dopacity).
    pub struct ResultGrad {
        pub r: f32,
        pub g: f32,
        pub b: f32,
        pub opacity: f32,
    }

    /// The loss gradient w.r.t. one sample (WGSL `vec4<f32>`: dL/dsigma,
    /// dL/dc rgb).
    pub struct SampleGrad {
        pub sigma: f32,
        pub r: f32,
        pub g: f32,
        pub b: f32,
    }
}

kernel_family! {
    family: VOLUME_RENDER;

    /// `fw_results[ray]` from the ray's samples and its background (rgb per ray).
    Forward = "forward"; params RenderParams; {
        fw_samples: read Sample,
        fw_rays: read RayRange,
        fw_background: read f32,
        fw_results: read_write RayResult,
    }

    /// Per-sample and per-ray background gradients from the forward's
    /// results and the loss gradient, over exactly the samples the forward used.
    Backward = "backward"; params RenderParams; {
        bw_samples: read Sample,
        bw_rays: read RayRange,
        bw_results: read RayResult,
        bw_grad_results: read ResultGrad,
        bw_grad_samples: read_write SampleGrad,
        bw_grad_background: read_write f32,
    }
}
