//! Oracle for `kernels/ray_march.wgsl`: ray generation, the occupancy-grid
//! march (count and write passes) and the sample glue. The structs are the
//! WGSL's, byte for byte; `yamata-nerf` re-exports them.


use crate::volume_render::{RayRange, Sample};

/// The parameter/element structs, owned by the kernel's typed module.
pub use yamata_kernels::ray_march::{
    Camera, CountParams, MarchParams, Ray, RayGenParams, TruncateParams, LENS_FISHEYE, LENS_RADIAL_TANGENTIAL,
};

/// The kernels' PCG hash (Jarzynski & Olano 2020).
pub fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// Uniform in [0, 1) from the hash's top 24 bits (exact in f32).
pub fn unit_float(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

// ---------------------------------------------------------------------------
// Oracle functions.
//
// Ray generation: the integer logic (hash chain, image and pixel choice,
// jitter) is the kernel's, bit for bit; the geometry is computed in f64 and
// rounded once to f32, so a backend is compared against the exact rays.
//
// The march is NOT computed in f64: its decisions (is this point's cell
// occupied, is t still < t1, how many whole steps skip an empty cell) are
// discontinuous in t, so an f64 march would legitimately disagree with every
// f32 kernel on rays that graze a cell boundary or the box. It is computed in
// f32 in the kernel's exact operation order instead, which reproduces a
// kernel that rounds every operation once. A GPU may still differ on rare
// boundary cases (its `1 / d` and `a / b` may be a few ulps off, and a driver
// may contract `o + t d` into an fma): compare marches with that in mind.
// ---------------------------------------------------------------------------

/// Fixed-point iterations of [`undistort`] (the kernel's loop count).
pub const UNDISTORT_ITERATIONS: usize = 10;

/// What [`generate_rays`] produces for `n_rays` rays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GeneratedRays {
    pub rays: Vec<Ray>,
    /// rgb per ray: the pixel's color composited on the ray's background.
    pub targets: Vec<f32>,
    /// rgb per ray.
    pub background: Vec<f32>,
    /// `(image, pixel)` each ray went through (pixel row-major in its image).
    pub sources: Vec<(u32, u32)>,
}

/// The forward distortion model the kernel inverts (Brown-Conrady, as
/// OpenCV): radial k1 k2, tangential p1 p2 on normalised coordinates.
pub fn distort(u: [f64; 2], k: [f64; 4]) -> [f64; 2] {
    let [x, y] = u;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k[0] + r2 * k[1]);
    [
        x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
        y * radial + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y,
    ]
}

/// Inverts [`distort`] by the kernel's fixed-point iteration from `u = d`
/// (exactly [`UNDISTORT_ITERATIONS`] steps, in f64).
pub fn undistort(d: [f64; 2], k: [f64; 4]) -> [f64; 2] {
    let mut u = d;
    for _ in 0..UNDISTORT_ITERATIONS {
        let r2 = u[0] * u[0] + u[1] * u[1];
        let radial = 1.0 + r2 * (k[0] + r2 * k[1]);
        let tx = 2.0 * k[2] * u[0] * u[1] + k[3] * (r2 + 2.0 * u[0] * u[0]);
        let ty = k[2] * (r2 + 2.0 * u[1] * u[1]) + 2.0 * k[3] * u[0] * u[1];
        u = [(d[0] - tx) / radial, (d[1] - ty) / radial];
    }
    u
}

/// OpenCV's fisheye model (Kannala & Brandt 2006; COLMAP's
/// OPENCV_FISHEYE), forward: the normalised distorted point at which the
/// camera-space direction `v` (OpenCV axes: x right, y down, z forward;
/// any length, any angle off the axis below pi) is seen. theta is the
/// angle off the axis, theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3
/// theta^6 + k4 theta^8), along v's own direction in the image plane.
pub fn fisheye_distort(v: [f64; 3], k: [f64; 4]) -> [f64; 2] {
    let r = v[0].hypot(v[1]);
    if r == 0.0 {
        return [0.0, 0.0];
    }
    let theta_d = fisheye_radius(r.atan2(v[2]), k);
    [theta_d * v[0] / r, theta_d * v[1] / r]
}

/// The fisheye's distorted radius of a ray `theta` off the axis:
/// theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8).
pub fn fisheye_radius(theta: f64, k: [f64; 4]) -> f64 {
    let t = theta * theta;
    theta * (1.0 + t * (k[0] + t * (k[1] + t * (k[2] + t * k[3]))))
}

/// The unit camera-space direction (OpenCV axes) of the ray seen at the
/// normalised distorted point `d`: the kernel's fixed-point iteration for
/// s = theta / theta_d, s = 1 / g(theta_d^2 s^2) from s = 1 (exactly
/// [`UNDISTORT_ITERATIONS`] steps, in f64), then (sin(theta) d / theta_d,
/// cos(theta)) with exact sine and cosine.
pub fn fisheye_direction(d: [f64; 2], k: [f64; 4]) -> [f64; 3] {
    let rd2 = d[0] * d[0] + d[1] * d[1];
    let mut s = 1.0;
    for _ in 0..UNDISTORT_ITERATIONS {
        let t = rd2 * s * s;
        s = 1.0 / (1.0 + t * (k[0] + t * (k[1] + t * (k[2] + t * k[3]))));
    }
    let theta = rd2.sqrt() * s;
    // sin(theta) / theta, with its limit at the centre.
    let sinc = if theta < 1e-4 { 1.0 - theta * theta / 6.0 } else { theta.sin() / theta };
    [d[0] * s * sinc, d[1] * s * sinc, theta.cos()]
}

/// The kernel's camera model: the direction, in the camera's OpenGL axes
/// (looking down -z, +y up), of the ray seen at the normalised point
/// `seen` (OpenCV's: y down) through lens `lens` with coefficients `k`
/// ([`undistort`] or [`fisheye_direction`]); `None` for a lens id the
/// kernel does not have. Not unit length.
pub fn lens_direction(seen: [f64; 2], k: [f64; 4], lens: u32) -> Option<[f64; 3]> {
    match lens {
        LENS_RADIAL_TANGENTIAL => {
            let xy = undistort(seen, k);
            Some([xy[0], -xy[1], -1.0])
        }
        LENS_FISHEYE => {
            let v = fisheye_direction(seen, k);
            Some([v[0], -v[1], -v[2]])
        }
        _ => None,
    }
}

/// NeRF's NDC ray (Mildenhall et al. 2020, appendix C, near plane n = 1):
/// the ray is first moved to z = -1, then `(origin', direction')` is
/// returned, with `t'` in [0, 1) covering z' from -1 (the near plane) to 1
/// (infinity). `focal = (fx, fy)`, `size = (width, height)` in pixels.
pub fn to_ndc(origin: [f64; 3], direction: [f64; 3], focal: [f64; 2], size: [f64; 2]) -> ([f64; 3], [f64; 3]) {
    let t = -(1.0 + origin[2]) / direction[2];
    let o = [0, 1, 2].map(|a| origin[a] + t * direction[a]);
    let ax = -focal[0] / (0.5 * size[0]);
    let ay = -focal[1] / (0.5 * size[1]);
    let d = direction;
    (
        [ax * o[0] / o[2], ay * o[1] / o[2], 1.0 + 2.0 / o[2]],
        [ax * (d[0] / d[2] - o[0] / o[2]), ay * (d[1] / d[2] - o[1] / o[2]), -2.0 / o[2]],
    )
}

/// A random pixel's sub-pixel point: uniform in it (training), or its
/// center with `pixel_centers` 1 (evaluation).
fn random_offset(h2: u32, h3: u32, pixel_centers: u32) -> [f32; 2] {
    if pixel_centers == 1 {
        [0.5, 0.5]
    } else {
        [unit_float(h2), unit_float(h3)]
    }
}

/// One color channel of a straight RGBA8 pixel (r in the low byte).
fn channel(rgba: u32, shift: u32) -> f64 {
    f64::from((rgba >> shift) & 255) / 255.0
}

/// `generate_rays` for rays `0..p.n_rays`: `cameras` one per image,
/// `pixels` RGBA8 image-major, row-major (`width * height` per image).
/// `Err` names the ray and the image or pixel it would read out of range (or
/// the zero divisor of `% n_images` / `% (width height)`).
pub fn generate_rays(cameras: &[Camera], pixels: &[u32], p: &RayGenParams) -> Result<GeneratedRays, String> {
    generate_rays_kept(cameras, pixels, &[], p)
}

/// [`generate_rays`] with the kernel's `gen_kept` list (mode 2, masked
/// training: ray r goes through pixel `kept[h1 % n_kept]`, a packed
/// `image * width * height + pixel`). `Err` also names a `n_kept` of 0 or
/// beyond `kept`, and a kept id outside the images.
pub fn generate_rays_kept(cameras: &[Camera], pixels: &[u32], kept: &[u32], p: &RayGenParams) -> Result<GeneratedRays, String> {
    let n = p.n_rays as usize;
    let mut out = GeneratedRays {
        rays: Vec::with_capacity(n),
        targets: Vec::with_capacity(3 * n),
        background: Vec::with_capacity(3 * n),
        sources: Vec::with_capacity(n),
    };
    if p.width == 0 {
        return Err("RayGenParams.width is 0 (the kernel divides by it)".into());
    }
    let area = p
        .width
        .checked_mul(p.height)
        .ok_or_else(|| format!("RayGenParams.width {} x height {} overflows the kernel's u32", p.width, p.height))?;
    for ray in 0..p.n_rays {
        // The ray's index in its batch (a batch may come in chunks): the
        // hash input in both modes and the pixel in image mode.
        let index = p
            .first_pixel
            .checked_add(ray)
            .ok_or_else(|| format!("ray {ray}: RayGenParams.first_pixel {} + ray overflows u32", p.first_pixel))?;
        let h0 = pcg(p.seed ^ pcg(index));
        let (image, pixel, offset) = if p.mode == 0 {
            if p.n_images == 0 || area == 0 {
                return Err(format!(
                    "RayGenParams.n_images {} / width x height {area}: training mode draws modulo both, which must be > 0",
                    p.n_images
                ));
            }
            let h1 = pcg(h0);
            let h2 = pcg(h1);
            let h3 = pcg(h2);
            (h0 % p.n_images, h1 % area, random_offset(h2, h3, p.pixel_centers))
        } else if p.mode == 2 {
            if p.n_kept == 0 || p.n_kept as usize > kept.len() || area == 0 {
                return Err(format!(
                    "RayGenParams.n_kept {} ({} kept ids given) / width x height {area}: masked training draws modulo n_kept and divides by the area, both > 0",
                    p.n_kept,
                    kept.len()
                ));
            }
            let h1 = pcg(h0);
            let h2 = pcg(h1);
            let h3 = pcg(h2);
            let id = kept[(h1 % p.n_kept) as usize];
            (id / area, id % area, random_offset(h2, h3, p.pixel_centers))
        } else {
            (p.image, index, [0.5, 0.5])
        };
        if pixel >= area {
            return Err(format!("ray {ray}: pixel {pixel} of image {image} is outside its {}x{} pixels", p.width, p.height));
        }
        let cam = cameras
            .get(image as usize)
            .ok_or_else(|| format!("ray {ray}: image {image} has no camera ({} given)", cameras.len()))?;
        let index = u64::from(image) * u64::from(area) + u64::from(pixel);
        let rgba = usize::try_from(index)
            .ok()
            .filter(|_| index <= u64::from(u32::MAX))
            .and_then(|i| pixels.get(i))
            .ok_or_else(|| {
                format!("ray {ray}: pixel {pixel} of image {image} is word {index}, beyond the {} pixel words given", pixels.len())
            })?;

        let px = f64::from(pixel % p.width) + f64::from(offset[0]);
        let py = f64::from(pixel / p.width) + f64::from(offset[1]);
        let [fx, fy, cx, cy] = cam.intrinsics.map(f64::from);
        let seen = [(px - cx) / fx, (py - cy) / fy];
        let d_cam = lens_direction(seen, cam.distortion.map(f64::from), cam.lens[0])
            .ok_or_else(|| format!("ray {ray}: image {image}'s camera has lens model {} (0 and 1 exist)", cam.lens[0]))?;
        let world = cam.c2w.map(|row| (0..3).map(|a| f64::from(row[a]) * d_cam[a]).sum::<f64>());
        let norm = world.iter().map(|v| v * v).sum::<f64>().sqrt();
        let view = world.map(|v| v / norm);
        let mut origin = cam.c2w.map(|row| f64::from(row[3]));
        let mut direction = view;
        let (mut near, mut far) = (p.near, p.far);
        if p.ndc == 1 {
            (origin, direction) =
                to_ndc(origin, direction, [fx, fy], [f64::from(p.width), f64::from(p.height)]);
            (near, far) = (0.0, 1.0);
        }
        let v4 = |v: [f64; 3], w: f32| [v[0] as f32, v[1] as f32, v[2] as f32, w];
        out.rays.push(Ray { origin: v4(origin, near), direction: v4(direction, far), view: v4(view, 0.0) });

        let bg = if p.bg_mode == 1 {
            let b1 = pcg(h0 ^ 0x9e37_79b9);
            let b2 = pcg(b1);
            let b3 = pcg(b2);
            [unit_float(b1), unit_float(b2), unit_float(b3)]
        } else {
            [p.bg_r, p.bg_g, p.bg_b]
        };
        let a = channel(*rgba, 24);
        for (c, shift) in [0u32, 8, 16].into_iter().enumerate() {
            let bgc = f64::from(bg[c]);
            out.targets.push((channel(*rgba, shift) * a + bgc * (1.0 - a)) as f32);
            out.background.push(bg[c]);
        }
        out.sources.push((image, pixel));
    }
    Ok(out)
}

/// One sample of the march: where and with which step it was taken.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MarchedSample {
    pub t: f32,
    /// The step at `t` (the compositor's delta).
    pub delta: f32,
    /// `o + t d` in the unit cube of the box.
    pub position: [f32; 3],
    /// The ray's unit world view direction.
    pub direction: [f32; 3],
}

/// What [`march_write`] writes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarchWritten {
    /// `(min(offset, capacity), samples written)` per ray.
    pub ranges: Vec<RayRange>,
    /// Every ray's written samples, rays in order: ray `r`'s go to sample
    /// slots `ranges[r].first ..`.
    pub samples: Vec<MarchedSample>,
}

impl MarchWritten {
    /// `(slot, sample)` of every sample written.
    pub fn slots(&self) -> impl Iterator<Item = (usize, &MarchedSample)> + '_ {
        let mut it = self.samples.iter();
        self.ranges.iter().flat_map(move |r| {
            let first = r.first as usize;
            (0..r.count as usize).zip(it.by_ref()).map(move |(i, s)| (first + i, s)).collect::<Vec<_>>()
        })
    }

    /// The `Sample` the kernel stores for a marched sample (sigma and rgb zero).
    pub fn sample(s: &MarchedSample) -> Sample {
        Sample { sigma: 0.0, r: 0.0, g: 0.0, b: 0.0, delta: s.delta, t: s.t }
    }
}

/// 32-bit words of `cascades` `res`^3 occupancy bitfields (0 cascades
/// count as 1), `None` if the kernel's u32 cell index would overflow.
pub fn grid_words(res: u32, cascades: u32) -> Option<usize> {
    let cells = u64::from(res).pow(3) * u64::from(cascades.max(1));
    (cells <= u64::from(u32::MAX)).then(|| cells.div_ceil(32) as usize)
}

/// The most mip levels a bitfield carries ([`mips_for`]).
pub const MAX_MIPS: u32 = 6;

/// The mip levels a `res` grid pools (`kernels/common/bitfield.wgsl`): one
/// per halving while the side stays even and at least 2, at most
/// [`MAX_MIPS`] (128: blocks of 2 to 64 cells per axis).
pub fn mips_for(res: u32) -> u32 {
    let mut m = 0;
    while m < MAX_MIPS && res.is_multiple_of(2 << m) && res >> (m + 1) >= 2 {
        m += 1;
    }
    m
}

/// Words of mip level `m` (0: the cells): `cascades (res >> m)^3` bits in
/// whole words, if the kernel's u32 arithmetic (bits + 31) holds them.
pub fn mip_words(res: u32, cascades: u32, m: u32) -> Option<usize> {
    let side = u64::from(res.checked_shr(m).unwrap_or(0));
    let bits = side.pow(3) * u64::from(cascades.max(1));
    (bits + 31 <= u64::from(u32::MAX)).then(|| bits.div_ceil(32) as usize)
}

/// First word of mip level `m` (level 0, the cells, starts at word 0).
pub fn mip_first_word(res: u32, cascades: u32, m: u32) -> Option<usize> {
    (0..m).map(|j| mip_words(res, cascades, j)).sum()
}

/// Words of a bitfield holding the cells and mip levels 1..=`mips`.
pub fn bitfield_words(res: u32, cascades: u32, mips: u32) -> Option<usize> {
    mip_first_word(res, cascades, mips + 1)
}

// The kernel's f32 helpers, operation for operation. WGSL `clamp(e, lo, hi)`
// is `min(max(e, lo), hi)` (Rust's `f32::clamp` would panic on lo > hi).

fn box_min(p: &MarchParams) -> [f32; 3] {
    [p.aabb_min_x, p.aabb_min_y, p.aabb_min_z]
}

fn box_max(p: &MarchParams) -> [f32; 3] {
    [p.aabb_max_x, p.aabb_max_y, p.aabb_max_z]
}

/// `dt(t) = clamp(t cone_angle, min_step, max_step)`.
pub fn step_size(t: f32, p: &MarchParams) -> f32 {
    (t * p.cone_angle).max(p.min_step).min(p.max_step)
}

fn n_cascades(p: &MarchParams) -> u32 {
    p.cascades.max(1)
}

/// `2^e` exactly (WGSL `ldexp(1.0, e)`), for the cascades' |e| < 127.
pub fn pow2(e: i32) -> f32 {
    f32::from_bits(((127 + e) as u32) << 23)
}

/// Cascade `k`'s size relative to the box, `s_k = 2^(k - (K-1))`.
fn cascade_scale(k: u32, p: &MarchParams) -> f32 {
    pow2(k as i32 - (n_cascades(p) as i32 - 1))
}

/// Cascade `k`'s box: the box shrunk by `s_k` around its centre.
pub fn cascade_box(k: u32, p: &MarchParams) -> ([f32; 3], [f32; 3]) {
    let (lo, hi) = (box_min(p), box_max(p));
    let s = cascade_scale(k, p);
    let shrink = |a: usize| 0.5 * (1.0 - s) * (hi[a] - lo[a]);
    ([0, 1, 2].map(|a| lo[a] + shrink(a)), [0, 1, 2].map(|a| hi[a] - shrink(a)))
}

/// The cascade `x` is looked up in for a step of `dt`: the smallest that
/// holds `x` and whose cells are at least `dt` wide (the last if none).
pub fn cascade_at(x: [f32; 3], dt: f32, p: &MarchParams) -> u32 {
    let (lo, hi) = (box_min(p), box_max(p));
    let extent = [0, 1, 2].map(|a| hi[a] - lo[a]);
    let u = [0, 1, 2].map(|a| 2.0 * ((x[a] - lo[a]) / extent[a] - 0.5).abs());
    let m = u[0].max(u[1].max(u[2]));
    let cell = extent[0].min(extent[1].min(extent[2])) / p.grid_res as f32;
    let (mut k, mut s) = (0u32, cascade_scale(0, p));
    while k + 1 < n_cascades(p) && (m > s || dt > s * cell) {
        k += 1;
        s *= 2.0;
    }
    k
}

fn grid_coord(x: [f32; 3], k: u32, p: &MarchParams) -> [f32; 3] {
    let res = p.grid_res as f32;
    let (lo, hi) = cascade_box(k, p);
    [0, 1, 2].map(|a| ((x[a] - lo[a]) / (hi[a] - lo[a]) * res).max(0.0).min(res - 0.5))
}

/// Whether cascade `k`'s cell of `x` is occupied (always, for `grid_res`
/// 0). A word beyond `bits` counts as empty (the cpu device refuses such
/// launches).
fn occupied(x: [f32; 3], k: u32, bits: &[u32], p: &MarchParams) -> bool {
    if p.grid_res == 0 {
        return true;
    }
    let c = grid_coord(x, k, p).map(|g| g.floor() as u32);
    let r = p.grid_res;
    let first = k.wrapping_mul(r.wrapping_mul(r).wrapping_mul(r));
    let cell = first.wrapping_add(c[0].wrapping_add(r.wrapping_mul(c[1].wrapping_add(r.wrapping_mul(c[2])))));
    bits.get((cell >> 5) as usize).is_some_and(|w| (w >> (cell & 31)) & 1 == 1)
}

/// Whether the block of mip level `m >= 1` of cascade `k` around `x` (its
/// `2^m` cells per axis; the level's words from `first`) holds an occupied
/// cell. A word beyond `bits` counts as occupied ([`check_march`] refuses
/// such bitfields).
fn block_occupied(x: [f32; 3], k: u32, m: u32, first: usize, bits: &[u32], p: &MarchParams) -> bool {
    let c = grid_coord(x, k, p).map(|g| (g.floor() as u32) >> m);
    let side = p.grid_res >> m;
    let bit = k.wrapping_mul(side.wrapping_mul(side).wrapping_mul(side)).wrapping_add(c[0].wrapping_add(side.wrapping_mul(c[1].wrapping_add(side.wrapping_mul(c[2])))));
    bits.get(first + (bit >> 5) as usize).is_none_or(|w| (w >> (bit & 31)) & 1 == 1)
}

/// The coarsest mip level (0: the cell, up to `p.mips`) whose block of
/// cascade `k` around the empty cell of `x` is empty.
fn empty_mip(x: [f32; 3], k: u32, bits: &[u32], p: &MarchParams) -> u32 {
    let mut m = 0;
    let mut first = mip_first_word(p.grid_res, p.cascades, 1).unwrap_or(usize::MAX);
    while m < p.mips && !block_occupied(x, k, m + 1, first, bits, p) {
        m += 1;
        first = first.saturating_add(mip_words(p.grid_res, p.cascades, m).unwrap_or(usize::MAX));
    }
    m
}

/// Distance along the ray to where it leaves the block of `2^m` cells per
/// axis of cascade `k` around `x` (`m` = 0: the cell containing `x`).
fn cell_exit(x: [f32; 3], d: [f32; 3], k: u32, m: u32, p: &MarchParams) -> f32 {
    let g = grid_coord(x, k, p);
    let (lo, hi) = cascade_box(k, p);
    let res = p.grid_res as f32;
    // The block's lower corner and side in cells: exact in f32.
    let size = (1u32 << m) as f32;
    let mut exit = 3.0e38f32;
    for a in 0..3 {
        let dg = d[a] * (res / (hi[a] - lo[a]));
        let cell = (g[a].floor() / size).floor() * size;
        if dg > 0.0 {
            exit = exit.min((cell + size - g[a]) / dg);
        } else if dg < 0.0 {
            exit = exit.min((cell - g[a]) / dg);
        }
    }
    exit.max(0.0)
}

/// The coarsest cascade from `k` up whose cell around `x` is empty (the
/// march skips that whole cell).
fn empty_cascade(x: [f32; 3], k: u32, bits: &[u32], p: &MarchParams) -> u32 {
    let mut level = k;
    while level + 1 < n_cascades(p) && !occupied(x, level + 1, bits, p) {
        level += 1;
    }
    level
}

/// `(first t, t1, t0 < t1)`: the slab test (Kay & Kajiya 1986) clipped to
/// the ray's [near, far], and the jittered first sample.
fn march_start(ray: &Ray, p: &MarchParams, index: u32) -> (f32, f32, bool) {
    let (lo, hi) = (box_min(p), box_max(p));
    let mut t_lo = [0.0f32; 3];
    let mut t_hi = [0.0f32; 3];
    for a in 0..3 {
        let inv = 1.0 / ray.direction[a];
        let ta = (lo[a] - ray.origin[a]) * inv;
        let tb = (hi[a] - ray.origin[a]) * inv;
        t_lo[a] = ta.min(tb);
        t_hi[a] = ta.max(tb);
    }
    let t0 = t_lo[0].max(t_lo[1]).max(t_lo[2]).max(ray.origin[3]);
    let t1 = t_hi[0].min(t_hi[1]).min(t_hi[2]).min(ray.direction[3]);
    let u = if p.jitter == 1 { unit_float(pcg(p.seed ^ pcg(index ^ 0x85eb_ca6b))) } else { 0.0 };
    (t0 + u * step_size(t0, p), t1, t0 < t1)
}

/// The march of one ray, `emit` called per sample (at most `limit`).
/// Returns the number of samples and, if the kernel would never finish, the
/// `t` where a step past an empty cell no longer advances in f32.
fn march(ray: &Ray, index: u32, bits: &[u32], p: &MarchParams, limit: u32, emit: impl FnMut(MarchedSample)) -> (u32, Option<f32>) {
    let (start, t1, ok) = march_start(ray, p, index);
    if !ok {
        return (0, None);
    }
    march_on(ray, bits, p, Resume { t: start, t1, n: 0 }, limit, emit)
}

/// Where a march's loop stands: at `t`, `n` samples emitted, ending at `t1`.
#[derive(Clone, Copy)]
struct Resume {
    t: f32,
    t1: f32,
    n: u32,
}

/// [`march`]'s loop from `at` on (its state is `t` and `n` alone, so a loop
/// resumed there emits what the whole march would have emitted from there).
fn march_on(ray: &Ray, bits: &[u32], p: &MarchParams, at: Resume, limit: u32, mut emit: impl FnMut(MarchedSample)) -> (u32, Option<f32>) {
    let Resume { t: start, t1, n: first_n } = at;
    let lo = box_min(p);
    let hi = box_max(p);
    let extent = [0, 1, 2].map(|a| hi[a] - lo[a]);
    let o = [ray.origin[0], ray.origin[1], ray.origin[2]];
    let d = [ray.direction[0], ray.direction[1], ray.direction[2]];
    let view = [ray.view[0], ray.view[1], ray.view[2]];
    let mut n = first_n;
    let mut t = start;
    while t < t1 && n < limit {
        let x = [0, 1, 2].map(|a| o[a] + t * d[a]);
        let dt = step_size(t, p);
        let k = cascade_at(x, dt, p);
        let hit = occupied(x, k, bits, p);
        let next = if hit {
            let s = MarchedSample { t, delta: dt, position: [0, 1, 2].map(|a| (x[a] - lo[a]) / extent[a]), direction: view };
            emit(s);
            n += 1;
            if t + dt == t {
                // Every remaining iteration is this one (bounded by `limit`).
                while n < limit {
                    emit(s);
                    n += 1;
                }
                break;
            }
            t + dt
        } else {
            let level = empty_cascade(x, k, bits, p);
            let exit = cell_exit(x, d, level, empty_mip(x, level, bits, p), p);
            let next = t + dt.max((exit / dt).ceil() * dt);
            if next == t {
                return (n, Some(t));
            }
            next
        };
        t = next;
    }
    (n, None)
}

/// The samples of ray `index` (its jitter hash input), at most `limit`, in
/// f32 in the kernel's operation order. A march the kernel would never end
/// (a step past an empty cell that does not advance `t` in f32) ends where
/// it stalls: [`march_count`] and [`march_write`] report it instead.
pub fn march_ray(ray: &Ray, index: u32, bits: &[u32], p: &MarchParams, limit: u32) -> Vec<MarchedSample> {
    let mut out = Vec::new();
    march(ray, index, bits, p, limit, |s| out.push(s));
    out
}

/// What [`march_count`] and [`march_write`] check before marching: enough
/// rays and bitfield words for the parameters.
pub fn check_march(rays: &[Ray], bits: &[u32], p: &MarchParams) -> Result<(), String> {
    if rays.len() < p.n_rays as usize {
        return Err(format!("MarchParams.n_rays {} but {} rays given", p.n_rays, rays.len()));
    }
    if p.grid_res > 0 {
        let words = grid_words(p.grid_res, p.cascades).ok_or_else(|| {
            format!("MarchParams.grid_res {} x {} cascades: the cells overflow the kernel's u32 index", p.grid_res, p.cascades)
        })?;
        if bits.len() < words {
            return Err(format!(
                "MarchParams.grid_res {} x {} cascades needs {words} bitfield words, {} given",
                p.grid_res, p.cascades, bits.len()
            ));
        }
        if p.mips > mips_for(p.grid_res) {
            return Err(format!("MarchParams.mips {}: a {}^3 grid has at most {} mip levels", p.mips, p.grid_res, mips_for(p.grid_res)));
        }
        let words = bitfield_words(p.grid_res, p.cascades, p.mips).ok_or_else(|| {
            format!("MarchParams.grid_res {} x {} cascades: the cells overflow the kernel's u32 word count", p.grid_res, p.cascades)
        })?;
        if bits.len() < words {
            return Err(format!(
                "MarchParams.mips {}: the cells and their mip levels need {words} bitfield words, {} given",
                p.mips,
                bits.len()
            ));
        }
    }
    Ok(())
}

fn stalled(r: u32, t: f32) -> String {
    format!("ray {r}: at t = {t} a step past an empty cell does not advance t in f32; the kernel would never finish")
}

/// `march_count`: samples per ray (at most `max_samples`).
pub fn march_count(rays: &[Ray], bits: &[u32], p: &MarchParams) -> Result<Vec<u32>, String> {
    check_march(rays, bits, p)?;
    (0..p.n_rays).zip(rays).map(|(r, ray)| count_ray(ray, r, bits, p)).collect()
}

/// [`march_count`] of ray number `r` alone (inputs checked by [`check_march`]).
pub fn count_ray(ray: &Ray, r: u32, bits: &[u32], p: &MarchParams) -> Result<u32, String> {
    match march(ray, r, bits, p, p.max_samples, |_| ()) {
        (n, None) => Ok(n),
        (_, Some(t)) => Err(stalled(r, t)),
    }
}

/// `march_count_resume`: [`march_count`]'s counts of rays whose far ends
/// `truncate_rays` may have pulled in, from their first march's samples
/// (`previous[r]` their range in `samples`, marched with the same
/// parameters but for `max_samples`, before the truncation). A ray's march
/// repeats its first march's steps, so ray `r` counts the first march's
/// samples with `t < t1` (at most `max_samples`); if that is all of them,
/// it marches on from `t_last + delta_last` (from its start if there are
/// none). The counts are [`march_count`]'s of the same rays. `Err` if fewer
/// than `n_rays` previous ranges are given or one is not inside `samples`.
pub fn march_count_resume(rays: &[Ray], bits: &[u32], previous: &[RayRange], samples: &[Sample], p: &MarchParams) -> Result<Vec<u32>, String> {
    check_resume(rays, bits, previous, samples, p)?;
    (0..p.n_rays).zip(rays).zip(previous).map(|((r, ray), &before)| count_ray_resume(ray, r, bits, before, samples, p)).collect()
}

/// What [`march_count_resume`] checks before counting: [`check_march`],
/// a previous range per ray and every one inside `samples` (the kernel
/// indexes `first + k` in u32).
pub fn check_resume(rays: &[Ray], bits: &[u32], previous: &[RayRange], samples: &[Sample], p: &MarchParams) -> Result<(), String> {
    check_march(rays, bits, p)?;
    if previous.len() < p.n_rays as usize {
        return Err(format!("MarchParams.n_rays {} but {} previous ranges given", p.n_rays, previous.len()));
    }
    for (r, g) in previous[..p.n_rays as usize].iter().enumerate() {
        let end = u64::from(g.first) + u64::from(g.count);
        if end > u64::from(u32::MAX) + 1 || end > samples.len() as u64 {
            return Err(format!("ray {r}: first-march samples {}..{end} outside the {} samples given", g.first, samples.len()));
        }
    }
    Ok(())
}

/// [`march_count_resume`] of ray number `r` alone (inputs checked by
/// [`check_resume`]).
pub fn count_ray_resume(ray: &Ray, r: u32, bits: &[u32], before: RayRange, samples: &[Sample], p: &MarchParams) -> Result<u32, String> {
    let (start, t1, ok) = march_start(ray, p, r);
    if !ok {
        return Ok(0);
    }
    let mut at = Resume { t: start, t1, n: 0 };
    while at.n < before.count && at.n < p.max_samples {
        let s = samples[(before.first + at.n) as usize];
        if !(s.t < t1) {
            break;
        }
        at = Resume { t: s.t + s.delta, n: at.n + 1, ..at };
    }
    if at.n < before.count {
        return Ok(at.n);
    }
    match march_on(ray, bits, p, at, p.max_samples, |_| ()) {
        (n, None) => Ok(n),
        (_, Some(t)) => Err(stalled(r, t)),
    }
}

/// [`march_write`] of ray number `r` alone, whose samples go from slot
/// `first`: its range and samples (inputs checked by [`check_march`]; the
/// overlap of two rays' slots is checked by [`gather_written`]).
pub fn write_ray(ray: &Ray, r: u32, bits: &[u32], p: &MarchParams, first: u32) -> Result<(RayRange, Vec<MarchedSample>), String> {
    let room = if first < p.capacity { (p.capacity - first).min(p.max_samples) } else { 0 };
    let mut samples = Vec::new();
    let (n, stall) = march(ray, r, bits, p, room, |s| samples.push(s));
    if let Some(t) = stall {
        return Err(stalled(r, t));
    }
    Ok((RayRange { first: first.min(p.capacity), count: n }, samples))
}

/// `Err` if two rays' written slots overlap (the kernel would race).
fn check_slots(ranges: &[RayRange]) -> Result<(), String> {
    let mut written: Vec<(u32, u32, usize)> =
        ranges.iter().enumerate().filter(|(_, g)| g.count > 0).map(|(r, g)| (g.first, g.count, r)).collect();
    written.sort_unstable();
    for w in written.windows(2) {
        let ((a_first, a_count, a), (b_first, _, b)) = (w[0], w[1]);
        if u64::from(a_first) + u64::from(a_count) > u64::from(b_first) {
            return Err(format!("rays {a} and {b} both write sample slot {b_first} (offsets overlap): the kernel would race"));
        }
    }
    Ok(())
}

/// `march_write`: ray `r` writes its samples from slot `offsets[r]`, at
/// most `min(capacity - offsets[r], max_samples)` of them (none once the
/// offset reaches `capacity`), and its range `(min(offsets[r], capacity), n)`.
/// `Err` if two rays would write the same slot (the kernel would race).
pub fn march_write(rays: &[Ray], bits: &[u32], offsets: &[u32], p: &MarchParams) -> Result<MarchWritten, String> {
    check_write(rays, bits, offsets, p)?;
    let per_ray = (0..p.n_rays)
        .zip(rays)
        .zip(offsets)
        .map(|((r, ray), &first)| write_ray(ray, r, bits, p, first))
        .collect::<Result<Vec<_>, _>>()?;
    gather_written(per_ray)
}

/// What [`march_write`] checks before marching: [`check_march`] and an
/// offset per ray.
pub fn check_write(rays: &[Ray], bits: &[u32], offsets: &[u32], p: &MarchParams) -> Result<(), String> {
    check_march(rays, bits, p)?;
    if offsets.len() < p.n_rays as usize {
        return Err(format!("MarchParams.n_rays {} but {} offsets given", p.n_rays, offsets.len()));
    }
    Ok(())
}

/// [`march_write`]'s result from every ray's [`write_ray`], rays in order;
/// `Err` if two rays' slots overlap.
pub fn gather_written(per_ray: Vec<(RayRange, Vec<MarchedSample>)>) -> Result<MarchWritten, String> {
    let mut out = MarchWritten::default();
    for (range, samples) in per_ray {
        out.ranges.push(range);
        out.samples.extend(samples);
    }
    check_slots(&out.ranges)?;
    Ok(out)
}

/// `pack_samples`: `samples[i]`'s sigma and rgb become network output `i`
/// (delta and t kept), for `i < samples.len()`.
pub fn pack_samples(sigma: &[f32], rgb: &[f32], samples: &[Sample]) -> Result<Vec<Sample>, String> {
    let n = samples.len();
    if sigma.len() < n || rgb.len() < 3 * n {
        return Err(format!("{n} samples need {n} sigmas and {} rgb floats, given {} and {}", 3 * n, sigma.len(), rgb.len()));
    }
    Ok(samples
        .iter()
        .zip(sigma)
        .zip(rgb.chunks_exact(3))
        .map(|((s, &sigma), c)| Sample { sigma, r: c[0], g: c[1], b: c[2], ..*s })
        .collect())
}

/// `unpack_grads`: `(dL/dsigma per sample, dL/drgb 3 per sample)` from the
/// compositor's `(dsigma, dr, dg, db)` per sample.
pub fn unpack_grads(grads: &[[f32; 4]]) -> (Vec<f32>, Vec<f32>) {
    (grads.iter().map(|g| g[0]).collect(), grads.iter().flat_map(|g| [g[1], g[2], g[3]]).collect())
}

/// `reuse_sources`: for each ray `r < n_rays` and each `k <
/// ranges[r].count`, `sources[ranges[r].first + k]` = `previous[r].first +
/// k` if `k < previous[r].count` (the first march's row of that sample:
/// the k-th sample of a ray is the same point in both marches of the
/// occlusion pass), else `u32::MAX` (no row). Nothing else is written.
/// `Err` (nothing written) if fewer than `n_rays` ranges are given or a
/// ray's range is not inside `sources`.
pub fn reuse_sources(ranges: &[RayRange], previous: &[RayRange], sources: &mut [u32], n_rays: u32) -> Result<(), String> {
    let n = n_rays as usize;
    if ranges.len() < n || previous.len() < n {
        return Err(format!("ReuseParams.n_rays {n} but {} ranges and {} previous ranges given", ranges.len(), previous.len()));
    }
    for (r, g) in ranges[..n].iter().enumerate() {
        let end = u64::from(g.first) + u64::from(g.count);
        if end > sources.len() as u64 {
            return Err(format!("ray {r}: samples {}..{end} outside the {} sources", g.first, sources.len()));
        }
    }
    for (g, before) in ranges[..n].iter().zip(&previous[..n]) {
        for k in 0..g.count {
            sources[(g.first + k) as usize] = if k < before.count { before.first.wrapping_add(k) } else { u32::MAX };
        }
    }
    Ok(())
}

// Truncation is computed in f32 like the march, for the same reason: the
// decision "T < min_transmittance after sample k" is discontinuous in T, so
// an f64 transmittance would disagree with every f32 kernel (and with the
// f32 compositor whose early stop it predicts) on rays whose T lands within
// rounding of the threshold. The running product T *= exp(-(sigma delta))
// is evaluated in the kernel's order, one rounding per operation; a GPU's
// exp may be a few ulps off (Vulkan allows 3 + 2|x| ulp), which can flip the
// decision only for such rays.

/// `truncate_rays`: for each ray `r < n_rays`, the transmittance over its
/// samples `ranges[r].first ..+ count` (`T *= exp(-(sigma_k delta_k))`, in
/// f32, the compositor's accumulation); at the first sample `k` after which
/// `T < min_transmittance` the ray's far (`direction[3]`) becomes
/// `min(far, t_k + delta_k / 2)`. No other field, and no ray at or past
/// `n_rays`, is touched. `Err` (nothing written) names the first ray whose
/// range is not inside `samples` and `sigma`, or if fewer than `n_rays`
/// ranges or rays are given. The whole range is checked, not only the
/// prefix the kernel happens to read before it stops: a range past the
/// buffers is the caller's bug whatever the densities.
pub fn truncate_rays(ranges: &[RayRange], samples: &[Sample], sigma: &[f32], rays: &mut [Ray], p: &TruncateParams) -> Result<(), String> {
    let n = p.n_rays as usize;
    if ranges.len() < n || rays.len() < n {
        return Err(format!("TruncateParams.n_rays {n} but {} ranges and {} rays given", ranges.len(), rays.len()));
    }
    for (r, g) in ranges[..n].iter().enumerate() {
        let end = u64::from(g.first) + u64::from(g.count);
        // The kernel indexes `first + k` in u32: past u32::MAX it would wrap.
        if end > u64::from(u32::MAX) + 1 || end > samples.len() as u64 || end > sigma.len() as u64 {
            return Err(format!(
                "ray {r}: samples {}..{end} outside the {} samples / {} densities given",
                g.first,
                samples.len(),
                sigma.len()
            ));
        }
    }
    for (g, ray) in ranges[..n].iter().zip(&mut rays[..n]) {
        let range = g.first as usize..(g.first + g.count) as usize;
        let mut transmittance = 1.0f32;
        for (s, &density) in samples[range.clone()].iter().zip(&sigma[range]) {
            transmittance *= (-(density * s.delta)).exp();
            if transmittance < p.min_transmittance {
                ray.direction[3] = ray.direction[3].min(s.t + 0.5 * s.delta);
                break;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn sizes_match_the_wgsl() {
        assert_eq!(size_of::<Camera>(), 96);
        assert_eq!(size_of::<Ray>(), 48);
        assert_eq!(size_of::<RayGenParams>(), 68);
        assert_eq!(size_of::<MarchParams>(), 68);
        assert_eq!(size_of::<CountParams>(), 4);
        assert_eq!(size_of::<TruncateParams>(), 8);
    }

    fn camera(c2w: [[f32; 4]; 3], distortion: [f32; 4]) -> Camera {
        // 3x3 image, principal point at its center.
        Camera { c2w, intrinsics: [2.0, 2.0, 1.5, 1.5], distortion, lens: [LENS_RADIAL_TANGENTIAL, 0, 0, 0] }
    }

    fn image_params(n_rays: u32, first_pixel: u32) -> RayGenParams {
        RayGenParams { n_rays, mode: 1, first_pixel, n_images: 1, width: 3, height: 3, near: 0.1, far: 10.0, ..Default::default() }
    }

    #[test]
    fn the_center_pixel_looks_down_minus_z_through_the_pose() {
        // 90 degrees about +y: camera -z goes to world -x.
        let rot = [[0.0, 0.0, 1.0, 0.5], [0.0, 1.0, 0.0, -1.0], [-1.0, 0.0, 0.0, 2.0]];
        let cams = [camera(rot, [0.1, 0.01, 0.001, 0.002])];
        let g = generate_rays(&cams, &[0xff00_00ff; 9], &image_params(1, 4)).unwrap();
        let r = g.rays[0];
        // The center is a fixed point of the distortion (x = y = 0).
        assert_eq!(r.direction, [-1.0, 0.0, 0.0, 10.0]);
        assert_eq!(r.view, [-1.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.origin, [0.5, -1.0, 2.0, 0.1]);
        // Opaque red on the black default background.
        assert_eq!(g.targets, [1.0, 0.0, 0.0]);
        assert_eq!(g.sources, [(0, 4)]);
    }

    #[test]
    fn pixels_right_and_below_the_center_go_right_and_down() {
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let g = generate_rays(&[camera(id, [0.0; 4])], &[0; 9], &image_params(9, 0)).unwrap();
        // Pixel 5: (2.5, 1.5) -> x = 0.5; pixel 7: (1.5, 2.5) -> y = 0.5, i.e. -y up.
        let n = (1.0f64 + 0.25).sqrt();
        let d5 = g.rays[5].view;
        let d7 = g.rays[7].view;
        assert!((f64::from(d5[0]) - 0.5 / n).abs() < 1e-7 && d5[1] == 0.0 && (f64::from(d5[2]) + 1.0 / n).abs() < 1e-7);
        assert!(d7[0] == 0.0 && (f64::from(d7[1]) + 0.5 / n).abs() < 1e-7);
    }

    #[test]
    fn undistortion_inverts_the_distortion_model() {
        let k = [0.1, -0.05, 0.002, -0.003];
        for i in 0..11 {
            for j in 0..11 {
                let u = [-0.5 + 0.1 * f64::from(i), -0.4 + 0.08 * f64::from(j)];
                let back = undistort(distort(u, k), k);
                assert!((back[0] - u[0]).abs() < 1e-6 && (back[1] - u[1]).abs() < 1e-6, "{u:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn the_fisheye_direction_inverts_the_fisheye_model() {
        // A strong fisheye (GoPro-like) and the plain equidistant one, out to
        // 100 degrees off the axis.
        for k in [[0.05, -0.01, 0.004, -0.0005], [0.0; 4]] {
            for i in 0..=20 {
                for j in 0..=20 {
                    let v = [-1.0 + 0.1 * f64::from(i), -0.8 + 0.08 * f64::from(j), 0.3];
                    let n = v.iter().map(|a| a * a).sum::<f64>().sqrt();
                    let back = fisheye_direction(fisheye_distort(v, k), k);
                    for a in 0..3 {
                        assert!((back[a] - v[a] / n).abs() < 1e-9, "{k:?} {v:?} -> {back:?}");
                    }
                }
            }
        }
        // The equidistant model: theta_d is the angle itself.
        let d = fisheye_distort([1.0, 0.0, 0.0], [0.0; 4]);
        assert!((d[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-15 && d[1] == 0.0);
    }

    #[test]
    fn a_fisheye_camera_sees_sideways_where_a_pinhole_cannot() {
        // Pixel 5 of the 3x3 image is x = 0.5: with the equidistant fisheye
        // it looks 0.5 rad off the axis, not atan(0.5).
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let fisheye = Camera { lens: [LENS_FISHEYE, 0, 0, 0], ..camera(id, [0.0; 4]) };
        let g = generate_rays(&[fisheye], &[0; 9], &image_params(9, 0)).unwrap();
        let v = g.rays[5].view.map(f64::from);
        assert!((v[0] - 0.5f64.sin()).abs() < 1e-7 && v[1] == 0.0 && (v[2] + 0.5f64.cos()).abs() < 1e-7, "{v:?}");
        let other = Camera { lens: [7, 0, 0, 0], ..fisheye };
        let e = generate_rays(&[other], &[0; 9], &image_params(1, 0)).unwrap_err();
        assert!(e.contains("lens model 7"), "{e}");
    }

    #[test]
    fn ndc_maps_the_near_plane_to_minus_one_and_infinity_to_one() {
        let o = [0.1, -0.2, 0.5];
        let n = (0.04f64 + 0.01 + 1.0).sqrt();
        let d = [0.2 / n, 0.1 / n, -1.0 / n];
        let (focal, size) = ([300.0, 250.0], [400.0, 300.0]);
        let (on, dn) = to_ndc(o, d, focal, size);
        assert!((on[2] + 1.0).abs() < 1e-12);
        assert!((on[2] + dn[2] - 1.0).abs() < 1e-12);
        // Every world point of the ray beyond z = -1 is on the NDC ray, at
        // t' = 1 - o_z / z (Mildenhall et al., eq. 15, with o on the near plane).
        for t in [1.7, 3.0, 10.0, 1e4] {
            let p = [0, 1, 2].map(|a| o[a] + t * d[a]);
            let ndc = [-focal[0] / (size[0] / 2.0) * p[0] / p[2], -focal[1] / (size[1] / 2.0) * p[1] / p[2], 1.0 + 2.0 / p[2]];
            let tp = 1.0 - (-1.0) / p[2];
            for a in 0..3 {
                assert!((on[a] + tp * dn[a] - ndc[a]).abs() < 1e-9, "t {t} axis {a}");
            }
        }
        let cams = [camera([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]], [0.0; 4])];
        let g = generate_rays(&cams, &[0; 9], &RayGenParams { ndc: 1, ..image_params(9, 0) }).unwrap();
        for r in &g.rays {
            assert_eq!((r.origin[2], r.origin[3], r.direction[3]), (-1.0, 0.0, 1.0));
            assert!((r.origin[2] + r.direction[2] - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn training_rays_draw_valid_pixels_and_composite_on_random_backgrounds() {
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let cams = [camera(id, [0.0; 4]); 2];
        // Image 0 fully transparent, image 1 half-transparent white.
        let pixels: Vec<u32> = (0..18).map(|i| if i < 9 { 0x00ff_ffff } else { 0x80ff_ffff }).collect();
        let p = RayGenParams { n_rays: 64, mode: 0, n_images: 2, width: 3, height: 3, seed: 7, bg_mode: 1, near: 0.0, far: 5.0, ..Default::default() };
        let g = generate_rays(&cams, &pixels, &p).unwrap();
        let mut images = [0; 2];
        for r in 0..64 {
            let (image, pixel) = g.sources[r];
            assert!(pixel < 9);
            images[image as usize] += 1;
            let a = if image == 0 { 0.0 } else { 128.0 / 255.0 };
            for c in 0..3 {
                let bg = f64::from(g.background[3 * r + c]);
                assert!((0.0..1.0).contains(&bg));
                assert!((f64::from(g.targets[3 * r + c]) - (a + bg * (1.0 - a))).abs() < 1e-7);
            }
        }
        assert!(images[0] > 10 && images[1] > 10, "{images:?}");
        assert!(generate_rays(&cams[..1], &pixels, &p).unwrap_err().contains("image 1"));
        assert!(generate_rays(&cams, &pixels[..9], &p).unwrap_err().contains("beyond"));
        assert!(generate_rays(&cams, &pixels, &image_params(2, 8)).unwrap_err().contains("pixel 9"));
    }

    #[test]
    fn masked_training_rays_draw_only_kept_pixels_and_all_of_them() {
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let cams = [camera(id, [0.0; 4]); 2];
        // Pixel word i holds i, so a target names its pixel.
        let pixels: Vec<u32> = (0..18).map(|i| 0xff00_0000 | i).collect();
        // Image 0: pixels 0, 4, 8; image 1: pixel 2 and 7.
        let kept = [0, 4, 8, 9 + 2, 9 + 7];
        let p = RayGenParams { n_rays: 4000, mode: 2, n_images: 2, width: 3, height: 3, seed: 11, n_kept: 5, far: 5.0, ..Default::default() };
        let g = generate_rays_kept(&cams, &pixels, &kept, &p).unwrap();
        let mut hits = [0u32; 5];
        for (r, &(image, pixel)) in g.sources.iter().enumerate() {
            let word = image * 9 + pixel;
            let k = kept.iter().position(|&k| k == word).unwrap_or_else(|| panic!("ray {r} hit masked pixel {pixel} of image {image}"));
            hits[k] += 1;
            assert!((f64::from(g.targets[3 * r]) - f64::from(word) / 255.0).abs() < 1e-7);
        }
        // Uniform over the kept pixels: 800 each, binomial sd ~25.
        assert!(hits.iter().all(|&h| (700..900).contains(&h)), "{hits:?}");
        // Mode 0 ignores the list; same seed, same rays as without it.
        let p0 = RayGenParams { mode: 0, ..p };
        assert_eq!(generate_rays_kept(&cams, &pixels, &kept, &p0).unwrap(), generate_rays(&cams, &pixels, &p0).unwrap());
        assert!(generate_rays_kept(&cams, &pixels, &kept[..4], &p).unwrap_err().contains("n_kept 5"));
        assert!(generate_rays_kept(&cams, &pixels, &kept, &RayGenParams { n_kept: 0, ..p }).unwrap_err().contains("n_kept 0"));
        // A kept id past the images is named like any other bad pixel.
        let bad = [0, 4, 8, 9 + 2, 18];
        assert!(generate_rays_kept(&cams, &pixels, &bad, &p).is_err());
    }

    #[test]
    fn centered_random_rays_draw_the_same_pixels_through_their_centers() {
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let cams = [camera(id, [0.0; 4]); 2];
        let pixels: Vec<u32> = (0..18).map(|i| 0xff00_0000 | i).collect();
        let jittered = RayGenParams { n_rays: 64, mode: 0, n_images: 2, width: 3, height: 3, seed: 7, far: 5.0, ..Default::default() };
        let centered = RayGenParams { pixel_centers: 1, ..jittered };
        let (j, c) = (generate_rays(&cams, &pixels, &jittered).unwrap(), generate_rays(&cams, &pixels, &centered).unwrap());
        // Same draw, same targets; only the ray through the pixel moves.
        assert_eq!((&j.sources, &j.targets), (&c.sources, &c.targets));
        let mut moved = 0;
        for (r, &(image, pixel)) in c.sources.iter().enumerate() {
            // The centered ray is image mode's ray for that pixel.
            let one = RayGenParams { n_rays: 1, mode: 1, image, first_pixel: pixel, ..jittered };
            assert_eq!(generate_rays(&cams, &pixels, &one).unwrap().rays[0], c.rays[r], "ray {r}");
            moved += usize::from(j.rays[r] != c.rays[r]);
        }
        assert_eq!(moved, 64);
    }

    /// A unit box, uniform steps of 1/64, no jitter.
    fn march_params(grid_res: u32) -> MarchParams {
        MarchParams {
            n_rays: 1,
            max_samples: 1024,
            capacity: 1 << 20,
            grid_res,
            aabb_max_x: 1.0,
            aabb_max_y: 1.0,
            aabb_max_z: 1.0,
            min_step: 1.0 / 64.0,
            max_step: 1.0 / 64.0,
            ..Default::default()
        }
    }

    fn rays() -> Vec<Ray> {
        let mut out = Vec::new();
        for i in 0..20 {
            let a = 0.3 * f32::from(i as u8);
            let d = [a.cos() * 0.6, a.sin() * 0.6, -0.8];
            out.push(Ray { origin: [0.5 + 0.02 * i as f32, 0.5, 1.5, 0.0], direction: [d[0], d[1], d[2], 100.0], view: [d[0], d[1], d[2], 0.0] });
        }
        out
    }

    #[test]
    fn an_all_occupied_grid_marches_like_no_grid() {
        let full = vec![u32::MAX; grid_words(8, 1).unwrap()];
        let mut total = 0;
        for ray in rays() {
            let free = march_ray(&ray, 0, &[], &march_params(0), 1024);
            total += free.len();
            assert_eq!(free, march_ray(&ray, 0, &full, &march_params(8), 1024));
        }
        assert!(total > 200, "{total} samples");
    }

    #[test]
    fn an_empty_grid_gives_no_samples() {
        let empty = vec![0; grid_words(8, 1).unwrap()];
        let mut p = march_params(8);
        p.n_rays = 20;
        assert_eq!(march_count(&rays(), &empty, &p).unwrap(), vec![0; 20]);
    }

    #[test]
    fn samples_are_steps_of_dt_inside_the_box() {
        let ray = rays()[0];
        let s = march_ray(&ray, 0, &[], &march_params(0), 1024);
        for (a, b) in s.iter().zip(&s[1..]) {
            assert!(((b.t - a.t) - 1.0 / 64.0).abs() < 1e-6);
            assert_eq!(a.delta, 1.0 / 64.0);
        }
        for x in s.iter().flat_map(|s| s.position) {
            assert!((-1e-6..=1.0 + 1e-6).contains(&x));
        }
        assert_eq!(s[0].direction, [ray.view[0], ray.view[1], ray.view[2]]);
    }

    #[test]
    fn one_occupied_cell_gives_samples_only_inside_it() {
        let res = 4;
        let mut bits = vec![0; grid_words(res, 1).unwrap()];
        let (cx, cy, cz) = (2u32, 2u32, 1u32);
        let cell = cx + res * (cy + res * cz);
        bits[(cell / 32) as usize] |= 1 << (cell % 32);
        // Straight down through the cell's column, and an oblique ray.
        let down = Ray { origin: [0.6, 0.55, 1.5, 0.0], direction: [0.0, 0.0, -1.0, 10.0], view: [0.0, 0.0, -1.0, 0.0] };
        let n = (0.01f32 + 0.04 + 1.0).sqrt();
        let d = [0.1 / n, 0.2 / n, -1.0 / n];
        let oblique = Ray { origin: [0.6, 0.5, 1.0, 0.0], direction: [d[0], d[1], d[2], 10.0], view: [d[0], d[1], d[2], 0.0] };
        for ray in [down, oblique] {
            let s = march_ray(&ray, 0, &bits, &march_params(res), 1024);
            assert!(s.len() >= 8, "{} samples", s.len());
            for x in &s {
                let c = x.position.map(|u| (u * res as f32).floor() as u32);
                assert_eq!(c, [cx, cy, cz], "{x:?}");
            }
        }
    }

    #[test]
    fn the_write_pass_reproduces_the_count_pass_and_respects_the_capacity() {
        let bits: Vec<u32> = (0..grid_words(8, 1).unwrap() as u32).map(|i| pcg(i) | pcg(i + 99)).collect();
        let rays = rays();
        let mut p = march_params(8);
        p.n_rays = rays.len() as u32;
        p.jitter = 1;
        p.cone_angle = 0.01;
        p.max_step = 0.05;
        p.seed = 3;
        let counts = march_count(&rays, &bits, &p).unwrap();
        let offsets: Vec<u32> = counts.iter().scan(0, |s, &c| Some(std::mem::replace(s, *s + c))).collect();
        let total: u32 = counts.iter().sum();
        assert!(total > 100);
        let w = march_write(&rays, &bits, &offsets, &p).unwrap();
        for (r, ray) in rays.iter().enumerate() {
            assert_eq!(w.ranges[r], RayRange { first: offsets[r], count: counts[r] });
            let expect = march_ray(ray, r as u32, &bits, &p, p.max_samples);
            let got: Vec<_> = w.slots().filter(|(s, _)| (offsets[r]..offsets[r] + counts[r]).contains(&(*s as u32))).map(|(_, s)| *s).collect();
            assert_eq!(got, expect);
        }
        // A capacity in the middle of ray 5: it keeps its first samples,
        // later rays none, and their ranges start at the capacity.
        p.capacity = offsets[5] + counts[5] / 2;
        let w = march_write(&rays, &bits, &offsets, &p).unwrap();
        assert_eq!(w.ranges[5], RayRange { first: offsets[5], count: counts[5] / 2 });
        for r in 6..rays.len() {
            assert_eq!(w.ranges[r], RayRange { first: p.capacity, count: 0 });
        }
        assert_eq!(w.samples.len() as u32, p.capacity);
        // Overlapping offsets race in the kernel.
        let zeros = vec![0; rays.len()];
        assert!(march_write(&rays, &bits, &zeros, &MarchParams { n_rays: 20, ..march_params(8) }).unwrap_err().contains("race"));
    }

    /// `bits` (the cells of `cascades` res^3 grids) followed by their
    /// `mips` levels, built as the grid's update builds them.
    fn with_mips(mut bits: Vec<u32>, res: u32, cascades: u32, mips: u32) -> Vec<u32> {
        bits.resize(bitfield_words(res, cascades, mips).unwrap(), 0);
        crate::occupancy::bitfield_mips(&mut bits, res, cascades, mips).unwrap();
        bits
    }

    #[test]
    fn mip_levels_follow_the_cells_on_whole_words() {
        assert_eq!(mips_for(128), 6);
        assert_eq!(mips_for(8), 2, "blocks of 2 and 4 cells; a side of 1 is no block");
        assert_eq!(mips_for(12), 2);
        assert_eq!(mips_for(5), 0);
        assert_eq!(mips_for(0), 0);
        // 8^3 x 2 cascades: 32 words of cells, 4^3 x 2 bits = 4 words, 2^3 x 2 bits = 1 word.
        assert_eq!(mip_first_word(8, 2, 1), Some(32));
        assert_eq!(mip_first_word(8, 2, 2), Some(36));
        assert_eq!(bitfield_words(8, 2, 2), Some(37));
        assert_eq!(bitfield_words(8, 2, 0), grid_words(8, 2));
        // One occupied cell sets exactly its block at every level.
        let mut bits = vec![0u32; grid_words(8, 2).unwrap()];
        let cell = 512 + 5 + 8 * (2 + 8 * 7); // cascade 1, (5, 2, 7)
        bits[cell / 32] |= 1 << (cell % 32);
        let bits = with_mips(bits, 8, 2, 2);
        let level1: Vec<u32> = bits[32..36].to_vec();
        let b1 = 64 + 2 + 4 * (1 + 4 * 3); // cascade 1, (2, 1, 3) at side 4
        let mut want = vec![0u32; 4];
        want[b1 / 32] |= 1 << (b1 % 32);
        assert_eq!(level1, want);
        let b2 = 8 + 1 + 2 * 2; // cascade 1, (x, y, z) = (1, 0, 1) at side 2: 8 + x + 2 (y + 2 z)
        assert_eq!(bits[36], 1 << b2);
    }

    /// A sparse `res`^3 grid: a small ball and 0.5% noise.
    fn sparse_ball(res: u32) -> Vec<u32> {
        let mut bits = vec![0u32; grid_words(res, 1).unwrap()];
        for c in 0..res.pow(3) {
            let q = [c % res, (c / res) % res, c / (res * res)].map(|v| (v as f64 + 0.5) / res as f64 - 0.5);
            let ball = q.iter().map(|v| (v - 0.1) * (v - 0.1)).sum::<f64>() < 0.15 * 0.15;
            if ball || pcg(c ^ 0x1234).is_multiple_of(200) {
                bits[(c / 32) as usize] |= 1 << (c % 32);
            }
        }
        bits
    }

    /// `n` rays from a sphere around the unit box towards points inside it.
    fn rays_into_the_box(n: u32) -> Vec<Ray> {
        (0..n)
            .map(|i| {
                let u = [0, 1, 2, 3, 4, 5].map(|j| unit_float(pcg(i * 6 + j)));
                let o = [0.5 + 2.0 * (u[0] - 0.5), 0.5 + 2.0 * (u[1] - 0.5), 2.0 * u[2] - 0.5];
                let d = [0, 1, 2].map(|a| u[3 + a] - o[a]);
                let l = d.iter().map(|v| v * v).sum::<f32>().sqrt();
                let d = d.map(|v| v / l);
                Ray { origin: [o[0], o[1], o[2], 0.0], direction: [d[0], d[1], d[2], 100.0], view: [d[0], d[1], d[2], 0.0] }
            })
            .collect()
    }

    #[test]
    fn the_resumed_count_is_the_count_of_a_whole_march() {
        // The occlusion pass: a first march of at most `cap` samples a
        // ray, some rays' far ends pulled in to one of their samples (or
        // before the first), then the second march's count.
        let res = 32;
        let bits = with_mips(sparse_ball(res), res, 1, mips_for(res));
        let mut rays = rays_into_the_box(300);
        let n_rays = rays.len() as u32;
        let second = MarchParams { n_rays, jitter: 1, seed: 5, mips: mips_for(res), ..march_params(res) };
        let mut checked = [0usize; 3];
        for cap in [1, 3, 6, 40] {
            let first = MarchParams { max_samples: cap, ..second };
            let counts = march_count(&rays, &bits, &first).unwrap();
            let offsets: Vec<u32> = counts.iter().scan(0, |acc, &c| Some(std::mem::replace(acc, *acc + c))).collect();
            let written = march_write(&rays, &bits, &offsets, &first).unwrap();
            let mut samples = vec![Sample::default(); offsets.last().map_or(0, |&o| o as usize) + 64];
            for (slot, s) in written.slots() {
                samples[slot] = MarchWritten::sample(s);
            }
            let mut truncated = rays.clone();
            for (r, (ray, g)) in truncated.iter_mut().zip(&written.ranges).enumerate() {
                match (pcg(r as u32 ^ cap) % 4, g.count) {
                    (0, c) if c > 0 => {
                        let s = samples[(g.first + pcg(r as u32) % c) as usize];
                        ray.direction[3] = s.t + 0.5 * s.delta;
                    }
                    (1, _) => ray.direction[3] = ray.origin[3] - 1.0,
                    _ => {}
                }
            }
            for max_samples in [2, 7, 1024] {
                let p = MarchParams { max_samples, ..second };
                let whole = march_count(&truncated, &bits, &p).unwrap();
                let resumed = march_count_resume(&truncated, &bits, &written.ranges, &samples, &p).unwrap();
                assert_eq!(resumed, whole, "cap {cap}, max_samples {max_samples}");
                for (w, g) in whole.iter().zip(&written.ranges) {
                    checked[w.cmp(&g.count) as usize + 1] += 1;
                }
            }
        }
        // Rays cut within the first march, rays marching on past it, and
        // rays kept whole: every branch was taken.
        assert!(checked.iter().all(|&c| c > 50), "{checked:?}");
        // A previous range outside the samples is refused.
        let short = [RayRange { first: 0, count: 1 }];
        let one = MarchParams { n_rays: 1, ..second };
        assert!(march_count_resume(&rays[..1], &bits, &short, &[], &one).unwrap_err().contains("outside"));
        rays.truncate(1);
        assert!(march_count_resume(&rays, &bits, &[], &[], &one).unwrap_err().contains("previous ranges"));
    }

    #[test]
    fn skipping_empty_blocks_emits_the_cell_by_cell_samples() {
        // A sparse 32^3 grid (a small ball and 0.5% noise): the march by
        // mip blocks must emit the samples of the march cell by cell; only
        // t's rounding may differ (larger jumps add fewer terms).
        let res = 32;
        let mips = mips_for(res);
        let bits = with_mips(sparse_ball(res), res, 1, mips);
        let rays = rays_into_the_box(200);
        let base = MarchParams { n_rays: rays.len() as u32, jitter: 1, seed: 9, ..march_params(res) };
        let mut total = 0;
        for (r, ray) in rays.iter().enumerate() {
            let cells = march_ray(ray, r as u32, &bits, &base, base.max_samples);
            let blocks = march_ray(ray, r as u32, &bits, &MarchParams { mips, ..base }, base.max_samples);
            assert_eq!(cells.len(), blocks.len(), "ray {r}");
            for (a, b) in cells.iter().zip(&blocks) {
                assert!((a.t - b.t).abs() <= 1e-5 * a.t.abs().max(1.0), "ray {r}: t {} vs {}", a.t, b.t);
                assert_eq!(a.delta, b.delta);
            }
            total += cells.len();
        }
        assert!(total > 200, "{total} samples");
        // A bitfield without the levels is refused, not read past.
        let short = &bits[..grid_words(res, 1).unwrap()];
        assert!(march_count(&rays, short, &MarchParams { mips, ..base }).unwrap_err().contains("mips"));
        assert!(march_count(&rays, &bits, &MarchParams { mips: mips + 1, ..base }).unwrap_err().contains("mip levels"));
    }

    /// A unit box with `cascades` nested 8^3 grids (cascade 0 is the
    /// central 1/2^(K-1) of the box).
    fn cascaded(cascades: u32) -> MarchParams {
        MarchParams { cascades, ..march_params(8) }
    }

    #[test]
    fn a_point_is_looked_up_in_the_smallest_cascade_that_holds_it_at_its_step() {
        let p = cascaded(3);
        let small = p.min_step;
        // Cascade 0 is [0.375, 0.625]^3, cascade 1 [0.25, 0.75]^3.
        assert_eq!(cascade_at([0.5, 0.5, 0.5], small, &p), 0);
        assert_eq!(cascade_at([0.5, 0.62, 0.5], small, &p), 0);
        assert_eq!(cascade_at([0.5, 0.63, 0.5], small, &p), 1);
        assert_eq!(cascade_at([0.26, 0.5, 0.5], small, &p), 1);
        assert_eq!(cascade_at([0.1, 0.5, 0.5], small, &p), 2);
        assert_eq!(cascade_at([2.0, 0.5, 0.5], small, &p), 2, "outside the box: the last");
        // Cascade 0's cells are 1/32 wide, cascade 1's 1/16: a larger step
        // asks the coarser cascade.
        assert_eq!(cascade_at([0.5; 3], 1.0 / 32.0, &p), 0);
        assert_eq!(cascade_at([0.5; 3], 1.5 / 32.0, &p), 1);
        assert_eq!(cascade_at([0.5; 3], 1.0, &p), 2);
        // One cascade is the box, bit for bit.
        assert_eq!(cascade_box(0, &march_params(8)), ([0.0; 3], [1.0; 3]));
        assert_eq!(cascade_box(2, &p), ([0.0; 3], [1.0; 3]));
        assert_eq!(cascade_box(0, &p), ([0.375; 3], [0.625; 3]));
        assert_eq!(grid_words(8, 3), Some(48));
        assert_eq!(grid_words(2048, 1), None);
        assert_eq!(grid_words(1024, 3), Some(3 << 25), "3 x 2^30 cells fit the u32 index");
        assert_eq!(grid_words(1024, 4), None, "2^32 cells do not");
    }

    #[test]
    fn with_only_the_inner_cascade_occupied_samples_lie_inside_it() {
        // 3 cascades; cascade 0 all set, the outer ones set only where
        // pooling puts cascade 0 (their central halves).
        let p = cascaded(3);
        let per = 512usize;
        let mut bits = vec![0u32; grid_words(8, 3).unwrap()];
        for w in bits.iter_mut().take(per / 32) {
            *w = u32::MAX;
        }
        for level in 1..3 {
            let g = crate::occupancy::GridParams { n: 16, res: 8, cascades: 3, level, ..Default::default() };
            crate::occupancy::bitfield_pool(&mut bits, &g).unwrap();
        }
        let mut total = 0;
        // Rays from all around aimed near the centre.
        let central = (0..20).map(|i| {
            let a = 0.3 * f32::from(i as u8);
            let o = [0.5 + 1.2 * a.cos() * 0.6, 0.5 + 1.2 * a.sin() * 0.6, 0.5 + 1.2 * 0.8 * if i % 2 == 0 { 1.0 } else { -1.0 }];
            let target = [0.5 + 0.01 * i as f32, 0.47, 0.52];
            let d = [0, 1, 2].map(|k| target[k] - o[k]);
            let l = d.iter().map(|v| v * v).sum::<f32>().sqrt();
            let d = d.map(|v| v / l);
            Ray { origin: [o[0], o[1], o[2], 0.0], direction: [d[0], d[1], d[2], 100.0], view: [d[0], d[1], d[2], 0.0] }
        });
        for ray in central {
            let samples = march_ray(&ray, 0, &bits, &p, 1024);
            total += samples.len();
            for s in &samples {
                let x = [0, 1, 2].map(|a| ray.origin[a] + s.t * ray.direction[a]);
                assert!(x.iter().all(|&v| (0.375..=0.625).contains(&v)), "{x:?} outside cascade 0");
            }
            // The same ray through one fine grid over the whole box, with
            // only the cells of the central quarter set, takes the same
            // samples: the cascades cull exactly the same space.
            let q = MarchParams { grid_res: 32, ..march_params(32) };
            let mut fine = vec![0u32; grid_words(32, 1).unwrap()];
            for c in 0..32u32.pow(3) {
                let xyz = [c % 32, (c / 32) % 32, c / 1024];
                if xyz.iter().all(|v| (12..20).contains(v)) {
                    fine[(c / 32) as usize] |= 1 << (c % 32);
                }
            }
            assert_eq!(samples.len(), march_ray(&ray, 0, &fine, &q, 1024).len());
        }
        assert!(total > 50, "{total} samples");
    }

    #[test]
    fn an_empty_outer_cascade_is_skipped_in_one_jump() {
        // Everything empty: the march climbs to the last cascade, whose
        // cells are 1/8 of the box, so a ray crosses the box in about 8
        // skips whatever the inner cascades' resolution.
        let p = cascaded(4);
        let empty = vec![0u32; grid_words(8, 4).unwrap()];
        for ray in rays() {
            assert!(march_ray(&ray, 0, &empty, &p, 1024).is_empty());
        }
        let mut steps = 0;
        let ray = &rays()[0];
        let (start, t1, _) = march_start(ray, &p, 0);
        let mut t = start;
        while t < t1 {
            let x = [0, 1, 2].map(|a| ray.origin[a] + t * ray.direction[a]);
            let dt = step_size(t, &p);
            let k = empty_cascade(x, cascade_at(x, dt, &p), &empty, &p);
            assert_eq!(k, 3);
            t += dt.max((cell_exit(x, [ray.direction[0], ray.direction[1], ray.direction[2]], k, 0, &p) / dt).ceil() * dt);
            steps += 1;
        }
        assert!(steps <= 24, "{steps} skips");
    }

    #[test]
    fn a_cone_step_grows_with_t_between_its_bounds() {
        let p = MarchParams { cone_angle: 0.01, min_step: 0.002, max_step: 0.05, ..Default::default() };
        assert_eq!(step_size(0.1, &p), 0.002);
        assert_eq!(step_size(1.0, &p), 0.01);
        assert_eq!(step_size(100.0, &p), 0.05);
    }

    #[test]
    fn a_march_that_cannot_advance_is_an_error() {
        // A zero step: the empty cell is never left.
        let mut p = march_params(4);
        p.min_step = 0.0;
        p.max_step = 0.0;
        let bits = vec![0; grid_words(4, 1).unwrap()];
        assert!(march_count(&rays()[..1], &bits, &p).unwrap_err().contains("never finish"));
    }

    #[test]
    fn pack_and_unpack_move_values_exactly() {
        let samples = [Sample { delta: 0.5, t: 2.0, ..Default::default() }; 2];
        let packed = pack_samples(&[1.0, 2.0], &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], &samples).unwrap();
        assert_eq!(packed[1], Sample { sigma: 2.0, r: 0.4, g: 0.5, b: 0.6, delta: 0.5, t: 2.0 });
        assert!(pack_samples(&[1.0], &[0.0; 6], &samples).is_err());
        let (s, c) = unpack_grads(&[[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]);
        assert_eq!((s, c), (vec![1.0, 5.0], vec![2.0, 3.0, 4.0, 6.0, 7.0, 8.0]));
    }

    fn truncation_input(sigma: &[f32]) -> (Vec<RayRange>, Vec<Sample>, Vec<Ray>) {
        let samples = (0..sigma.len()).map(|k| Sample { delta: 0.25, t: 1.0 + 0.25 * k as f32, ..Default::default() }).collect();
        let ray = Ray { origin: [0.1, 0.2, 0.3, 0.5], direction: [0.0, 0.6, 0.8, 8.0], view: [0.0, 0.6, 0.8, 0.0] };
        (vec![RayRange { first: 0, count: sigma.len() as u32 }], samples, vec![ray])
    }

    #[test]
    fn an_opaque_sample_truncates_right_after_itself() {
        let sigma = [0.1, 0.2, 1e3, 0.5, 0.5];
        let (ranges, samples, mut rays) = truncation_input(&sigma);
        let before = rays[0];
        truncate_rays(&ranges, &samples, &sigma, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 1e-4 }).unwrap();
        // Sample 2 at t = 1.5, delta 0.25: far = 1.5 + 0.125.
        assert_eq!(rays[0].direction[3], 1.625);
        assert_eq!(Ray { direction: [0.0, 0.6, 0.8, 8.0], ..rays[0] }, before);
        // A re-march emits samples at t < 1.625: exactly 0, 1, 2.
        assert_eq!(samples.iter().filter(|s| s.t < rays[0].direction[3]).count(), 3);
    }

    #[test]
    fn a_transparent_ray_and_a_zero_threshold_are_untouched() {
        let sigma = [0.0, 0.01, 0.0, 0.02];
        let (ranges, samples, mut rays) = truncation_input(&sigma);
        let before = rays.clone();
        truncate_rays(&ranges, &samples, &sigma, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 1e-4 }).unwrap();
        assert_eq!(rays, before);
        // Threshold 0: T >= 0 always, even after an infinite density.
        let opaque = [f32::INFINITY, 1e30, 5.0];
        let (ranges, samples, mut rays) = truncation_input(&opaque);
        let before = rays.clone();
        truncate_rays(&ranges, &samples, &opaque, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 0.0 }).unwrap();
        assert_eq!(rays, before);
        // With a threshold the infinite density stops at sample 0.
        truncate_rays(&ranges, &samples, &opaque, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 1e-4 }).unwrap();
        assert_eq!(rays[0].direction[3], 1.125);
    }

    #[test]
    fn far_never_grows_and_rays_past_n_rays_are_left() {
        let sigma = [1e3; 3];
        let (mut ranges, samples, mut rays) = truncation_input(&sigma);
        rays[0].direction[3] = 1.1;
        ranges.push(ranges[0]);
        rays.push(rays[0]);
        truncate_rays(&ranges, &samples, &sigma, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 0.5 }).unwrap();
        // t_0 + delta / 2 = 1.125 > 1.1: far stays.
        assert_eq!(rays[0].direction[3], 1.1);
        rays[1].direction[3] = 8.0;
        truncate_rays(&ranges, &samples, &sigma, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 0.5 }).unwrap();
        assert_eq!(rays[1].direction[3], 8.0);
    }

    #[test]
    fn truncation_follows_the_f32_product_and_checks_ranges_first() {
        // Ten samples of optical depth 0.5: T_k = exp(-0.5 (k + 1)) crosses
        // 0.05 (ln 20 = 3.0) at k = 5 (T = exp(-3)); computed in f32 order.
        let sigma = [2.0; 10];
        let (ranges, samples, mut rays) = truncation_input(&sigma);
        let mut t = 1.0f32;
        let k = (0..10).find(|_| {
            t *= (-0.5f32).exp();
            t < 0.05
        });
        assert_eq!(k, Some(5));
        truncate_rays(&ranges, &samples, &sigma, &mut rays, &TruncateParams { n_rays: 1, min_transmittance: 0.05 }).unwrap();
        assert_eq!(rays[0].direction[3], samples[5].t + 0.125);
        // Ray 1's range ends past the densities: refused, ray 0 not written.
        let (_, _, mut fresh) = truncation_input(&sigma);
        fresh.push(fresh[0]);
        let bad = [ranges[0], RayRange { first: 8, count: 3 }];
        let before = fresh.clone();
        let err = truncate_rays(&bad, &samples, &sigma, &mut fresh, &TruncateParams { n_rays: 2, min_transmittance: 0.05 }).unwrap_err();
        assert!(err.contains("ray 1"), "{err}");
        assert_eq!(fresh, before);
        assert!(truncate_rays(&bad, &samples, &sigma, &mut fresh, &TruncateParams { n_rays: 3, min_transmittance: 0.05 }).is_err());
    }

    #[test]
    fn reuse_sources_name_the_first_march_rows_of_each_prefix() {
        // Ray 0 truncated (3 of 5), ray 1 past the first march's cap (4 of
        // 2), ray 2 empty in the first march, ray 3 empty in the second.
        let previous = [RayRange { first: 0, count: 5 }, RayRange { first: 5, count: 2 }, RayRange { first: 7, count: 0 }, RayRange { first: 7, count: 3 }];
        let ranges = [RayRange { first: 0, count: 3 }, RayRange { first: 3, count: 4 }, RayRange { first: 7, count: 2 }, RayRange { first: 9, count: 0 }];
        let mut sources = [7u32; 10];
        reuse_sources(&ranges, &previous, &mut sources, 4).unwrap();
        let m = u32::MAX;
        assert_eq!(sources, [0, 1, 2, 5, 6, m, m, m, m, 7]);
        // A range past the sources: refused, nothing written.
        let mut short = [7u32; 8];
        let err = reuse_sources(&ranges, &previous, &mut short, 4).unwrap_err();
        assert!(err.contains("ray 2"), "{err}");
        assert_eq!(short, [7; 8]);
        assert!(reuse_sources(&ranges[..2], &previous, &mut sources, 3).is_err());
    }
}
