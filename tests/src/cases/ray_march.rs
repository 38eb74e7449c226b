//! Rays and ray marching (`kernels/ray_march.wgsl`) driven directly:
//! ray generation (training, masked training and image mode, radial-
//! tangential and fisheye lenses, NDC, fixed and random background) against the oracle within a running f32 error bound
//! (`tolerance::Running`); the occupancy-grid march (count and write passes)
//! against the oracle's march, with the decisions the kernel's rounding can
//! flip counted and bounded; the sample glue exactly; the early-termination
//! truncation of far against the oracle, flips allowed only where exp's
//! rounding puts the transmittance within reach of the threshold; the
//! second march's sources among the first march's samples, exactly; the
//! second march's count resumed from the first march's samples, against
//! the oracle's whole march and exactly against the device's own.

use rand::Rng;
use rand_pcg::Pcg64;
use yamata::kernels::occupancy::GridParams;
use yamata::kernels::ray_march::{
    Camera, CountParams, GenerateRays, MarchCount, MarchCountResume, MarchParams, MarchWrite, PackSamples, Ray, RayGenParams,
    ReuseParams, ReuseSources, TruncateParams, TruncateRays, UnpackGrads, LENS_FISHEYE, LENS_RADIAL_TANGENTIAL,
};
use yamata::kernels::volume_render::{RayRange, Sample, SampleGrad};
use yamata::kernels::EntryPoint;
use yamata::{Device, Recording, SubmitOptions, TypedBuffer};
use yamata_reference::ray_march as oracle;

use super::{CaseResult, Outcome};
use crate::compare::{to_f64, u32_to_f64, Comparison};
use crate::tolerance::{self, Running, U};
use crate::inputs;

fn oracle_error(e: impl std::fmt::Display) -> yamata::Error {
    yamata::Error::BufferRange(format!("oracle: {e}"))
}

// ---------------------------------------------------------------------------
// generate_rays

const WIDTH: u32 = 24;
const HEIGHT: u32 = 16;
const N_IMAGES: u32 = 3;

/// A rotation from a random unit quaternion (f32 entries: the kernel's
/// inputs, exact; orthonormality is not needed, normalize follows).
fn rotation(rng: &mut Pcg64, spread: f32) -> [[f32; 3]; 3] {
    let q: [f32; 4] = [1.0, rng.random_range(-spread..spread), rng.random_range(-spread..spread), rng.random_range(-spread..spread)];
    let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// The lens of a case's cameras.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TestLens {
    Pinhole,
    /// Radial-tangential, a strong barrel.
    Distorted,
    /// OpenCV's fisheye with a GoPro-like polynomial and short focal
    /// lengths: the corners are up to 2.1 rad (120 degrees) off the axis,
    /// past where a pinhole's rays end.
    Fisheye,
}

/// Cameras: for NDC forward-facing ones (near-identity rotation, centres
/// around z = 0.3, so the near plane z = -1 is ahead); otherwise anywhere,
/// looking anywhere. Distinct intrinsics per image.
fn cameras(rng: &mut Pcg64, lens: TestLens, forward_facing: bool) -> Vec<Camera> {
    (0..N_IMAGES)
        .map(|i| {
            let r = rotation(rng, if forward_facing { 0.1 } else { 2.0 });
            let c: [f32; 3] = if forward_facing {
                [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(0.1..0.5)]
            } else {
                [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)]
            };
            let f = if lens == TestLens::Fisheye { 7.0 + 1.5 * i as f32 } else { 18.0 + 3.0 * i as f32 };
            Camera {
                c2w: [0, 1, 2].map(|row| [r[row][0], r[row][1], r[row][2], c[row]]),
                intrinsics: [f, f * 1.05, 0.5 * WIDTH as f32 + 0.3, 0.5 * HEIGHT as f32 - 0.2],
                distortion: match lens {
                    TestLens::Pinhole => [0.0; 4],
                    TestLens::Distorted => [-0.12, 0.03, 0.002, -0.0015],
                    TestLens::Fisheye => [0.05, -0.01, 0.004, -0.0005],
                },
                lens: [if lens == TestLens::Fisheye { LENS_FISHEYE } else { LENS_RADIAL_TANGENTIAL }, 0, 0, 0],
            }
        })
        .collect()
}

/// RGBA8 pixels, all distinct; a few fully transparent and opaque ones.
fn pixels(rng: &mut Pcg64) -> Vec<u32> {
    let n = (N_IMAGES * WIDTH * HEIGHT) as usize;
    (0..n)
        .map(|i| {
            let rgb = rng.random::<u32>() & 0x00ff_ffff;
            let a: u32 = match i % 17 {
                0 => 0,
                1 => 255,
                _ => rng.random_range(1..255),
            };
            rgb | (a << 24)
        })
        .collect()
}

/// A random pixel's sub-pixel point: the center with `pixel_centers`.
fn random_offset(p: &RayGenParams, h2: u32, h3: u32) -> [f32; 2] {
    if p.pixel_centers == 1 {
        [0.5, 0.5]
    } else {
        [oracle::unit_float(h2), oracle::unit_float(h3)]
    }
}

/// What the kernel's hash picks for `ray`: (image, pixel, sub-pixel offset,
/// background). Integer hashing and unit_float are exact, so this is the
/// kernel's own choice.
fn pick(p: &RayGenParams, kept: &[u32], ray: u32) -> (u32, u32, [f32; 2], [f32; 3]) {
    // The hash input is the ray's index in its whole batch, first_pixel +
    // ray (a batch generated in chunks draws the same rays).
    let index = p.first_pixel + ray;
    let h0 = oracle::pcg(p.seed ^ oracle::pcg(index));
    let (mut image, mut pixel, mut offset) = (p.image, index, [0.5f32, 0.5]);
    if p.mode == 0 {
        let h1 = oracle::pcg(h0);
        let h2 = oracle::pcg(h1);
        let h3 = oracle::pcg(h2);
        image = h0 % p.n_images;
        pixel = h1 % (p.width * p.height);
        offset = random_offset(p, h2, h3);
    } else if p.mode == 2 {
        let h1 = oracle::pcg(h0);
        let h2 = oracle::pcg(h1);
        let h3 = oracle::pcg(h2);
        let id = kept[(h1 % p.n_kept) as usize];
        image = id / (p.width * p.height);
        pixel = id % (p.width * p.height);
        offset = random_offset(p, h2, h3);
    }
    let bg = if p.bg_mode == 1 {
        let b1 = oracle::pcg(h0 ^ 0x9e37_79b9);
        let b2 = oracle::pcg(b1);
        let b3 = oracle::pcg(b2);
        [b1, b2, b3].map(oracle::unit_float)
    } else {
        [p.bg_r, p.bg_g, p.bg_b]
    };
    (image, pixel, offset, bg)
}

/// The kernel's undistortion in f64 with running error bounds.
fn undistort(d: [Running; 2], k: [f32; 4]) -> [Running; 2] {
    let [k1, k2, p1, p2] = k.map(Running::exact);
    let two = Running::exact(2.0);
    let one = Running::exact(1.0);
    let mut u = d;
    for _ in 0..10 {
        let r2 = u[0].mul(u[0]).add(u[1].mul(u[1]));
        let radial = one.add(r2.mul(k1.add(r2.mul(k2))));
        let tx = two.mul(p1).mul(u[0]).mul(u[1]).add(p2.mul(r2.add(two.mul(u[0]).mul(u[0]))));
        let ty = p1.mul(r2.add(two.mul(u[1]).mul(u[1]))).add(two.mul(p2).mul(u[0]).mul(u[1]));
        u = [d[0].sub(tx).div(radial), d[1].sub(ty).div(radial)];
    }
    u
}

/// `1/n!` as the kernel's f32 constant holds it: the exact value, off by
/// the constant's rounding.
fn inverse_factorial(n: u32) -> Running {
    let exact = 1.0 / (1..=n).map(f64::from).product::<f64>();
    Running::with_err(exact, (f64::from(exact as f32) - exact).abs())
}

/// The kernel's Horner evaluation of sum_j (-t)^j / (first + 2j)!, j =
/// 0..9 (its sinc, first = 1, and cos, first = 0, of t = theta^2), with
/// the series' remainder, at most its first omitted term t^10 /
/// (first + 20)! (an alternating series of falling terms), as error.
fn taylor_of_square(t: Running, first: u32) -> Running {
    let mut p = inverse_factorial(first + 18);
    for j in (0..9).rev() {
        p = inverse_factorial(first + 2 * j).sub(t.mul(p));
    }
    let remainder = t.value.abs().powi(10) * inverse_factorial(first + 20).value;
    p.add(Running::with_err(0.0, remainder))
}

/// The kernel's fisheye_direction in f64 with running error bounds: the
/// fixed-point iteration s = 1 / g(theta_d^2 s^2), then (d s sinc, cos).
fn fisheye_direction(d: [Running; 2], k: [f32; 4]) -> [Running; 3] {
    let [k1, k2, k3, k4] = k.map(Running::exact);
    let one = Running::exact(1.0);
    let rd2 = d[0].mul(d[0]).add(d[1].mul(d[1]));
    let mut s = one;
    for _ in 0..10 {
        let t = rd2.mul(s).mul(s);
        s = one.div(one.add(t.mul(k1.add(t.mul(k2.add(t.mul(k3.add(t.mul(k4)))))))));
    }
    let t = rd2.mul(s).mul(s);
    let radial = s.mul(taylor_of_square(t, 1));
    [d[0].mul(radial), d[1].mul(radial), taylor_of_square(t, 0)]
}

/// One ray as exact values with error bounds: origin, direction, view
/// (xyz each), and the target rgb.
struct ExpectedRay {
    origin: [Running; 3],
    direction: [Running; 3],
    view: [Running; 3],
    target: [Running; 3],
}

fn expected_ray(p: &RayGenParams, cams: &[Camera], pix: &[u32], kept: &[u32], ray: u32) -> ExpectedRay {
    let (image, pixel, offset, bg) = pick(p, kept, ray);
    let cam = cams[image as usize];
    let [fx, fy, cx, cy] = cam.intrinsics.map(Running::exact);
    // f32(pixel % W) is exact (< 2^24); + offset rounds.
    let px = Running::exact((pixel % p.width) as f32).add(Running::exact(offset[0]));
    let py = Running::exact((pixel / p.width) as f32).add(Running::exact(offset[1]));
    let seen = [px.sub(cx).div(fx), py.sub(cy).div(fy)];
    let d_cam = if cam.lens[0] == LENS_FISHEYE {
        let v = fisheye_direction(seen, cam.distortion);
        [v[0], v[1].neg(), v[2].neg()]
    } else {
        let xy = undistort(seen, cam.distortion);
        [xy[0], xy[1].neg(), Running::exact(-1.0)]
    };
    let world: [Running; 3] = [0, 1, 2].map(|row| {
        let r = cam.c2w[row].map(Running::exact);
        r[0].mul(d_cam[0]).add(r[1].mul(d_cam[1])).add(r[2].mul(d_cam[2]))
    });
    let view = tolerance::normalize(world);
    let mut origin = [0, 1, 2].map(|row| Running::exact(cam.c2w[row][3]));
    let mut direction = view;
    if p.ndc == 1 {
        let one = Running::exact(1.0);
        let two = Running::exact(2.0);
        let t = one.add(origin[2]).neg().div(direction[2]);
        let o = [0, 1, 2].map(|a| origin[a].add(t.mul(direction[a])));
        let ax = fx.neg().div(Running::exact(0.5).mul(Running::exact(p.width as f32)));
        let ay = fy.neg().div(Running::exact(0.5).mul(Running::exact(p.height as f32)));
        origin = [ax.mul(o[0]).div(o[2]), ay.mul(o[1]).div(o[2]), one.add(two.div(o[2]))];
        direction = [
            ax.mul(direction[0].div(direction[2]).sub(o[0].div(o[2]))),
            ay.mul(direction[1].div(direction[2]).sub(o[1].div(o[2]))),
            two.neg().div(o[2]),
        ];
    }
    let rgba = pix[(image * p.width * p.height + pixel) as usize];
    // byte * f32(1/255): the constant is within u/255 of 1/255.
    let inv255 = Running::with_err(1.0 / 255.0, U / 255.0);
    let channel = |shift: u32| Running::exact(((rgba >> shift) & 255) as f32).mul(inv255);
    let a = channel(24);
    let one_minus_a = Running::exact(1.0).sub(a);
    let target = [0, 8, 16].map(channel);
    let target = [0, 1, 2].map(|c| target[c].mul(a).add(Running::exact(bg[c]).mul(one_minus_a)));
    ExpectedRay { origin, direction, view, target }
}

struct GenConfig {
    label: &'static str,
    mode: u32,
    lens: TestLens,
    ndc: bool,
    random_bg: bool,
    /// Training: the chunk's first ray (a batch in chunks); image: the first pixel.
    first_pixel: u32,
    /// Random modes through the pixels' centers (the PSNR curve's pixels).
    centers: bool,
}

fn generate_one(device: &dyn Device, c: &GenConfig) -> Result<Outcome, yamata::Error> {
    let mut rng = inputs::rng(&format!("ray_march.generate {}", c.label));
    let cams = cameras(&mut rng, c.lens, c.ndc);
    let pix = pixels(&mut rng);
    let (image, first_pixel, n_rays) = if c.mode != 1 { (0, c.first_pixel, 1500) } else { (1, c.first_pixel, WIDTH * HEIGHT - c.first_pixel) };
    // Masked training (mode 2): a random third of image 0's pixels, a
    // block of image 1 (a passer-by cut out) and none of image 2.
    let kept: Vec<u32> = if c.mode == 2 {
        let area = WIDTH * HEIGHT;
        let in_block = |px: u32| (4..14).contains(&(px % WIDTH)) && (3..11).contains(&(px / WIDTH));
        (0..area)
            .filter(|_| rng.random_range(0..3) == 0)
            .chain((0..area).filter(|&px| !in_block(px)).map(|px| area + px))
            .collect()
    } else {
        vec![0]
    };
    let p = RayGenParams {
        n_rays,
        mode: c.mode,
        image,
        first_pixel,
        n_images: N_IMAGES,
        width: WIDTH,
        height: HEIGHT,
        seed: rng.random(),
        bg_mode: u32::from(c.random_bg),
        bg_r: 0.25,
        bg_g: 0.5,
        bg_b: 1.0,
        ndc: u32::from(c.ndc),
        near: 0.05,
        far: 12.5,
        n_kept: if c.mode == 2 { kept.len() as u32 } else { 0 },
        pixel_centers: u32::from(c.centers),
    };
    let k = GenerateRays::kernel(device, &Default::default())?;
    let b_cams = TypedBuffer::from_slice(device, &cams)?;
    let b_pix = TypedBuffer::from_slice(device, &pix)?;
    let n = n_rays as usize;
    let b_rays = TypedBuffer::<Ray>::new(device, n)?;
    let b_targets = TypedBuffer::<f32>::new(device, 3 * n)?;
    let b_bg = TypedBuffer::<f32>::new(device, 3 * n)?;
    let b_kept = TypedBuffer::from_slice(device, &kept)?;
    let mut rec = Recording::new();
    let bindings = GenerateRays {
        gen_cameras: &b_cams,
        gen_pixels: &b_pix,
        gen_rays: &b_rays,
        gen_targets: &b_targets,
        gen_background: &b_bg,
        gen_kept: &b_kept,
    };
    k.dispatch_items(&mut rec, device, &bindings, &p, u64::from(n_rays));
    rec.submit(device, SubmitOptions::default())?;
    let (rays, targets, bg) = (b_rays.read(device)?, b_targets.read(device)?, b_bg.read(device)?);
    let want = oracle::generate_rays_kept(&cams, &pix, &kept, &p).map_err(oracle_error)?;
    // A masked draw may only go through kept pixels (the oracle's choice is
    // the kernel's: integer hashing is exact, and the targets below show it).
    if c.mode == 2 {
        let area = WIDTH * HEIGHT;
        if let Some((r, &(i, px))) = want.sources.iter().enumerate().find(|(_, &(i, px))| !kept.contains(&(i * area + px))) {
            return Err(oracle_error(format!("ray {r} drew masked pixel {px} of image {i}")));
        }
    }

    // Values: the oracle is the exact value rounded once to f32, the device
    // within the running bound of the exact value: err + u |value|. Copies
    // (near, far, view.w, the background) and the hash's integer choices
    // are exact; the choice of image and pixel shows in the target (pixels
    // differ by >= 1/255 in some channel, far beyond the bound) and in the
    // direction (neighbouring pixels' differ by ~1/f).
    let (mut got_v, mut want_v, mut bound_v) = (Vec::new(), Vec::new(), Vec::new());
    let mut push = |g: f32, w: f32, b: f64| {
        got_v.push(f64::from(g));
        want_v.push(f64::from(w));
        bound_v.push(b);
    };
    let mut worst_err = 0.0f64;
    for r in 0..n {
        let e = expected_ray(&p, &cams, &pix, &kept, r as u32);
        let (g, w) = (&rays[r], &want.rays[r]);
        let b = |v: &Running| v.err + U * v.value.abs();
        for a in 0..3 {
            push(g.origin[a], w.origin[a], b(&e.origin[a]));
            push(g.direction[a], w.direction[a], b(&e.direction[a]));
            push(g.view[a], w.view[a], b(&e.view[a]));
            push(targets[3 * r + a], want.targets[3 * r + a], b(&e.target[a]));
            push(bg[3 * r + a], want.background[3 * r + a], tolerance::EXACT);
            worst_err = worst_err.max(e.direction[a].err / e.direction[a].value.abs().max(1e-3));
        }
        push(g.origin[3], w.origin[3], tolerance::EXACT);
        push(g.direction[3], w.direction[3], tolerance::EXACT);
        push(g.view[3], w.view[3], tolerance::EXACT);
    }
    let cmp = Comparison::new(&got_v, &want_v, &bound_v);
    Ok(Outcome::new(format!("ray_march.generate {}", c.label), cmp)
        .with_note(format!("{n} rays; running f32 bound, worst dir {:.0}u rel", worst_err / U)))
}

pub fn generate(device: &dyn Device) -> CaseResult {
    let configs = [
        GenConfig { label: "train", mode: 0, lens: TestLens::Pinhole, ndc: false, random_bg: true, first_pixel: 0, centers: false },
        GenConfig { label: "train chunk+dist", mode: 0, lens: TestLens::Distorted, ndc: false, random_bg: false, first_pixel: 1000, centers: false },
        GenConfig { label: "train masked+dist", mode: 2, lens: TestLens::Distorted, ndc: false, random_bg: true, first_pixel: 300, centers: false },
        GenConfig { label: "train fisheye", mode: 0, lens: TestLens::Fisheye, ndc: false, random_bg: false, first_pixel: 77, centers: false },
        GenConfig { label: "eval centers", mode: 0, lens: TestLens::Distorted, ndc: false, random_bg: false, first_pixel: 0, centers: true },
        GenConfig { label: "eval centers masked", mode: 2, lens: TestLens::Pinhole, ndc: false, random_bg: false, first_pixel: 0, centers: true },
        GenConfig { label: "image fisheye", mode: 1, lens: TestLens::Fisheye, ndc: false, random_bg: true, first_pixel: 0, centers: false },
        GenConfig { label: "image+dist+ndc", mode: 1, lens: TestLens::Distorted, ndc: true, random_bg: false, first_pixel: 37, centers: false },
        GenConfig { label: "image+ndc+rand bg", mode: 1, lens: TestLens::Pinhole, ndc: true, random_bg: true, first_pixel: 5, centers: false },
    ];
    configs.iter().map(|c| generate_one(device, c)).collect()
}

// ---------------------------------------------------------------------------
// march_count / march_write

const BOX_MIN: [f32; 3] = [-1.0, -0.5, -2.0];
const BOX_MAX: [f32; 3] = [1.5, 1.0, 1.0];
/// Poisoned floats past the capacity: the write must leave them.
const SLACK: usize = 64;

fn march_params(grid_res: u32, cone_angle: f32, n_rays: u32, capacity: u32, seed: u32) -> MarchParams {
    MarchParams {
        n_rays,
        max_samples: 1024,
        capacity,
        grid_res,
        aabb_min_x: BOX_MIN[0],
        aabb_min_y: BOX_MIN[1],
        aabb_min_z: BOX_MIN[2],
        min_step: 3.0 * 1.732_050_8 / 1024.0,
        aabb_max_x: BOX_MAX[0],
        aabb_max_y: BOX_MAX[1],
        aabb_max_z: BOX_MAX[2],
        max_step: 0.05,
        cone_angle,
        jitter: 1,
        seed,
        cascades: 1,
        mips: 0,
    }
}

/// Rays from outside the box aimed at a point inside it, from inside the
/// box, rays that miss, and near-axis-parallel ones (tiny direction
/// components: huge slab distances, the DDA's per-axis exit).
fn march_rays(rng: &mut Pcg64, n: usize) -> Vec<Ray> {
    let inside = |rng: &mut Pcg64| -> [f32; 3] { [0, 1, 2].map(|a| rng.random_range(BOX_MIN[a]..BOX_MAX[a])) };
    (0..n)
        .map(|i| {
            let (o, target) = match i % 8 {
                0 => (inside(rng), inside(rng)),
                1 => ([6.0, 5.0, 4.0], [-6.0, 5.0, 4.0]), // misses
                _ => {
                    let dir: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                    let l = dir.iter().map(|v| v * v).sum::<f32>().sqrt().max(0.1);
                    let c = inside(rng);
                    ([0, 1, 2].map(|a| c[a] + 4.0 * dir[a] / l), inside(rng))
                }
            };
            let mut d = [0, 1, 2].map(|a| target[a] - o[a]);
            if i % 8 == 7 {
                let a = rng.random_range(0..3);
                d[a] = 1e-4 * d[a].signum();
            }
            let l = d.iter().map(|v| v * v).sum::<f32>().sqrt();
            let d = d.map(|v| v / l);
            Ray { origin: [o[0], o[1], o[2], 0.05], direction: [d[0], d[1], d[2], 30.0], view: [d[0], d[1], d[2], 0.0] }
        })
        .collect()
}

/// Bitfield of `cascades` res^3 grids: in each a ball of occupied cells
/// plus `noise` (a third of it in the outer cascades, which then are
/// max-pooled as the grid's update leaves them), followed by `mips` mip
/// levels pooled by the oracle.
fn bitfield(rng: &mut Pcg64, res: u32, cascades: u32, mips: u32, noise: f64) -> Vec<u32> {
    let per = (res as usize).pow(3);
    let mut bits = vec![0u32; (per * cascades as usize).div_ceil(32).max(1)];
    for k in 0..cascades as usize {
        let noise = if k == 0 { noise } else { noise / 3.0 };
        for c in 0..per {
            let r = res as usize;
            let p = [c % r, (c / r) % r, c / (r * r)].map(|v| (v as f64 + 0.5) / r as f64 - 0.5);
            let ball = p.iter().map(|v| v * v).sum::<f64>() < 0.3 * 0.3;
            if ball || rng.random_bool(noise) {
                let cell = k * per + c;
                bits[cell / 32] |= 1 << (cell % 32);
            }
        }
    }
    let pool = |level| GridParams { n: (per / 32) as u32, res, cascades, level, ..Default::default() };
    for level in 1..cascades {
        if let Err(e) = yamata_reference::occupancy::bitfield_pool(&mut bits, &pool(level)) {
            panic!("the test's own pooling: {e}");
        }
    }
    if mips > 0 {
        bits.resize(yamata_reference::ray_march::bitfield_words(res, cascades, mips).unwrap_or(0), 0);
        if let Err(e) = yamata_reference::occupancy::bitfield_mips(&mut bits, res, cascades, mips) {
            panic!("the test's own mip levels: {e}");
        }
    }
    bits
}

struct MarchRun {
    counts: Vec<u32>,
    ranges: Vec<[u32; 2]>,
    positions: Vec<f32>,
    directions: Vec<f32>,
    samples: Vec<Sample>,
    offsets: Vec<u32>,
}

/// The count pass, the host's exclusive scan of the device's counts, the
/// write pass (two submissions).
fn run_march(device: &dyn Device, rays: &[Ray], bits: &[u32], p: &MarchParams) -> Result<MarchRun, yamata::Error> {
    let kc = MarchCount::kernel(device, &Default::default())?;
    let kw = MarchWrite::kernel(device, &Default::default())?;
    let n = rays.len();
    let b_rays = TypedBuffer::from_slice(device, rays)?;
    let b_bits = TypedBuffer::from_slice(device, bits)?;
    let b_counts = TypedBuffer::from_slice(device, &vec![u32::MAX; n])?;
    let mut rec = Recording::new();
    kc.dispatch_items(&mut rec, device, &MarchCount { march_rays: &b_rays, march_bits: &b_bits, mc_counts: &b_counts }, p, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    let counts = b_counts.read(device)?;
    let mut offsets = Vec::with_capacity(n);
    let mut total = 0u32;
    for &c in &counts {
        offsets.push(total);
        total = total.saturating_add(c);
    }
    let cap = p.capacity as usize;
    let b_offsets = TypedBuffer::from_slice(device, &offsets)?;
    let b_ranges = TypedBuffer::from_slice(device, &vec![RayRange { first: u32::MAX, count: u32::MAX }; n])?;
    let b_pos = TypedBuffer::from_slice(device, &vec![f32::NAN; 3 * (cap + SLACK)])?;
    let b_dir = TypedBuffer::from_slice(device, &vec![f32::NAN; 3 * (cap + SLACK)])?;
    let nan = Sample { sigma: f32::NAN, r: f32::NAN, g: f32::NAN, b: f32::NAN, delta: f32::NAN, t: f32::NAN };
    let b_samples = TypedBuffer::from_slice(device, &vec![nan; cap + SLACK])?;
    let mut rec = Recording::new();
    let bindings = MarchWrite {
        march_rays: &b_rays,
        march_bits: &b_bits,
        mw_offsets: &b_offsets,
        mw_ranges: &b_ranges,
        mw_positions: &b_pos,
        mw_directions: &b_dir,
        mw_samples: &b_samples,
    };
    kw.dispatch_items(&mut rec, device, &bindings, p, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    Ok(MarchRun {
        counts,
        ranges: b_ranges.read(device)?.into_iter().map(|r| [r.first, r.count]).collect(),
        positions: b_pos.read(device)?,
        directions: b_dir.read(device)?,
        samples: b_samples.read(device)?,
        offsets,
    })
}

/// At most this fraction of rays may take a flipped decision.
const MAX_FLIPPED: f64 = 0.01;

/// A march problem: rays, the grid's bitfield, the parameters (capacity
/// set from the oracle's total) and the oracle's samples per ray.
pub(crate) struct MarchInputs {
    pub(crate) rays: Vec<Ray>,
    pub(crate) bits: Vec<u32>,
    pub(crate) p: MarchParams,
    pub(crate) want: Vec<Vec<oracle::MarchedSample>>,
    pub(crate) total: usize,
}

/// The occupancy grid of a march problem: `cascades` res^3 grids of a
/// ball and `noise` (a fraction of random cells), and `mips` levels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TestGrid {
    pub(crate) res: u32,
    pub(crate) cascades: u32,
    pub(crate) mips: u32,
    pub(crate) noise: f64,
}

impl TestGrid {
    /// A trained grid's sparsity (a ball and 0.1% stray cells, so most
    /// blocks of up to 8^3 cells around the ball are empty) with every mip
    /// level the resolution allows: the march leaves empty blocks.
    pub(crate) fn sparse(res: u32, cascades: u32) -> TestGrid {
        TestGrid { res, cascades, mips: yamata_reference::ray_march::mips_for(res), noise: 0.001 }
    }
}

/// `n_rays` rays through the grid `g` (res 0: no grid); with `overflow`
/// the capacity holds half the samples.
pub(crate) fn march_inputs_grid(label: &str, g: TestGrid, cone: f32, n_rays: usize, overflow: bool) -> MarchInputs {
    let (grid_res, cascades) = (g.res, g.cascades);
    let mut rng = inputs::rng(&format!("ray_march.march {label}"));
    let rays = march_rays(&mut rng, n_rays);
    let bits = bitfield(&mut rng, grid_res, cascades, g.mips, g.noise);
    let mut p = MarchParams { cascades, mips: g.mips, ..march_params(grid_res, cone, n_rays as u32, u32::MAX, rng.random()) };
    let want: Vec<Vec<oracle::MarchedSample>> =
        rays.iter().enumerate().map(|(i, r)| oracle::march_ray(r, i as u32, &bits, &p, p.max_samples)).collect();
    let total: usize = want.iter().map(Vec::len).sum();
    p.capacity = if overflow { (total / 2) as u32 } else { total as u32 + 7 };
    MarchInputs { rays, bits, p, want, total }
}

/// Both passes on the device against the oracle.
pub(crate) fn check_march(device: &dyn Device, m: &MarchInputs) -> Result<MarchChecked, yamata::Error> {
    let run = run_march(device, &m.rays, &m.bits, &m.p)?;
    Ok(compare_march(m, &run))
}

fn march_one(device: &dyn Device, label: &str, grid_res: u32, cone: f32, n_rays: usize, overflow: bool) -> Result<Vec<Outcome>, yamata::Error> {
    march_one_cascaded(device, label, grid_res, 1, cone, n_rays, overflow)
}

fn march_one_cascaded(
    device: &dyn Device,
    label: &str,
    grid_res: u32,
    cascades: u32,
    cone: f32,
    n_rays: usize,
    overflow: bool,
) -> Result<Vec<Outcome>, yamata::Error> {
    march_one_grid(device, label, TestGrid { res: grid_res, cascades, mips: 0, noise: 0.15 }, cone, n_rays, overflow)
}

fn march_one_grid(device: &dyn Device, label: &str, g: TestGrid, cone: f32, n_rays: usize, overflow: bool) -> Result<Vec<Outcome>, yamata::Error> {
    let m = march_inputs_grid(label, g, cone, n_rays, overflow);
    let c = check_march(device, &m)?;
    let name = format!("ray_march.march {label}");
    Ok(vec![
        Outcome::new(format!("{name} counts"), c.counts).with_note(format!(
            "{n_rays} rays, {} samples; {} rays flipped ({:.2}%)",
            m.total,
            c.n_flipped,
            100.0 * c.n_flipped as f64 / n_rays as f64
        )),
        Outcome::new(format!("{name} ranges"), c.ranges).with_note(format!("capacity {}, kept {}; exact", m.p.capacity, c.kept)),
        Outcome::new(format!("{name} samples"), c.samples).with_note("agreeing rays; t, delta, position"),
    ])
}

/// The march's comparisons: counts (within one sample, at most
/// MAX_FLIPPED of the rays), ranges and the poison past them (exact), and
/// the samples of the agreeing rays.
pub(crate) struct MarchChecked {
    pub(crate) counts: Comparison,
    pub(crate) ranges: Comparison,
    pub(crate) samples: Comparison,
    pub(crate) n_flipped: usize,
    pub(crate) kept: usize,
}

fn compare_march(m: &MarchInputs, run: &MarchRun) -> MarchChecked {
    let (rays, p, want) = (&m.rays, &m.p, &m.want);
    let (n_rays, grid_res, cone) = (rays.len(), p.grid_res, p.cone_angle);
    let cap = p.capacity as usize;

    // Counts: a ray may differ by one sample where f32 rounding flips a
    // decision (t < t1, a cell boundary, the ceil of a skip); at most
    // MAX_FLIPPED of the rays may, and never by more than one.
    let got_n = u32_to_f64(&run.counts);
    let want_n: Vec<f64> = want.iter().map(|w| w.len() as f64).collect();
    let mut counts = Comparison::uniform(&got_n, &want_n, 1.0);
    let flipped: Vec<bool> = (0..n_rays).map(|r| run.counts[r] as usize != want[r].len()).collect();
    let n_flipped = flipped.iter().filter(|&&f| f).count();
    let fraction = n_flipped as f64 / n_rays as f64;
    if fraction > MAX_FLIPPED {
        counts.failures += 1;
        counts.first_failure.get_or_insert(format!("{n_flipped} of {n_rays} rays differ in count (> {MAX_FLIPPED})"));
    }

    // Ranges: the write pass's counts are the count pass's, clipped to the
    // room left by the capacity; first = min(offset, capacity). Exact.
    let (mut got_r, mut want_r) = (Vec::new(), Vec::new());
    let mut kept = 0usize;
    for r in 0..n_rays {
        let first = run.offsets[r] as usize;
        let room = if first < cap { (cap - first).min(p.max_samples as usize) } else { 0 };
        let n = (run.counts[r] as usize).min(room);
        kept += n;
        got_r.extend(run.ranges[r].map(f64::from));
        want_r.extend([first.min(cap) as f64, n as f64]);
    }
    // Nothing is written past the kept prefix (poison intact).
    let kept_end = kept.min(cap);
    let tail = |v: &[f32], w: usize| -> Vec<f64> { to_f64(&v[w * kept_end..]) };
    let tail_pos = tail(&run.positions, 3);
    let tail_dir = tail(&run.directions, 3);
    let tail_s: Vec<f64> = run.samples[kept_end..].iter().flat_map(|s| [s.sigma, s.r, s.g, s.b, s.delta, s.t]).map(f64::from).collect();
    let ranges = Comparison::uniform(&got_r, &want_r, tolerance::EXACT)
        .merge(Comparison::uniform(&tail_pos, &vec![f64::NAN; tail_pos.len()], tolerance::EXACT))
        .merge(Comparison::uniform(&tail_dir, &vec![f64::NAN; tail_dir.len()], tolerance::EXACT))
        .merge(Comparison::uniform(&tail_s, &vec![f64::NAN; tail_s.len()], tolerance::EXACT));

    // Samples of the rays that agree: t, delta, position within the march
    // bound (tolerance::march_t_rel; position x = o + t d -> (x - lo) /
    // extent through Running), view direction copied and sigma, rgb zero
    // exactly. Both sides evaluate the same operations: 2x one's bound.
    let (mut got_s, mut want_s, mut bound_s) = (Vec::new(), Vec::new(), Vec::new());
    let lo = BOX_MIN.map(Running::exact);
    let extent = [0, 1, 2].map(|a| Running::exact(BOX_MAX[a]).sub(lo[a]));
    for r in 0..n_rays {
        if flipped[r] {
            continue;
        }
        let [first, n] = run.ranges[r];
        let ray = &rays[r];
        for k in 0..(n as usize).min(want[r].len()) {
            let s = first as usize + k;
            let w = &want[r][k];
            let t = f64::from(w.t);
            let e_t = t.abs() * tolerance::march_t_rel(tolerance::march_steps(k, grid_res));
            let e_dt = if cone == 0.0 { 0.0 } else { f64::from(cone) * e_t + U * f64::from(w.delta) };
            let d = &run.samples[s];
            got_s.extend([d.t, d.delta, d.sigma, d.r, d.g, d.b].map(f64::from));
            want_s.extend([w.t, w.delta, 0.0, 0.0, 0.0, 0.0].map(f64::from));
            bound_s.extend([2.0 * e_t, 2.0 * e_dt, 0.0, 0.0, 0.0, 0.0]);
            for a in 0..3 {
                let da = f64::from(ray.direction[a]);
                let x = f64::from(ray.origin[a]) + t * da;
                let e_x = da.abs() * e_t + U * (t * da).abs() + U * x.abs();
                let pos = Running::with_err(x, e_x).sub(lo[a]).div(extent[a]);
                got_s.push(f64::from(run.positions[3 * s + a]));
                want_s.push(f64::from(w.position[a]));
                bound_s.push(2.0 * pos.err);
                got_s.push(f64::from(run.directions[3 * s + a]));
                want_s.push(f64::from(w.direction[a]));
                bound_s.push(tolerance::EXACT);
            }
        }
    }
    let samples = Comparison::new(&got_s, &want_s, &bound_s);
    MarchChecked { counts, ranges, samples, n_flipped, kept: kept_end }
}

pub fn march(device: &dyn Device) -> CaseResult {
    let mut out = march_one(device, "res16 cone0", 16, 0.0, 400, false)?;
    out.extend(march_one(device, "res128 cone1/256", 128, 1.0 / 256.0, 300, false)?);
    out.extend(march_one(device, "no grid", 0, 0.0, 200, false)?);
    out.extend(march_one(device, "res16 overflow", 16, 1.0 / 256.0, 300, true)?);
    // Nested grids: cascade 0 is the central 1/8 of the box; the cone step
    // grows past the inner cells (the march asks the coarser cascade), and
    // empty cells are skipped from the coarsest empty cascade.
    out.extend(march_one_cascaded(device, "res16 4 cascades cone1/64", 16, 4, 1.0 / 64.0, 400, false)?);
    out.extend(march_one_cascaded(device, "res32 2 cascades cone0", 32, 2, 0.0, 300, false)?);
    // Empty space left by mip blocks (a sparse grid, every level the
    // resolution has): the samples of the cell-by-cell march.
    out.extend(march_one_grid(device, "res32 mips cone0", TestGrid::sparse(32, 1), 0.0, 300, false)?);
    out.extend(march_one_grid(device, "res16 3 cascades mips cone1/64", TestGrid::sparse(16, 3), 1.0 / 64.0, 300, false)?);
    out.extend(march_one_grid(device, "res32 mips overflow", TestGrid::sparse(32, 1), 1.0 / 256.0, 300, true)?);
    Ok(out)
}

// ---------------------------------------------------------------------------
// pack_samples / unpack_grads

pub fn glue(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("ray_march.glue");
    let n = 1001usize;
    let mut sigma = inputs::uniform_f32(&mut rng, n, -10.0, 1e3);
    let rgb = inputs::uniform_f32(&mut rng, 3 * n, 0.0, 1.0);
    sigma[0] = f32::INFINITY;
    sigma[1] = -0.0;
    let samples: Vec<Sample> = (0..n)
        .map(|_| Sample { sigma: -7.0, r: -7.0, g: -7.0, b: -7.0, delta: rng.random(), t: rng.random_range(0.0..10.0) })
        .collect();
    let mut grads: Vec<[f32; 4]> = (0..n).map(|_| [0, 1, 2, 3].map(|_| rng.random_range(-1.0..1.0))).collect();
    grads[0] = [f32::INFINITY, f32::NEG_INFINITY, 1e-30, -0.0];
    let kp = PackSamples::kernel(device, &Default::default())?;
    let ku = UnpackGrads::kernel(device, &Default::default())?;
    let b_sigma = TypedBuffer::from_slice(device, &sigma)?;
    let b_rgb = TypedBuffer::from_slice(device, &rgb)?;
    let b_samples = TypedBuffer::from_slice(device, &samples)?;
    let grad_rows: Vec<SampleGrad> = grads.iter().map(|&[sigma, r, g, b]| SampleGrad { sigma, r, g, b }).collect();
    let b_grads = TypedBuffer::from_slice(device, &grad_rows)?;
    // One element past n: must stay.
    let b_d_sigma = TypedBuffer::from_slice(device, &vec![-3.0f32; n + 1])?;
    let b_d_rgb = TypedBuffer::from_slice(device, &vec![-3.0f32; 3 * n + 3])?;
    let params = CountParams { n: n as u32 };
    let mut rec = Recording::new();
    kp.dispatch_items(&mut rec, device, &PackSamples { ps_sigma: &b_sigma, ps_rgb: &b_rgb, ps_samples: &b_samples }, &params, n as u64);
    ku.dispatch_items(&mut rec, device, &UnpackGrads { ug_grads: &b_grads, ug_d_sigma: &b_d_sigma, ug_d_rgb: &b_d_rgb }, &params, n as u64);
    rec.submit(device, SubmitOptions::default())?;

    let want_samples = oracle::pack_samples(&sigma, &rgb, &samples).map_err(oracle_error)?;
    let flat = |v: &[Sample]| -> Vec<f64> { v.iter().flat_map(|s| [s.sigma, s.r, s.g, s.b, s.delta, s.t]).map(f64::from).collect() };
    let pack = Comparison::uniform(&flat(&b_samples.read(device)?), &flat(&want_samples), tolerance::EXACT);
    let (want_ds, want_drgb) = oracle::unpack_grads(&grads);
    let mut want_ds = to_f64(&want_ds);
    want_ds.push(-3.0);
    let mut want_drgb = to_f64(&want_drgb);
    want_drgb.extend([-3.0; 3]);
    let unpack = Comparison::uniform(&to_f64(&b_d_sigma.read(device)?), &want_ds, tolerance::EXACT)
        .merge(Comparison::uniform(&to_f64(&b_d_rgb.read(device)?), &want_drgb, tolerance::EXACT));
    Ok(vec![
        Outcome::new("ray_march.glue pack_samples", pack).with_note("exact; delta, t kept"),
        Outcome::new("ray_march.glue unpack_grads", unpack).with_note("exact; past n untouched"),
    ])
}

// ---------------------------------------------------------------------------
// truncate_rays

/// Rays past `n_rays` in the buffer: the kernel must leave them.
const TRUNCATE_SLACK: usize = 8;

/// Rays, their sample ranges (with gaps; some empty), samples and densities.
/// Densities per ray kind: all zero (transparent), random log-uniform ones,
/// a huge (1e30) or infinite one somewhere, a random mix, and rays whose
/// constant optical depth -ln(m) / K makes T land on the threshold `m` at
/// sample K - 1 up to rounding (where a GPU's exp may flip the decision).
fn truncate_inputs(rng: &mut Pcg64, n: usize, m: f32) -> (Vec<RayRange>, Vec<Sample>, Vec<f32>, Vec<Ray>) {
    let (mut ranges, mut samples, mut sigma, mut rays) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in 0..n + TRUNCATE_SLACK {
        samples.extend((0..rng.random_range(0..3)).map(|_| Sample { delta: 0.5, t: -1.0, ..Default::default() }));
        sigma.resize(samples.len(), f32::NAN);
        let count = if r % 11 == 4 { 0 } else { rng.random_range(1..40usize) };
        let first = samples.len() as u32;
        let mut t = rng.random_range(0.05f32..2.0);
        let kind = r % 6;
        let on_threshold = rng.random_range(1..=count.max(1));
        for k in 0..count {
            let delta = inputs::log_uniform(rng, 1e-3, 0.1);
            let density = match kind {
                0 => 0.0,
                1 => inputs::log_uniform(rng, 1e-2, 1e3),
                2 if k == count / 2 => if r % 12 == 2 { f32::INFINITY } else { 1e30 },
                2 => rng.random_range(0.0..2.0),
                3 if m > 0.0 => (-(f64::from(m).ln()) / on_threshold as f64 / f64::from(delta)) as f32,
                _ => match rng.random_range(0..4) {
                    0 => 0.0,
                    1 => inputs::log_uniform(rng, 1e-1, 1e4),
                    _ => rng.random_range(0.0..30.0),
                },
            };
            samples.push(Sample { sigma: -9.0, r: -9.0, g: -9.0, b: -9.0, delta, t });
            sigma.push(density);
            t += delta;
        }
        ranges.push(RayRange { first, count: count as u32 });
        let v: [f32; 12] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        // far anywhere from before the samples to past them: min(far, .) must keep the smaller.
        let far = if r % 7 == 1 { rng.random_range(0.0..t) } else { t + rng.random_range(0.0..2.0) };
        rays.push(Ray { origin: [v[0], v[1], v[2], v[3].abs()], direction: [v[4], v[5], v[6], far], view: [v[8], v[9], v[10], v[11]] });
    }
    (ranges, samples, sigma, rays)
}

/// The far values a kernel may write for one ray.
///
/// Error model: the oracle's T_k is the kernel's f32 product in the
/// kernel's order. The device's T_k and the oracle's each differ from the
/// exact product by at most `tolerance::transmittance_rel(x_0..=x_k)` T_k
/// (x rounded, exp within Vulkan's 3 + 2x ulp, one rounding per product;
/// the cap at x = 20 never matters here: T_k >= m needs every x_j <= -ln m,
/// 9.2 for m = 1e-4), so they differ by at most
/// e_k = 2 rel_k T_k + 2 UNDERFLOW (first order; rel_k < 1e-3). The device
/// may therefore see "T_k < m" wherever T_k - e_k < m (and m > 0: a
/// product of exps is never negative), and "T_k >= m" wherever
/// T_k + e_k >= m. It may stop at sample j if it could see >= at every
/// earlier sample and < at j, or keep far if it could see >= everywhere.
fn admissible_fars(samples: &[Sample], sigma: &[f32], far: f32, m: f32) -> Vec<f32> {
    let (mut out, mut t, mut rel) = (Vec::new(), 1.0f32, 0.0f64);
    for (s, &density) in samples.iter().zip(sigma) {
        let x = density * s.delta;
        t *= (-x).exp();
        rel += tolerance::transmittance_rel([f64::from(x)]);
        let e = 2.0 * rel * f64::from(t) + 2.0 * tolerance::UNDERFLOW;
        let (tk, mk) = (f64::from(t), f64::from(m));
        if m > 0.0 && tk - e < mk {
            // 0.5 delta is exact, so an fma contraction rounds the same.
            out.push(far.min(s.t + 0.5 * s.delta));
        }
        if tk + e < mk {
            return out;
        }
    }
    out.push(far);
    out
}

fn truncate_one(device: &dyn Device, m: f32) -> Result<Outcome, yamata::Error> {
    let label = format!("ray_march.truncate T<{m}");
    let mut rng = inputs::rng(&label);
    let n = 400usize;
    let (ranges, samples, sigma, rays) = truncate_inputs(&mut rng, n, m);
    let p = TruncateParams { n_rays: n as u32, min_transmittance: m };
    let k = TruncateRays::kernel(device, &Default::default())?;
    let b_ranges = TypedBuffer::from_slice(device, &ranges)?;
    let b_samples = TypedBuffer::from_slice(device, &samples)?;
    let b_sigma = TypedBuffer::from_slice(device, &sigma)?;
    let b_rays = TypedBuffer::from_slice(device, &rays)?;
    let mut rec = Recording::new();
    let bindings = TruncateRays { tr_ranges: &b_ranges, tr_samples: &b_samples, tr_sigma: &b_sigma, tr_rays: &b_rays };
    k.dispatch_items(&mut rec, device, &bindings, &p, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    let got = b_rays.read(device)?;
    let mut want = rays.clone();
    oracle::truncate_rays(&ranges, &samples, &sigma, &mut want, &p).map_err(oracle_error)?;

    // far: exact where the decision agrees; a ray whose device far differs
    // passes only if it is one of its admissible far values. Every other
    // field, and every field of the rays past n_rays, exact.
    let (mut got_v, mut want_v) = (Vec::new(), Vec::new());
    let (mut flipped, mut ambiguous, mut truncated, mut model_misses) = (0usize, 0usize, 0usize, 0usize);
    for r in 0..rays.len() {
        let (g, w) = (&got[r], &want[r]);
        let mut w_far = w.direction[3];
        if r < n {
            let range = ranges[r].first as usize..(ranges[r].first + ranges[r].count) as usize;
            let fars = admissible_fars(&samples[range.clone()], &sigma[range], rays[r].direction[3], m);
            ambiguous += usize::from(fars.len() > 1);
            // The oracle's own decision is admissible, or the model is wrong.
            model_misses += usize::from(!fars.contains(&w_far));
            truncated += usize::from(w_far != rays[r].direction[3]);
            if g.direction[3] != w_far && fars.contains(&g.direction[3]) {
                flipped += 1;
                w_far = g.direction[3];
            }
        }
        let fields = |ray: &Ray, far: f32| {
            let d = ray.direction;
            [ray.origin[0], ray.origin[1], ray.origin[2], ray.origin[3], d[0], d[1], d[2], far, ray.view[0], ray.view[1], ray.view[2], ray.view[3]]
        };
        got_v.extend(fields(g, g.direction[3]).map(f64::from));
        want_v.extend(fields(w, w_far).map(f64::from));
    }
    let mut cmp = Comparison::uniform(&got_v, &want_v, tolerance::EXACT);
    if model_misses > 0 {
        cmp.failures += model_misses;
        cmp.first_failure.get_or_insert(format!("{model_misses} rays: the oracle's far is not among the admissible ones"));
    }
    let n_samples: u32 = ranges[..n].iter().map(|g| g.count).sum();
    Ok(Outcome::new(label, cmp).with_note(format!(
        "{n} rays, {n_samples} samples, {truncated} truncated; {flipped} flips, allowed only on the {ambiguous} rays \
         with some T_k within 2 transmittance_rel (Vulkan exp) of m; far else exact (0.5 delta exact: fma-safe), other fields exact"
    )))
}

pub fn truncate(device: &dyn Device) -> CaseResult {
    [1e-4, 0.3, 0.0].into_iter().map(|m| truncate_one(device, m)).collect()
}


/// `reuse_sources`: 300 rays whose first march wrote 0 to 15 samples each
/// and whose second march wrote fewer (truncated), as many, or more (past
/// the first march's cap), as the occlusion pass does; some rays empty in
/// one march or both. Every source exactly; the sources after the last
/// written sample (poisoned) untouched.
pub fn reuse_sources(device: &dyn Device) -> CaseResult {
    let mut rng = inputs::rng("ray_march.reuse_sources");
    let n = 300usize;
    let (mut previous, mut ranges) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let (mut first1, mut first2) = (0u32, 0u32);
    for _ in 0..n {
        let c1 = rng.random_range(0..16u32);
        let c2 = match rng.random_range(0..3) {
            0 => rng.random_range(0..=c1),
            1 => c1,
            _ => c1 + rng.random_range(1..20u32),
        };
        previous.push(RayRange { first: first1, count: c1 });
        ranges.push(RayRange { first: first2, count: c2 });
        first1 += c1;
        first2 += c2;
    }
    let poison = 0xdead_beefu32;
    let total = first2 as usize;
    let mut want = vec![poison; total + 64];
    oracle::reuse_sources(&ranges, &previous, &mut want, n as u32).map_err(oracle_error)?;
    let k = ReuseSources::kernel(device, &Default::default())?;
    let b_ranges = TypedBuffer::from_slice(device, &ranges)?;
    let b_previous = TypedBuffer::from_slice(device, &previous)?;
    let b_sources = TypedBuffer::from_slice(device, &vec![poison; total + 64])?;
    let mut rec = Recording::new();
    let bindings = ReuseSources { rs_ranges: &b_ranges, rs_previous: &b_previous, rs_sources: &b_sources };
    k.dispatch_items(&mut rec, device, &bindings, &ReuseParams { n_rays: n as u32 }, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    let got = b_sources.read(device)?;
    let copied = want[..total].iter().filter(|&&s| s != u32::MAX).count();
    Ok(vec![Outcome::new("ray_march.reuse_sources", Comparison::uniform(&u32_to_f64(&got), &u32_to_f64(&want), tolerance::EXACT))
        .with_note(format!("{n} rays, {total} samples of the second march, {copied} with a source in the first ({first1} samples); exact"))])
}

// ---------------------------------------------------------------------------
// march_count_resume

/// `march_count_resume`, the occlusion pass's second count: a first march
/// on the device at most `cap` samples a ray, the far ends of a third of
/// the rays pulled in to one of their samples (t + delta / 2, as
/// `truncate_rays` does) and of a sixth to before their start, then the
/// resumed count of the truncated rays. Against the oracle's count of a
/// whole march (within one sample, as the march's counts), and exactly
/// against the device's own `march_count` of the same rays: the write pass
/// that follows marches the rays whole and must find as many samples.
fn resume_one(device: &dyn Device, label: &str, g: TestGrid, cone: f32, cap: u32) -> Result<Vec<Outcome>, yamata::Error> {
    let m = march_inputs_grid(&format!("resume {label}"), g, cone, 300, false);
    let mut rng = inputs::rng(&format!("ray_march.march resume {label}, truncation"));
    let first = MarchParams { max_samples: cap, ..m.p };
    let pass1 = run_march(device, &m.rays, &m.bits, &first)?;
    let mut rays = m.rays.clone();
    for (ray, [start, count]) in rays.iter_mut().zip(&pass1.ranges) {
        match rng.random_range(0..6) {
            0 | 1 if *count > 0 => {
                let s = pass1.samples[(start + rng.random_range(0..*count)) as usize];
                ray.direction[3] = ray.direction[3].min(s.t + 0.5 * s.delta);
            }
            2 => ray.direction[3] = ray.origin[3] - 1.0,
            _ => {}
        }
    }
    let previous: Vec<RayRange> = pass1.ranges.iter().map(|&[first, count]| RayRange { first, count }).collect();
    let want = oracle::march_count(&rays, &m.bits, &m.p).map_err(oracle_error)?;
    let n = rays.len();
    let b_rays = TypedBuffer::from_slice(device, &rays)?;
    let b_bits = TypedBuffer::from_slice(device, &m.bits)?;
    let b_previous = TypedBuffer::from_slice(device, &previous)?;
    let b_samples = TypedBuffer::from_slice(device, &pass1.samples)?;
    let b_resumed = TypedBuffer::from_slice(device, &vec![u32::MAX; n])?;
    let b_whole = TypedBuffer::from_slice(device, &vec![u32::MAX; n])?;
    let resume = MarchCountResume::kernel(device, &Default::default())?;
    let count = MarchCount::kernel(device, &Default::default())?;
    let mut rec = Recording::new();
    let bindings = MarchCountResume { march_rays: &b_rays, march_bits: &b_bits, mc_counts: &b_resumed, mr_previous: &b_previous, mr_samples: &b_samples };
    resume.dispatch_items(&mut rec, device, &bindings, &m.p, n as u64);
    count.dispatch_items(&mut rec, device, &MarchCount { march_rays: &b_rays, march_bits: &b_bits, mc_counts: &b_whole }, &m.p, n as u64);
    rec.submit(device, SubmitOptions::default())?;
    let (resumed, whole) = (b_resumed.read(device)?, b_whole.read(device)?);
    let mut vs_oracle = Comparison::uniform(&u32_to_f64(&resumed), &u32_to_f64(&want), 1.0);
    let n_flipped = resumed.iter().zip(&want).filter(|(a, b)| a != b).count();
    if n_flipped as f64 > MAX_FLIPPED * n as f64 {
        vs_oracle.failures += 1;
        vs_oracle.first_failure.get_or_insert(format!("{n_flipped} of {n} rays differ in count (> {MAX_FLIPPED})"));
    }
    let (mut cut, mut on) = (0, 0);
    for (w, g) in whole.iter().zip(&previous) {
        cut += usize::from(*w < g.count);
        on += usize::from(*w > g.count);
    }
    let name = format!("ray_march.march resume {label}");
    Ok(vec![
        Outcome::new(format!("{name} counts"), vs_oracle).with_note(format!(
            "{n} rays, first march at most {cap} a ray: {cut} cut within it, {on} marching on past it; {n_flipped} rays flipped against the oracle"
        )),
        Outcome::new(format!("{name} = march_count"), Comparison::uniform(&u32_to_f64(&resumed), &u32_to_f64(&whole), tolerance::EXACT))
            .with_note("the device's own whole march of the truncated rays; exact"),
    ])
}

pub fn resume(device: &dyn Device) -> CaseResult {
    let mut out = resume_one(device, "res32 mips cap6", TestGrid::sparse(32, 1), 0.0, 6)?;
    out.extend(resume_one(device, "res16 cone1/256 cap2", TestGrid { res: 16, cascades: 1, mips: 0, noise: 0.15 }, 1.0 / 256.0, 2)?);
    out.extend(resume_one(device, "res16 3 cascades mips cap24", TestGrid::sparse(16, 3), 1.0 / 64.0, 24)?);
    Ok(out)
}
