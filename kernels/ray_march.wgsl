// Rays and ray marching: the front half of a NeRF step (instant-ngp,
// Mueller et al. 2022, section 5.3 and appendix E.1), and the glue between
// the network's outputs and the compositor. The oracle is
// crates/reference/src/ray_march.rs; the host side crates/nerf/src/march/.
//
// generate_rays: one ray per work item from a packed pixel index.
//   Training (mode 0): image, pixel and a sub-pixel offset drawn from a
//   per-ray hash of (seed, first_pixel + ray) -- random pixels over all
//   training images each step (first_pixel lets a batch come in chunks). Image (mode 1): pixel first_pixel + ray of image `image`,
//   through its center. Masked training (mode 2): as mode 0, but the
//   pixel is kept[h1 % n_kept], a packed id image * (width height) + pixel
//   from the list of kept (unmasked) pixels the host uploads once: uniform
//   over the kept pixels of all images (up to the modulo's bias, n_kept /
//   2^32), so a masked pixel is never drawn and the draw stays one hash.
//   h0 h1 h2 h3 = pcg chain from pcg(seed ^ pcg(index)); mode 0: image =
//   h0 % n_images, pixel = h1 % (width height); offset (h2, h3) in both,
//   or the center with pixel_centers = 1 (the PSNR curve's random test
//   pixels: a jittered ray compared with its pixel's colour carries the
//   pixel's own variation as an error no field can remove).
//   Pinhole (OpenGL camera: looks down -z, +y up; pixel y grows downwards):
//     x = (px - cx) / fx, y = (py - cy) / fy        (OpenCV normalised, y down)
//     lens 0: undistort (x, y) by k1 k2 p1 p2 (fixed-point iteration, as
//     OpenCV's undistortPoints and instant-ngp's
//     iterative_camera_undistortion); d_cam = (x, -y, -1).
//     lens 1 (fisheye): (x, y) is the distorted point at radius theta_d;
//     the ray's angle theta off the axis solves theta_d = theta g(theta^2)
//     (fisheye_direction below); d_cam = (sin(theta) (x, -y) / theta_d,
//     -cos(theta)), which reaches 90 degrees off the axis and beyond.
//     d = normalize(R d_cam), o = c2w translation.
//   NDC (NeRF, Mildenhall et al. 2020, appendix C, near plane n = 1): the
//   ray is moved to z = -n and mapped to
//     o' = (-fx/(W/2) o.x/o.z, -fy/(H/2) o.y/o.z, 1 + 2n/o.z)
//     d' = (-fx/(W/2) (d.x/d.z - o.x/o.z), -fy/(H/2) (d.y/d.z - o.y/o.z), -2n/o.z)
//   and t' in [0, 1) covers z' from -1 to 1. The view direction stays the
//   world one.
//   Target: the pixel's straight RGBA8 composited on the ray's background,
//   rgb a + bg (1 - a); the background is fixed, or (bg_mode 1) a uniform
//   random color per ray (instant-ngp's random background for alpha images).
//
// march_count / march_write: the same march twice (count, then write at the
// prefix-scanned offsets), so only samples that survive reach the network.
//   [t0, t1] = ray / box intersection, clipped to [near, far];
//   dt(t) = clamp(t cone_angle, min_step, max_step) (cone_angle 0: uniform);
//   t = t0 + u dt(t0), u the per-ray jitter (0 when not training);
//   while t < t1 and fewer than max_samples: x = o + t d is looked up in
//   cascade k (the occupancy grids of kernels/occupancy.wgsl, k = 0 the
//   innermost): the smallest cascade that holds x and whose cells are at
//   least dt wide (instant-ngp's mip_from_pos and mip_from_dt: a step that
//   spans several cells asks the coarser cell, which max-pools them). If
//   that cell is occupied, emit a sample (t, delta = dt) and step by dt;
//   else climb to the coarsest cascade whose cell around x is still empty,
//   then to the coarsest of its first `mips` mip levels (common/bitfield:
//   blocks of 2^m cells per axis, max-pooled) whose block around x is
//   empty, and jump to where the ray leaves that cell or block (DDA),
//   rounded up to whole steps. With uniform steps every step skipped lies
//   in the empty block, so the samples are the ones a cell-by-cell march
//   emits; through empty space the march takes a step per block instead of
//   per cell. (A cone step that grows inside the block could, cell by cell,
//   have asked a coarser cascade whose cell is occupied elsewhere; the
//   block's finer cells say empty, and the skip follows them, as the
//   cascade skip does within a cell.) grid_res 0 disables the grid (every
//   step is a sample).
//
// pack_samples / unpack_grads: network (sigma, rgb) -> Sample, and the
// compositor's per-sample gradient (dsigma, dr, dg, db) -> network layout.

override WORKGROUP_SIZE: u32 = 64u;

struct Camera {
    // Rows 0..3 of the camera-to-world matrix.
    c2w0: vec4<f32>,
    c2w1: vec4<f32>,
    c2w2: vec4<f32>,
    // fx, fy, cx, cy (pixels).
    intrinsics: vec4<f32>,
    // k1, k2, p1, p2 (lens 0), or k1, k2, k3, k4 (lens 1).
    distortion: vec4<f32>,
    // x: the lens model, 0 a pinhole with OpenCV's radial-tangential
    // distortion, 1 OpenCV's fisheye (Kannala-Brandt); y, z, w: 0.
    lens: vec4<u32>,
}

// vec4s, so the layout is the same in WGSL and OpenCL C.
struct Ray {
    // xyz: origin, w: near.
    origin: vec4<f32>,
    // xyz: direction (unit, except in NDC), w: far.
    direction: vec4<f32>,
    // xyz: unit world direction (the color network's input), w: 0.
    view: vec4<f32>,
}

// #import common/sample

struct RayGenParams {
    n_rays: u32,
    // 0: random pixels (training, or an evaluation's with pixel_centers);
    // 1: pixels of one image in order; 2: random kept pixels (gen_kept).
    mode: u32,
    image: u32,
    first_pixel: u32,
    n_images: u32,
    width: u32,
    height: u32,
    seed: u32,
    // 0: the fixed background below; 1: random per ray.
    bg_mode: u32,
    bg_r: f32,
    bg_g: f32,
    bg_b: f32,
    ndc: u32,
    near: f32,
    far: f32,
    // Mode 2: entries of gen_kept (> 0).
    n_kept: u32,
    // Modes 0 and 2: 1 shoots each ray through its pixel's center (an
    // evaluation's random pixels, whose target is the colour of exactly the
    // point the ray sees), 0 through a random point in it (training).
    pixel_centers: u32,
}

struct MarchParams {
    n_rays: u32,
    max_samples: u32,
    // Samples the output buffers hold (march_write drops samples past it).
    capacity: u32,
    // Occupancy cells per axis; 0: no grid.
    grid_res: u32,
    aabb_min_x: f32,
    aabb_min_y: f32,
    aabb_min_z: f32,
    min_step: f32,
    aabb_max_x: f32,
    aabb_max_y: f32,
    aabb_max_z: f32,
    max_step: f32,
    cone_angle: f32,
    // 1: jitter the first sample by a per-ray random fraction of a step.
    jitter: u32,
    seed: u32,
    // Occupancy cascades K (0 counts as 1); the bitfield holds K grid_res^3 bits.
    cascades: u32,
    // Mip levels after the cells (common/bitfield) the march may skip by;
    // 0: cell by cell.
    mips: u32,
}

struct CountParams {
    n: u32,
}

// #import common/random
// #import common/bitfield

fn channel(rgba: u32, shift: u32) -> f32 {
    return f32((rgba >> shift) & 255u) * (1.0 / 255.0);
}

// Inverts x_d = x (1 + k1 r^2 + k2 r^4) + (2 p1 x y + p2 (r^2 + 2 x^2)),
// y_d = y (1 + k1 r^2 + k2 r^4) + (p1 (r^2 + 2 y^2) + 2 p2 x y) by
// fixed-point iteration from x = x_d.
fn undistort(d: vec2<f32>, k: vec4<f32>) -> vec2<f32> {
    var u = d;
    for (var i = 0u; i < 10u; i++) {
        let r2 = u.x * u.x + u.y * u.y;
        let radial = 1.0 + r2 * (k.x + r2 * k.y);
        let tx = 2.0 * k.z * u.x * u.y + k.w * (r2 + 2.0 * u.x * u.x);
        let ty = k.z * (r2 + 2.0 * u.y * u.y) + 2.0 * k.w * u.x * u.y;
        u = vec2<f32>((d.x - tx) / radial, (d.y - ty) / radial);
    }
    return u;
}

// sin(theta) / theta and cos(theta) as polynomials in t = theta^2: the
// Taylor series to t^9 (its next terms are below 4e-9 for theta <= pi,
// the widest the loaders accept), evaluated by Horner's rule. Their error
// is then the arithmetic's, a few u; WGSL lets sin and cos be off by an
// absolute 2^-11, a tenth of a pixel of a 1000-pixel fisheye.
fn sinc_of_square(t: f32) -> f32 {
    var p = 1.0 / 121645100408832000.0;   // 1/19!
    p = 1.0 / 355687428096000.0 - t * p;  // 1/17!
    p = 1.0 / 1307674368000.0 - t * p;    // 1/15!
    p = 1.0 / 6227020800.0 - t * p;       // 1/13!
    p = 1.0 / 39916800.0 - t * p;         // 1/11!
    p = 1.0 / 362880.0 - t * p;           // 1/9!
    p = 1.0 / 5040.0 - t * p;             // 1/7!
    p = 1.0 / 120.0 - t * p;              // 1/5!
    p = 1.0 / 6.0 - t * p;                // 1/3!
    return 1.0 - t * p;
}

fn cos_of_square(t: f32) -> f32 {
    var p = 1.0 / 6402373705728000.0;     // 1/18!
    p = 1.0 / 20922789888000.0 - t * p;   // 1/16!
    p = 1.0 / 87178291200.0 - t * p;      // 1/14!
    p = 1.0 / 479001600.0 - t * p;        // 1/12!
    p = 1.0 / 3628800.0 - t * p;          // 1/10!
    p = 1.0 / 40320.0 - t * p;            // 1/8!
    p = 1.0 / 720.0 - t * p;              // 1/6!
    p = 1.0 / 24.0 - t * p;               // 1/4!
    p = 1.0 / 2.0 - t * p;                // 1/2!
    return 1.0 - t * p;
}

// OpenCV's fisheye model (Kannala & Brandt 2006; COLMAP's OPENCV_FISHEYE):
// a ray theta off the optical axis is seen at radius
//   theta_d = theta g(theta^2),  g(t) = 1 + t (k1 + t (k2 + t (k3 + t k4))),
// along its own direction. For the distorted point d (|d| = theta_d) the
// ratio s = theta / theta_d is the fixed point of s = 1 / g(theta_d^2 s^2),
// iterated from s = 1 (the iteration of OpenCV's fisheye::undistortPoints,
// on theta / theta_d so that the centre, theta_d = 0, needs no case). The
// ray is then (d s sinc(theta), cos(theta)) = (sin(theta) d / theta_d,
// cos(theta)) in OpenCV axes (x right, y down, z forward), unit length.
fn fisheye_direction(d: vec2<f32>, k: vec4<f32>) -> vec3<f32> {
    let rd2 = d.x * d.x + d.y * d.y;
    var s = 1.0;
    for (var i = 0u; i < 10u; i++) {
        let t = rd2 * s * s;
        s = 1.0 / (1.0 + t * (k.x + t * (k.y + t * (k.z + t * k.w))));
    }
    let t = rd2 * s * s;
    let radial = s * sinc_of_square(t);
    return vec3<f32>(d.x * radial, d.y * radial, cos_of_square(t));
}

@group(0) @binding(0) var<storage, read> gen_cameras: array<Camera>;
@group(0) @binding(1) var<storage, read> gen_pixels: array<u32>;       // RGBA8 (r low byte), image-major, row-major
@group(0) @binding(2) var<storage, read_write> gen_rays: array<Ray>;
@group(0) @binding(3) var<storage, read_write> gen_targets: array<f32>;    // rgb per ray
@group(0) @binding(4) var<storage, read_write> gen_background: array<f32>; // rgb per ray
@group(0) @binding(5) var<storage, read> gen_kept: array<u32>;         // mode 2: image * width * height + pixel per kept pixel
@group(0) @binding(6) var<uniform> gen_params: RayGenParams;

// A random pixel's sub-pixel point: uniform in it (training: the field
// learns the pixel's footprint), or its center (pixel_centers = 1).
fn random_offset(h2: u32, h3: u32, pixel_centers: u32) -> vec2<f32> {
    if (pixel_centers == 1u) {
        return vec2<f32>(0.5, 0.5);
    }
    return vec2<f32>(unit_float(h2), unit_float(h3));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn generate_rays(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = gen_params;
    for (var ray = gid.x; ray < p.n_rays; ray += stride) {
        // The ray's index in its batch: rays first_pixel + ray of a batch
        // split in chunks are the rays of the whole batch.
        let index = p.first_pixel + ray;
        var image = p.image;
        var pixel = index;
        var offset = vec2<f32>(0.5, 0.5);
        let h0 = pcg(p.seed ^ pcg(index));
        if (p.mode == 0u) {
            let h1 = pcg(h0);
            let h2 = pcg(h1);
            let h3 = pcg(h2);
            image = h0 % p.n_images;
            pixel = h1 % (p.width * p.height);
            offset = random_offset(h2, h3, p.pixel_centers);
        } else if (p.mode == 2u) {
            let h1 = pcg(h0);
            let h2 = pcg(h1);
            let h3 = pcg(h2);
            let id = gen_kept[h1 % p.n_kept];
            image = id / (p.width * p.height);
            pixel = id % (p.width * p.height);
            offset = random_offset(h2, h3, p.pixel_centers);
        }
        let px = f32(pixel % p.width) + offset.x;
        let py = f32(pixel / p.width) + offset.y;
        let cam = gen_cameras[image];
        let k = cam.intrinsics;
        let seen = vec2<f32>((px - k.z) / k.x, (py - k.w) / k.y);
        // OpenCV's normalised coordinates have y down and look down +z;
        // the OpenGL camera looks down -z with +y up.
        var d_cam: vec3<f32>;
        if (cam.lens.x == 1u) {
            let f = fisheye_direction(seen, cam.distortion);
            d_cam = vec3<f32>(f.x, -f.y, -f.z);
        } else {
            let xy = undistort(seen, cam.distortion);
            d_cam = vec3<f32>(xy.x, -xy.y, -1.0);
        }
        let world = vec3<f32>(dot(cam.c2w0.xyz, d_cam), dot(cam.c2w1.xyz, d_cam), dot(cam.c2w2.xyz, d_cam));
        let view = normalize(world);
        var origin = vec3<f32>(cam.c2w0.w, cam.c2w1.w, cam.c2w2.w);
        var direction = view;
        var near = p.near;
        var far = p.far;
        if (p.ndc == 1u) {
            // Move the origin to the near plane z = -1, then project.
            let t = -(1.0 + origin.z) / direction.z;
            let o = origin + t * direction;
            let ax = -k.x / (0.5 * f32(p.width));
            let ay = -k.y / (0.5 * f32(p.height));
            origin = vec3<f32>(ax * o.x / o.z, ay * o.y / o.z, 1.0 + 2.0 / o.z);
            direction = vec3<f32>(ax * (direction.x / direction.z - o.x / o.z),
                                  ay * (direction.y / direction.z - o.y / o.z),
                                  -2.0 / o.z);
            near = 0.0;
            far = 1.0;
        }
        gen_rays[ray] = Ray(vec4<f32>(origin, near), vec4<f32>(direction, far), vec4<f32>(view, 0.0));

        var bg = vec3<f32>(p.bg_r, p.bg_g, p.bg_b);
        if (p.bg_mode == 1u) {
            let b1 = pcg(h0 ^ 0x9e3779b9u);
            let b2 = pcg(b1);
            let b3 = pcg(b2);
            bg = vec3<f32>(unit_float(b1), unit_float(b2), unit_float(b3));
        }
        let rgba = gen_pixels[image * p.width * p.height + pixel];
        let a = channel(rgba, 24u);
        let rgb = vec3<f32>(channel(rgba, 0u), channel(rgba, 8u), channel(rgba, 16u));
        let target_rgb = rgb * a + bg * (1.0 - a);
        for (var c = 0u; c < 3u; c++) {
            gen_targets[3u * ray + c] = target_rgb[c];
            gen_background[3u * ray + c] = bg[c];
        }
    }
}

// One ray's march (shared by the count and write passes).
struct March {
    t: f32,
    t1: f32,
    ok: bool,
}

fn box_min(p: MarchParams) -> vec3<f32> {
    return vec3<f32>(p.aabb_min_x, p.aabb_min_y, p.aabb_min_z);
}

fn box_max(p: MarchParams) -> vec3<f32> {
    return vec3<f32>(p.aabb_max_x, p.aabb_max_y, p.aabb_max_z);
}

// Slab test (Kay & Kajiya 1986), clipped to [near, far], and the jittered
// first sample.
fn march_start(ray: Ray, p: MarchParams, index: u32) -> March {
    let inv = 1.0 / ray.direction.xyz;
    let ta = (box_min(p) - ray.origin.xyz) * inv;
    let tb = (box_max(p) - ray.origin.xyz) * inv;
    let lo = min(ta, tb);
    let hi = max(ta, tb);
    let t0 = max(max(max(lo.x, lo.y), lo.z), ray.origin.w);
    let t1 = min(min(min(hi.x, hi.y), hi.z), ray.direction.w);
    var u = 0.0;
    if (p.jitter == 1u) {
        u = unit_float(pcg(p.seed ^ pcg(index ^ 0x85ebca6bu)));
    }
    return March(t0 + u * step_size(t0, p), t1, t0 < t1);
}

fn step_size(t: f32, p: MarchParams) -> f32 {
    return clamp(t * p.cone_angle, p.min_step, p.max_step);
}

fn n_cascades(p: MarchParams) -> u32 {
    return max(p.cascades, 1u);
}

// Cascade k's box: the box shrunk around its centre by s_k = 2^(k - (K-1))
// (exact; the last cascade is the box itself, bit for bit).
fn cascade_scale(k: u32, p: MarchParams) -> f32 {
    return ldexp(1.0, i32(k) - i32(n_cascades(p) - 1u));
}

fn cascade_min(k: u32, p: MarchParams) -> vec3<f32> {
    return box_min(p) + 0.5 * (1.0 - cascade_scale(k, p)) * (box_max(p) - box_min(p));
}

fn cascade_max(k: u32, p: MarchParams) -> vec3<f32> {
    return box_max(p) - 0.5 * (1.0 - cascade_scale(k, p)) * (box_max(p) - box_min(p));
}

// The cascade x is looked up in for a step of dt: the smallest that holds
// x (|u - 1/2| <= s_k / 2 per axis, u = x in the box's unit cube) and whose
// cells are at least dt wide; the last one if none.
fn cascade_at(x: vec3<f32>, dt: f32, p: MarchParams) -> u32 {
    // One cascade (every bounded scene): the loop below would not start.
    // Returning first spares the march's every step the three divisions
    // and the reductions that only choose among cascades.
    if (n_cascades(p) == 1u) {
        return 0u;
    }
    let lo = box_min(p);
    let extent = box_max(p) - lo;
    let u = 2.0 * abs((x - lo) / extent - 0.5);
    let m = max(max(u.x, u.y), u.z);
    let cell = min(min(extent.x, extent.y), extent.z) / f32(p.grid_res);
    var k = 0u;
    var s = cascade_scale(0u, p);
    while (k + 1u < n_cascades(p) && (m > s || dt > s * cell)) {
        k += 1u;
        s *= 2.0;
    }
    return k;
}

// Cell of a point as cascade k's grid coordinates in [0, res)^3 (clamped).
fn grid_coord(x: vec3<f32>, k: u32, p: MarchParams) -> vec3<f32> {
    let res = f32(p.grid_res);
    let lo = cascade_min(k, p);
    let g = (x - lo) / (cascade_max(k, p) - lo) * res;
    return clamp(g, vec3<f32>(0.0), vec3<f32>(res - 0.5));
}

// Shared by march_count and march_write (same bindings 0 and 1).
@group(0) @binding(0) var<storage, read> march_rays: array<Ray>;
@group(0) @binding(1) var<storage, read> march_bits: array<u32>;   // occupancy bitfield, cell = k R^3 + x + R (y + R z)

fn occupied(x: vec3<f32>, k: u32, p: MarchParams) -> bool {
    if (p.grid_res == 0u) {
        return true;
    }
    let c = vec3<u32>(floor(grid_coord(x, k, p)));
    let cell = k * p.grid_res * p.grid_res * p.grid_res + c.x + p.grid_res * (c.y + p.grid_res * c.z);
    return ((march_bits[cell >> 5u] >> (cell & 31u)) & 1u) == 1u;
}

// Whether the block of mip level m >= 1 of cascade k around x (its 2^m
// cells per axis; level m starts at word `first`) holds an occupied cell.
fn block_occupied(x: vec3<f32>, k: u32, m: u32, first: u32, p: MarchParams) -> bool {
    let c = vec3<u32>(floor(grid_coord(x, k, p))) >> vec3<u32>(m);
    let side = p.grid_res >> m;
    let bit = k * side * side * side + c.x + side * (c.y + side * c.z);
    return ((march_bits[first + (bit >> 5u)] >> (bit & 31u)) & 1u) == 1u;
}

// The coarsest mip level (0: the cell itself, up to p.mips) whose block of
// cascade k around x is empty, for a cell x that is.
fn empty_mip(x: vec3<f32>, k: u32, p: MarchParams) -> u32 {
    var m = 0u;
    var first = mip_first_word(1u, p.grid_res, p.cascades);
    while (m < p.mips && !block_occupied(x, k, m + 1u, first, p)) {
        m += 1u;
        first += mip_words(m, p.grid_res, p.cascades);
    }
    return m;
}

// Distance along the ray to where it leaves the block of 2^m cells per
// axis of cascade k around x (m = 0: x's cell).
fn cell_exit(x: vec3<f32>, d: vec3<f32>, k: u32, m: u32, p: MarchParams) -> f32 {
    let g = grid_coord(x, k, p);
    let scale = f32(p.grid_res) / (cascade_max(k, p) - cascade_min(k, p));
    let dg = d * scale;
    // The block's lower corner and side in cells (exact: small integers
    // times powers of two); m = 0 gives floor(g) and 1.
    let size = f32(1u << m);
    let cell = floor(floor(g) / size) * size;
    // Per axis: the boundary ahead; an axis the ray does not move along
    // (dg = 0) is never the exit.
    let far = 3.0e38;
    var exit = far;
    for (var a = 0u; a < 3u; a++) {
        if (dg[a] > 0.0) {
            exit = min(exit, (cell[a] + size - g[a]) / dg[a]);
        } else if (dg[a] < 0.0) {
            exit = min(exit, (cell[a] - g[a]) / dg[a]);
        }
    }
    return max(exit, 0.0);
}

// The next t: one step in an occupied cell, else past the empty cell in
// whole steps (instant-ngp's advance_to_next_voxel), from the coarsest
// cascade whose cell around x is empty (pooled: all finer cells in it are)
// and the coarsest empty block of that cascade's mip levels.
fn advance(t: f32, x: vec3<f32>, ray: Ray, p: MarchParams, sample: bool, k: u32) -> f32 {
    let dt = step_size(t, p);
    if (sample) {
        return t + dt;
    }
    var level = k;
    while (level + 1u < n_cascades(p) && !occupied(x, level + 1u, p)) {
        level += 1u;
    }
    let exit = cell_exit(x, ray.direction.xyz, level, empty_mip(x, level, p), p);
    return t + max(dt, ceil(exit / dt) * dt);
}

@group(0) @binding(2) var<storage, read_write> mc_counts: array<u32>;
@group(0) @binding(3) var<uniform> mc_params: MarchParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn march_count(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = mc_params;
    for (var r = gid.x; r < p.n_rays; r += stride) {
        let ray = march_rays[r];
        let m = march_start(ray, p, r);
        var n = 0u;
        if (m.ok) {
            n = count_on(ray, p, m.t, m.t1, 0u);
        }
        mc_counts[r] = n;
    }
}

// The march's loop from t on, n samples already counted: the count at the end.
fn count_on(ray: Ray, p: MarchParams, t_from: f32, t1: f32, n_from: u32) -> u32 {
    var t = t_from;
    var n = n_from;
    while (t < t1 && n < p.max_samples) {
        let x = ray.origin.xyz + t * ray.direction.xyz;
        let k = cascade_at(x, step_size(t, p), p);
        let hit = occupied(x, k, p);
        if (hit) {
            n += 1u;
        }
        t = advance(t, x, ray, p, hit, k);
    }
    return n;
}

// The second march's count from the first (the occlusion pass,
// crates/nerf/src/field/mod.rs), without walking again what the first
// march walked. The second march of a truncated ray repeats the first
// march's steps bit for bit (same start, same t sequence; only the far end
// t1 moved in), so march_count's loop, run on the truncated ray, reaches
// the first march's samples in order and counts those with t < t1; if it
// counts all of them it goes on exactly from where the first march's loop
// stopped, t_last + delta_last (the step after its last sample; delta is
// the step at t, so this is the sum `advance` forms), or from the start
// when the first march emitted none. What it counts equals march_count's
// count of the truncated ray (the conformance row checks it against the
// oracle of a full march), and it skips the empty space before the first
// sample and, for a ray truncated within the first march, the whole walk.
@group(0) @binding(4) var<storage, read> mr_previous: array<vec2<u32>>;   // the first march's (first, count) per ray
@group(0) @binding(5) var<storage, read> mr_samples: array<Sample>;       // the first march's samples (delta, t)

@compute @workgroup_size(WORKGROUP_SIZE)
fn march_count_resume(@builtin(global_invocation_id) gid: vec3<u32>,
                      @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = mc_params;
    for (var r = gid.x; r < p.n_rays; r += stride) {
        let ray = march_rays[r];
        let m = march_start(ray, p, r);
        var n = 0u;
        if (m.ok) {
            let before = mr_previous[r];
            var t = m.t;
            // The first march's samples, while the loop would still emit them.
            while (n < before.y && n < p.max_samples) {
                let s = mr_samples[before.x + n];
                if (!(s.t < m.t1)) {
                    break;
                }
                n += 1u;
                t = s.t + s.delta;
            }
            if (n == before.y) {
                // march_count's loop from there on.
                n = count_on(ray, p, t, m.t1, n);
            }
        }
        mc_counts[r] = n;
    }
}

@group(0) @binding(2) var<storage, read> mw_offsets: array<u32>;              // exclusive scan of the counts
@group(0) @binding(3) var<storage, read_write> mw_ranges: array<vec2<u32>>;   // (first, count) per ray
@group(0) @binding(4) var<storage, read_write> mw_positions: array<f32>;      // xyz per sample, in the unit cube of the box
@group(0) @binding(5) var<storage, read_write> mw_directions: array<f32>;     // view xyz per sample
@group(0) @binding(6) var<storage, read_write> mw_samples: array<Sample>;     // delta and t; sigma, rgb zero
@group(0) @binding(7) var<uniform> mw_params: MarchParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn march_write(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    let p = mw_params;
    let lo = box_min(p);
    let extent = box_max(p) - lo;
    for (var r = gid.x; r < p.n_rays; r += stride) {
        let ray = march_rays[r];
        let first = mw_offsets[r];
        // Samples past the capacity are dropped: the ray keeps its first ones.
        var room = 0u;
        if (first < p.capacity) {
            room = min(p.capacity - first, p.max_samples);
        }
        var m = march_start(ray, p, r);
        var n = 0u;
        if (m.ok) {
            var t = m.t;
            while (t < m.t1 && n < room) {
                let x = ray.origin.xyz + t * ray.direction.xyz;
                let dt = step_size(t, p);
                let k = cascade_at(x, dt, p);
                let hit = occupied(x, k, p);
                if (hit) {
                    let s = first + n;
                    let u = (x - lo) / extent;
                    for (var c = 0u; c < 3u; c++) {
                        mw_positions[3u * s + c] = u[c];
                        mw_directions[3u * s + c] = ray.view[c];
                    }
                    mw_samples[s] = Sample(0.0, 0.0, 0.0, 0.0, dt, t);
                    n += 1u;
                }
                t = advance(t, x, ray, p, hit, k);
            }
        }
        mw_ranges[r] = vec2<u32>(min(first, p.capacity), n);
    }
}

@group(0) @binding(0) var<storage, read> ps_sigma: array<f32>;
@group(0) @binding(1) var<storage, read> ps_rgb: array<f32>;
@group(0) @binding(2) var<storage, read_write> ps_samples: array<Sample>;
@group(0) @binding(3) var<uniform> ps_params: CountParams;

// samples[i].(sigma, rgb) = network output i (delta and t kept).
@compute @workgroup_size(WORKGROUP_SIZE)
fn pack_samples(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var i = gid.x; i < ps_params.n; i += stride) {
        ps_samples[i].sigma = ps_sigma[i];
        ps_samples[i].r = ps_rgb[3u * i];
        ps_samples[i].g = ps_rgb[3u * i + 1u];
        ps_samples[i].b = ps_rgb[3u * i + 2u];
    }
}

@group(0) @binding(0) var<storage, read> ug_grads: array<vec4<f32>>;   // (dL/dsigma, dL/drgb) per sample
@group(0) @binding(1) var<storage, read_write> ug_d_sigma: array<f32>;
@group(0) @binding(2) var<storage, read_write> ug_d_rgb: array<f32>;
@group(0) @binding(3) var<uniform> ug_params: CountParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn unpack_grads(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var i = gid.x; i < ug_params.n; i += stride) {
        let g = ug_grads[i];
        ug_d_sigma[i] = g.x;
        ug_d_rgb[3u * i] = g.y;
        ug_d_rgb[3u * i + 1u] = g.z;
        ug_d_rgb[3u * i + 2u] = g.w;
    }
}

struct TruncateParams {
    n_rays: u32,
    min_transmittance: f32,
}

@group(0) @binding(0) var<storage, read> tr_ranges: array<vec2<u32>>;  // (first, count) per ray
@group(0) @binding(1) var<storage, read> tr_samples: array<Sample>;    // delta, t of the march
@group(0) @binding(2) var<storage, read> tr_sigma: array<f32>;         // density per sample
@group(0) @binding(3) var<storage, read_write> tr_rays: array<Ray>;
@group(0) @binding(4) var<uniform> tr_params: TruncateParams;

// Occluded samples never reach the full network: from a density-only pass
// over a ray's samples, T_{k+1} = T_k exp(-sigma_k delta_k) exactly as the
// compositor (volume_render.wgsl) accumulates it, and at the first sample
// after which T < min_transmittance -- where the compositor stops -- the
// ray's far end is pulled in to t_k + delta_k / 2. A second march of the
// same ray then emits the same samples up to and including sample k (the
// next one lies at t_k + delta_k or beyond) and none after it.
@compute @workgroup_size(WORKGROUP_SIZE)
fn truncate_rays(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var r = gid.x; r < tr_params.n_rays; r += stride) {
        let first = tr_ranges[r].x;
        let count = tr_ranges[r].y;
        var transmittance = 1.0;
        for (var k = 0u; k < count; k++) {
            let s = tr_samples[first + k];
            transmittance *= exp(-(tr_sigma[first + k] * s.delta));
            if (transmittance < tr_params.min_transmittance) {
                let far = tr_rays[r].direction.w;
                tr_rays[r].direction.w = min(far, s.t + 0.5 * s.delta);
                break;
            }
        }
    }
}

struct ReuseParams {
    n_rays: u32,
}

@group(0) @binding(0) var<storage, read> rs_ranges: array<vec2<u32>>;    // (first, count) per ray, the second march
@group(0) @binding(1) var<storage, read> rs_previous: array<vec2<u32>>;  // (first, count) per ray, the first march
@group(0) @binding(2) var<storage, read_write> rs_sources: array<u32>;   // per sample of the second march
@group(0) @binding(3) var<uniform> rs_params: ReuseParams;

// Where the occlusion pass's density-only evaluation already has a sample
// of the second march (hash_grid.wgsl's forward_reuse): the k-th sample of
// a ray is the same point in both marches (truncate_rays above), so sample
// first + k of the second march is row previous.first + k of the first
// for k < previous.count, and NO_SOURCE (0xffffffff) past it.
@compute @workgroup_size(WORKGROUP_SIZE)
fn reuse_sources(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) groups: vec3<u32>) {
    let stride = groups.x * WORKGROUP_SIZE;
    for (var r = gid.x; r < rs_params.n_rays; r += stride) {
        let now = rs_ranges[r];
        let before = rs_previous[r];
        for (var k = 0u; k < now.y; k++) {
            rs_sources[now.x + k] = select(0xffffffffu, before.x + k, k < before.y);
        }
    }
}
