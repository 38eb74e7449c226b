//! `kernels/ray_march.wgsl`: ray generation, the two-pass march through the
//! occupancy grid (count, then write at scanned offsets), the glue between
//! the network's outputs and the compositor, and the truncation of rays at
//! the compositor's early-termination point (instant-ngp, Mueller et al.
//! 2022, section 5.3 and appendix E.1).

use crate::entry::kernel_family;
use crate::layout::wgsl_struct;
use crate::volume_render::{RayRange, Sample, SampleGrad};

/// `Camera.lens.x`: a pinhole with OpenCV's radial-tangential distortion.
pub const LENS_RADIAL_TANGENTIAL: u32 = 0;
/// `Camera.lens.x`: OpenCV's fisheye (Kannala-Brandt) model.
pub const LENS_FISHEYE: u32 = 1;

wgsl_struct! {
    /// Camera-to-world rows, (fx, fy, cx, cy), the lens's four distortion
    /// coefficients and its model; 96 bytes. `c2w` is the WGSL's `c2w0,
    /// c2w1, c2w2`.
    pub struct Camera {
        pub c2w: [[f32; 4]; 3],
        pub intrinsics: [f32; 4],
        /// (k1, k2, p1, p2) for lens model 0, (k1, k2, k3, k4) for 1.
        pub distortion: [f32; 4],
        /// x: the lens model, [`LENS_RADIAL_TANGENTIAL`] or
        /// [`LENS_FISHEYE`]; y, z, w: 0.
        pub lens: [u32; 4],
    }

    /// (origin, near), (direction, far), (unit view direction, 0); 48 bytes.
    pub struct Ray {
        pub origin: [f32; 4],
        pub direction: [f32; 4],
        pub view: [f32; 4],
    }

    /// 68 bytes.
    pub struct RayGenParams {
        pub n_rays: u32,
        /// 0: random pixels over all images (training, or with
        /// `pixel_centers` an evaluation's); 1: pixels of one image in
        /// order; 2: random pixels of `gen_kept` (masked views).
        pub mode: u32,
        pub image: u32,
        pub first_pixel: u32,
        pub n_images: u32,
        pub width: u32,
        pub height: u32,
        pub seed: u32,
        /// 0: the fixed `bg_*`; 1: a random color per ray.
        pub bg_mode: u32,
        pub bg_r: f32,
        pub bg_g: f32,
        pub bg_b: f32,
        pub ndc: u32,
        pub near: f32,
        pub far: f32,
        /// Mode 2: entries of `gen_kept` drawn from (> 0).
        pub n_kept: u32,
        /// Modes 0 and 2: 1 shoots each ray through its pixel's center
        /// (evaluation), 0 through a uniform random point in it (training).
        pub pixel_centers: u32,
    }

    /// 68 bytes.
    pub struct MarchParams {
        pub n_rays: u32,
        pub max_samples: u32,
        /// Samples the output buffers hold (`march_write` drops samples past it).
        pub capacity: u32,
        /// Occupancy cells per axis; 0: no grid.
        pub grid_res: u32,
        pub aabb_min_x: f32,
        pub aabb_min_y: f32,
        pub aabb_min_z: f32,
        pub min_step: f32,
        pub aabb_max_x: f32,
        pub aabb_max_y: f32,
        pub aabb_max_z: f32,
        pub max_step: f32,
        pub cone_angle: f32,
        /// 1: jitter the first sample by a per-ray random fraction of a step.
        pub jitter: u32,
        pub seed: u32,
        /// Occupancy cascades (0 counts as 1): the bitfield holds
        /// `cascades grid_res^3` bits, cascade k covering the box shrunk by
        /// 2^(k - cascades + 1) around its centre.
        pub cascades: u32,
        /// Max-pooled mip levels after the cells (`kernels/common/bitfield.wgsl`)
        /// the march leaves empty blocks by; 0: cell by cell.
        pub mips: u32,
    }

    /// Parameter block of `pack_samples` and `unpack_grads`.
    pub struct CountParams {
        pub n: u32,
    }

    /// Parameter block of `truncate_rays` (8 bytes).
    pub struct TruncateParams {
        pub n_rays: u32,
        /// The compositor's early-termination threshold on the transmittance.
        pub min_transmittance: f32,
    }

    /// Parameter block of `reuse_sources` (4 bytes).
    #[derive(Eq)]
    pub struct ReuseParams {
        pub n_rays: u32,
    }
}

kernel_family! {
    family: RAY_MARCH;

    /// One ray, its target color (the pixel's RGBA8 on the ray's background)
    /// and background per work item; training rays from all pixels (mode 0)
    /// or from a list of kept ones (mode 2, masks).
    GenerateRays = "generate_rays"; params RayGenParams; {
        gen_cameras: read Camera,
        gen_pixels: read u32,
        gen_rays: read_write Ray,
        gen_targets: read_write f32,
        gen_background: read_write f32,
        // Mode 2: the kept pixels, `image * width * height + pixel` each
        // (any non-empty buffer in the other modes).
        gen_kept: read u32,
    }

    /// Samples each ray would emit (the first pass of the march).
    MarchCount = "march_count"; params MarchParams; {
        march_rays: read Ray,
        march_bits: read u32,
        mc_counts: read_write u32,
    }

    /// `march_count` of truncated rays from their first march's samples
    /// (the occlusion pass): the same counts, without walking again what
    /// the first march walked. Shares bindings 0-3 with `march_count`.
    MarchCountResume = "march_count_resume"; params MarchParams; {
        march_rays: read Ray,
        march_bits: read u32,
        mc_counts: read_write u32,
        mr_previous: read RayRange,
        mr_samples: read Sample,
    }

    /// The same march, writing each ray's samples at its scanned offset.
    /// Shares `march_rays` and `march_bits` (bindings 0 and 1) with `march_count`.
    MarchWrite = "march_write"; params MarchParams; {
        march_rays: read Ray,
        march_bits: read u32,
        mw_offsets: read u32,
        mw_ranges: read_write RayRange,
        mw_positions: read_write f32,
        mw_directions: read_write f32,
        mw_samples: read_write Sample,
    }

    /// `ps_samples[i].(sigma, rgb)` = network output i.
    PackSamples = "pack_samples"; params CountParams; {
        ps_sigma: read f32,
        ps_rgb: read f32,
        ps_samples: read_write Sample,
    }

    /// The compositor's per-sample gradient into the network's layout.
    UnpackGrads = "unpack_grads"; params CountParams; {
        ug_grads: read SampleGrad,
        ug_d_sigma: read_write f32,
        ug_d_rgb: read_write f32,
    }

    /// Pull each ray's far end in to where the compositor would stop.
    TruncateRays = "truncate_rays"; params TruncateParams; {
        tr_ranges: read RayRange,
        tr_samples: read Sample,
        tr_sigma: read f32,
        tr_rays: read_write Ray,
    }

    /// Per sample of the second march, its row in the first march's
    /// samples, or `0xffffffff` past the first march's count of its ray
    /// (`hash_grid::ForwardReuse` copies the rows that have one).
    ReuseSources = "reuse_sources"; params ReuseParams; {
        rs_ranges: read RayRange,
        rs_previous: read RayRange,
        rs_sources: read_write u32,
    }
}
