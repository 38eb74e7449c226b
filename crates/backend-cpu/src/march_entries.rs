//! The cpu device's `ray_march` and `occupancy` entry points
//! (`kernels/ray_march.wgsl`, `kernels/occupancy.wgsl`), computed by the
//! oracles [`yamata_reference::ray_march`] and [`yamata_reference::occupancy`] and stored in the
//! kernels' layouts.
//!
//! All of them are 1-D grid-stride loops (checked by the caller): their results
//! do not depend on `groups.x` nor on `WORKGROUP_SIZE`. `splat_max`'s atomic
//! max makes its result independent of the order of the samples.
//!
//! Checked before running: every index range the parameter block implies
//! against the buffers (for `generate_rays` that includes every camera and
//! pixel a ray can read: all `n_images` images when training, and in
//! masked training (mode 2) the `n_kept` ids, the pixels
//! `first_pixel ..` of `image` otherwise), and march parameters with which
//! the kernel could loop forever (a step that is not a positive finite
//! length). Checked when running, before anything is written: what depends
//! on buffer contents (`generate_rays`' kept ids, which must name pixels of
//! the images; `splat_max`'s cells; `march_write`'s offsets, which
//! must not make two rays write one slot; a march that stalls in f32;
//! `truncate_rays`' sample ranges, which must lie inside the samples and
//! densities, and `march_count_resume`'s first-march ranges, inside its
//! samples).
//!
//! On the cores: `march_count`, `march_count_resume` and `march_write`,
//! one ray per item in fixed chunks (each ray's march is its own; the
//! oracle's results exactly). The other entries are cheap next to the
//! network and stay sequential.

use yamata_compute::{Error, Result};

use crate::entries::{params_of, Entry};
use crate::memory::Bindings;
use crate::parallel::{self, ROWS_PER_TASK};
use yamata_kernels as declared;
use yamata_kernels::occupancy::GridParams;
use yamata_kernels::ray_march::{Camera, MarchParams, Ray, RayGenParams, ReuseParams, TruncateParams};
use yamata_kernels::volume_render::{RayRange, Sample};
use yamata_reference::occupancy;
use yamata_reference::ray_march::{self, MarchWritten};

/// A decoded, checked dispatch of one of these entries.
#[derive(Clone, Copy, Debug)]
pub(crate) enum MarchPlan {
    GenerateRays(RayGenParams),
    MarchCount(MarchParams),
    MarchCountResume(MarchParams),
    MarchWrite(MarchParams),
    PackSamples(usize),
    UnpackGrads(usize),
    TruncateRays(TruncateParams),
    ReuseSources(ReuseParams),
    SampleCells(GridParams),
    SplatMax(GridParams),
    Decay(GridParams),
    Bitfield(GridParams),
    BitfieldPool(GridParams),
    BitfieldMip(GridParams),
}

/// Cascades a march or grid may have (`2^-(K-1)` stays a normal f32 far
/// beyond this; instant-ngp has at most 8).
const MAX_CASCADES: u32 = 16;

/// Decode and check one dispatch: `fits(slot, need, what)` checks that
/// binding `slot` has `need` elements; `bad` makes a launch error.
pub(crate) fn plan(
    entry: Entry,
    params: &[u8],
    fits: &dyn Fn(usize, u64, &str) -> Result<()>,
    bad: &dyn Fn(String) -> Error,
) -> Result<MarchPlan> {
    let u32_index = |need: u64, what: &str| -> Result<()> {
        if need > u64::from(u32::MAX) + 1 {
            return Err(bad(format!("{what}: index {} overflows the kernel's u32", need - 1)));
        }
        Ok(())
    };
    match entry {
        Entry::GenerateRays => {
            let p = params_of::<declared::ray_march::GenerateRays>(params, bad)?;
            let n = u64::from(p.n_rays);
            fits(2, n, "n_rays")?;
            fits(3, 3 * n, "3 target floats per ray")?;
            fits(4, 3 * n, "3 background floats per ray")?;
            if n > 0 {
                if p.width == 0 {
                    return Err(bad("RayGenParams.width 0: the kernel divides by it".into()));
                }
                let area = u64::from(p.width) * u64::from(p.height);
                u32_index(area, "RayGenParams.width x height")?;
                if p.mode == 0 || p.mode == 2 {
                    if p.n_images == 0 || area == 0 {
                        return Err(bad(format!(
                            "training rays (mode {}) draw among n_images {} and width x height {area}: both must be > 0",
                            p.mode, p.n_images
                        )));
                    }
                    let images = u64::from(p.n_images);
                    fits(0, images, "a camera per image (n_images)")?;
                    u32_index(images * area, "n_images x width x height pixels")?;
                    fits(1, images * area, "n_images x width x height pixels")?;
                    if p.mode == 2 {
                        // The ids themselves are checked when running.
                        if p.n_kept == 0 {
                            return Err(bad("masked training rays (mode 2) draw modulo n_kept 0".into()));
                        }
                        fits(5, u64::from(p.n_kept), "n_kept kept pixel ids")?;
                    }
                } else {
                    let end = u64::from(p.first_pixel) + n;
                    if end > area {
                        return Err(bad(format!(
                            "pixels {}..{end} of image {}: the image has {}x{} pixels",
                            p.first_pixel, p.image, p.width, p.height
                        )));
                    }
                    fits(0, u64::from(p.image) + 1, "the camera of `image`")?;
                    let last = u64::from(p.image) * area + end;
                    u32_index(last, "the pixels of `image`")?;
                    fits(1, last, "the pixels first_pixel.. of `image`")?;
                }
            }
            Ok(MarchPlan::GenerateRays(p))
        }
        Entry::MarchCount | Entry::MarchCountResume | Entry::MarchWrite => {
            let p = params_of::<declared::ray_march::MarchCount>(params, bad)?;
            // A non-positive or non-finite step can keep a GPU in the loop forever.
            if !(p.min_step > 0.0 && p.min_step.is_finite() && p.max_step >= p.min_step && p.max_step.is_finite()) {
                return Err(bad(format!(
                    "MarchParams min_step {} / max_step {}: need finite 0 < min_step <= max_step",
                    p.min_step, p.max_step
                )));
            }
            if !(p.cone_angle >= 0.0 && p.cone_angle.is_finite()) {
                return Err(bad(format!("MarchParams.cone_angle {}: need a finite angle >= 0", p.cone_angle)));
            }
            let n = u64::from(p.n_rays);
            fits(0, n, "n_rays")?;
            if p.cascades > MAX_CASCADES {
                return Err(bad(format!("MarchParams.cascades {}: at most {MAX_CASCADES}", p.cascades)));
            }
            if p.grid_res > 0 {
                let words = ray_march::grid_words(p.grid_res, p.cascades).ok_or_else(|| {
                    bad(format!(
                        "MarchParams.grid_res {} x {} cascades: the cells overflow the kernel's u32 index",
                        p.grid_res, p.cascades
                    ))
                })?;
                fits(1, words as u64, "one bit per occupancy cell (cascades x grid_res^3)")?;
                if p.mips > ray_march::mips_for(p.grid_res) {
                    return Err(bad(format!(
                        "MarchParams.mips {}: a {}^3 grid has at most {} mip levels",
                        p.mips,
                        p.grid_res,
                        ray_march::mips_for(p.grid_res)
                    )));
                }
                if let Some(words) = ray_march::bitfield_words(p.grid_res, p.cascades, p.mips) {
                    fits(1, words as u64, "the occupancy cells and their mip levels")?;
                }
            }
            if entry == Entry::MarchCount {
                fits(2, n, "n_rays")?;
                return Ok(MarchPlan::MarchCount(p));
            }
            if entry == Entry::MarchCountResume {
                fits(2, n, "n_rays")?;
                fits(3, n, "n_rays previous ranges")?;
                // The previous ranges are buffer contents: checked by the
                // oracle when running, before any count is written.
                return Ok(MarchPlan::MarchCountResume(p));
            }
            fits(2, n, "n_rays")?;
            fits(3, n, "n_rays")?;
            if n > 0 {
                let cap = u64::from(p.capacity);
                fits(4, 3 * cap, "3 position floats per sample (capacity)")?;
                fits(5, 3 * cap, "3 direction floats per sample (capacity)")?;
                fits(6, cap, "capacity")?;
            }
            Ok(MarchPlan::MarchWrite(p))
        }
        Entry::PackSamples | Entry::UnpackGrads => {
            let p = params_of::<declared::ray_march::PackSamples>(params, bad)?;
            let n = u64::from(p.n);
            if entry == Entry::PackSamples {
                fits(0, n, "n sigmas")?;
                fits(1, 3 * n, "3 rgb floats per sample")?;
                fits(2, n, "n samples")?;
                Ok(MarchPlan::PackSamples(p.n as usize))
            } else {
                fits(0, n, "n gradients")?;
                fits(1, n, "n dL/dsigma")?;
                fits(2, 3 * n, "3 dL/drgb floats per sample")?;
                Ok(MarchPlan::UnpackGrads(p.n as usize))
            }
        }
        Entry::TruncateRays => {
            let p = params_of::<declared::ray_march::TruncateRays>(params, bad)?;
            let n = u64::from(p.n_rays);
            fits(0, n, "n_rays ranges")?;
            fits(3, n, "n_rays")?;
            // The sample ranges are buffer contents: checked by the oracle
            // when running, before any ray is written.
            Ok(MarchPlan::TruncateRays(p))
        }
        Entry::ReuseSources => {
            let p = params_of::<declared::ray_march::ReuseSources>(params, bad)?;
            let n = u64::from(p.n_rays);
            fits(0, n, "n_rays ranges")?;
            fits(1, n, "n_rays previous ranges")?;
            // The ranges are buffer contents: checked by the oracle when
            // running, before any source is written.
            Ok(MarchPlan::ReuseSources(p))
        }
        Entry::SampleCells | Entry::SplatMax | Entry::Decay | Entry::Bitfield | Entry::BitfieldPool | Entry::BitfieldMip => {
            let p = params_of::<declared::occupancy::SampleCells>(params, bad)?;
            let n = u64::from(p.n);
            if p.cascades > MAX_CASCADES {
                return Err(bad(format!("GridParams.cascades {}: at most {MAX_CASCADES}", p.cascades)));
            }
            let cells = || {
                occupancy::total_cells(&p).ok_or_else(|| {
                    bad(format!("GridParams.res {} x {} cascades: the cells overflow the kernel's u32", p.res, p.cascades))
                })
            };
            Ok(match entry {
                Entry::SampleCells => {
                    let cells = cells()?;
                    if cells == 0 && n > 0 {
                        return Err(bad("GridParams.res 0: the kernel draws cells modulo cascades x res^3".into()));
                    }
                    fits(1, n, "n cells")?;
                    fits(2, 3 * n, "3 position floats per sample")?;
                    if p.sequential != 1 && p.n > p.n_uniform {
                        fits(0, u64::from(cells).div_ceil(32), "one bit per cell (cascades x res^3) for the rejection sampling")?;
                    }
                    MarchPlan::SampleCells(p)
                }
                Entry::SplatMax => {
                    fits(0, n, "n cells")?;
                    fits(1, n, "n sigmas")?;
                    MarchPlan::SplatMax(p)
                }
                Entry::Decay => {
                    fits(0, n, "n cells")?;
                    fits(1, n, "n cells")?;
                    MarchPlan::Decay(p)
                }
                Entry::BitfieldPool => {
                    cells()?;
                    // The level, res and n: the oracle's own check.
                    let words = (u64::from(p.level) + 1) * u64::from(occupancy::n_cells(p.res).unwrap_or(0) / 32);
                    occupancy::check_pool(usize::MAX, &p).map_err(bad)?;
                    fits(0, words, "the bits of cascades 0 ..= level")?;
                    MarchPlan::BitfieldPool(p)
                }
                Entry::BitfieldMip => {
                    cells()?;
                    // The level, res and n: the oracle's own check.
                    occupancy::check_mip(usize::MAX, &p).map_err(bad)?;
                    let words = ray_march::bitfield_words(p.res, p.cascades, p.level)
                        .ok_or_else(|| bad(format!("GridParams.res {}: the cells overflow the kernel's u32", p.res)))?;
                    fits(0, words as u64, "the bits of the cells and mip levels 1 ..= level")?;
                    MarchPlan::BitfieldMip(p)
                }
                _ => {
                    let cells = cells()?;
                    u32_index(32 * n, "32 cells per word")?;
                    fits(0, (32 * n).min(u64::from(cells)), "the grid's cells below 32 n")?;
                    fits(1, 1, "the grid's sum")?;
                    fits(2, n, "n words")?;
                    MarchPlan::Bitfield(p)
                }
            })
        }
        _ => Err(bad(format!("{entry:?} is not a ray_march or occupancy entry"))),
    }
}

impl MarchPlan {
    pub(crate) fn run(self, kernel: &str, mut b: Bindings<'_>) -> Result<()> {
        let invalid = |reason: String| Error::InvalidLaunch { kernel: kernel.into(), reason };
        let short = |what: &str| invalid(format!("{what}: buffer too short"));
        match self {
            MarchPlan::GenerateRays(p) => {
                let n = p.n_rays as usize;
                let kept = b.read::<u32>(5)?;
                if p.mode == 2 {
                    // Every id a ray could draw must name a pixel of the
                    // n_images images (the plan checked they are bound).
                    let pixels = u64::from(p.n_images) * u64::from(p.width) * u64::from(p.height);
                    let ids = kept.get(..p.n_kept as usize).ok_or_else(|| short("kept ids"))?;
                    if let Some((i, &id)) = ids.iter().enumerate().find(|(_, &id)| u64::from(id) >= pixels) {
                        return Err(invalid(format!("kept id {i} is pixel word {id}, beyond the n_images x width x height = {pixels} pixels")));
                    }
                }
                let g = ray_march::generate_rays_kept(b.read::<Camera>(0)?, b.read::<u32>(1)?, kept, &p).map_err(invalid)?;
                b.write::<Ray>(2)?.get_mut(..n).ok_or_else(|| short("rays"))?.copy_from_slice(&g.rays);
                b.write::<f32>(3)?.get_mut(..3 * n).ok_or_else(|| short("targets"))?.copy_from_slice(&g.targets);
                b.write::<f32>(4)?.get_mut(..3 * n).ok_or_else(|| short("backgrounds"))?.copy_from_slice(&g.background);
            }
            MarchPlan::MarchCount(p) => {
                let (rays, bits) = (b.read::<Ray>(0)?, b.read::<u32>(1)?);
                ray_march::check_march(rays, bits, &p).map_err(invalid)?;
                let counts = parallel::first_error(parallel::map_items(p.n_rays as usize, ROWS_PER_TASK, |r| {
                    ray_march::count_ray(&rays[r], r as u32, bits, &p)
                }))
                .map_err(invalid)?;
                b.write::<u32>(2)?.get_mut(..counts.len()).ok_or_else(|| short("counts"))?.copy_from_slice(&counts);
            }
            MarchPlan::MarchCountResume(p) => {
                let (rays, bits) = (b.read::<Ray>(0)?, b.read::<u32>(1)?);
                let (previous, samples) = (b.read::<RayRange>(3)?, b.read::<Sample>(4)?);
                ray_march::check_resume(rays, bits, previous, samples, &p).map_err(invalid)?;
                let counts = parallel::first_error(parallel::map_items(p.n_rays as usize, ROWS_PER_TASK, |r| {
                    ray_march::count_ray_resume(&rays[r], r as u32, bits, previous[r], samples, &p)
                }))
                .map_err(invalid)?;
                b.write::<u32>(2)?.get_mut(..counts.len()).ok_or_else(|| short("counts"))?.copy_from_slice(&counts);
            }
            MarchPlan::MarchWrite(p) => {
                let (rays, bits, offsets) = (b.read::<Ray>(0)?, b.read::<u32>(1)?, b.read::<u32>(2)?);
                let w = march_write(rays, bits, offsets, &p).map_err(invalid)?;
                b.write::<RayRange>(3)?.get_mut(..w.ranges.len()).ok_or_else(|| short("ranges"))?.copy_from_slice(&w.ranges);
                let positions = b.write::<f32>(4)?;
                let directions = b.write::<f32>(5)?;
                let samples = b.write::<Sample>(6)?;
                // Every slot is below the capacity, which `plan` checked.
                for (slot, s) in w.slots() {
                    positions.get_mut(3 * slot..3 * slot + 3).ok_or_else(|| short("positions"))?.copy_from_slice(&s.position);
                    directions.get_mut(3 * slot..3 * slot + 3).ok_or_else(|| short("directions"))?.copy_from_slice(&s.direction);
                    *samples.get_mut(slot).ok_or_else(|| short("samples"))? = MarchWritten::sample(s);
                }
            }
            MarchPlan::PackSamples(n) => {
                let sigma = b.read::<f32>(0)?;
                let rgb = b.read::<f32>(1)?;
                let samples = b.write::<Sample>(2)?.get_mut(..n).ok_or_else(|| short("samples"))?;
                let packed = ray_march::pack_samples(sigma, rgb, samples).map_err(invalid)?;
                samples.copy_from_slice(&packed);
            }
            MarchPlan::UnpackGrads(n) => {
                let grads = b.read::<[f32; 4]>(0)?.get(..n).ok_or_else(|| short("gradients"))?;
                let (d_sigma, d_rgb) = ray_march::unpack_grads(grads);
                b.write::<f32>(1)?.get_mut(..n).ok_or_else(|| short("dL/dsigma"))?.copy_from_slice(&d_sigma);
                b.write::<f32>(2)?.get_mut(..3 * n).ok_or_else(|| short("dL/drgb"))?.copy_from_slice(&d_rgb);
            }
            MarchPlan::TruncateRays(p) => {
                let (ranges, samples, sigma) = (b.read::<RayRange>(0)?, b.read::<Sample>(1)?, b.read::<f32>(2)?);
                ray_march::truncate_rays(ranges, samples, sigma, b.write::<Ray>(3)?, &p).map_err(invalid)?;
            }
            MarchPlan::ReuseSources(p) => {
                let (ranges, previous) = (b.read::<RayRange>(0)?, b.read::<RayRange>(1)?);
                ray_march::reuse_sources(ranges, previous, b.write::<u32>(2)?, p.n_rays).map_err(invalid)?;
            }
            MarchPlan::SampleCells(p) => {
                let n = p.n as usize;
                let (cells, positions) = occupancy::sample_cells(b.read::<u32>(0)?, &p).map_err(invalid)?;
                b.write::<u32>(1)?.get_mut(..n).ok_or_else(|| short("cells"))?.copy_from_slice(&cells);
                b.write::<f32>(2)?.get_mut(..3 * n).ok_or_else(|| short("positions"))?.copy_from_slice(&positions);
            }
            MarchPlan::SplatMax(p) => {
                occupancy::splat_max(b.read::<u32>(0)?, b.read::<f32>(1)?, b.write::<u32>(2)?, &p).map_err(invalid)?;
            }
            MarchPlan::Decay(p) => {
                let tmp = b.write::<u32>(0)?;
                occupancy::decay(tmp, b.write::<f32>(1)?, &p).map_err(invalid)?;
            }
            MarchPlan::Bitfield(p) => {
                let sum = *b.read::<f32>(1)?.first().ok_or_else(|| short("sum"))?;
                let words = occupancy::bitfield(b.read::<f32>(0)?, sum, &p).map_err(invalid)?;
                b.write::<u32>(2)?.get_mut(..words.len()).ok_or_else(|| short("bitfield"))?.copy_from_slice(&words);
            }
            MarchPlan::BitfieldPool(p) => {
                occupancy::bitfield_pool(b.write::<u32>(0)?, &p).map_err(invalid)?;
            }
            MarchPlan::BitfieldMip(p) => {
                occupancy::bitfield_mip(b.write::<u32>(0)?, &p).map_err(invalid)?;
            }
        }
        Ok(())
    }
}

/// [`ray_march::march_write`] with the rays marched over the cores (each
/// ray's samples are its own; gathered in ray order, the same result).
fn march_write(rays: &[Ray], bits: &[u32], offsets: &[u32], p: &MarchParams) -> std::result::Result<MarchWritten, String> {
    ray_march::check_write(rays, bits, offsets, p)?;
    ray_march::gather_written(parallel::first_error(parallel::map_items(p.n_rays as usize, ROWS_PER_TASK, |r| {
        ray_march::write_ray(&rays[r], r as u32, bits, p, offsets[r])
    }))?)
}

#[cfg(test)]
mod tests {
    use yamata_compute::{Recording, Specialization, SubmitOptions, TypedBuffer};
    use yamata_kernels::occupancy::{Bitfield, Decay, SampleCells, SplatMax};
    use yamata_kernels::ray_march::{
        CountParams, GenerateRays, MarchCount, MarchWrite, PackSamples, TruncateRays, UnpackGrads,
    };
    use yamata_kernels::{ArrayView, Bindings, EntryPoint, TypedKernel};

    use super::*;
    use yamata_reference::ray_march::pcg;
    use crate::CpuDevice;

    fn kernel<E: EntryPoint>(d: &CpuDevice) -> TypedKernel<E> {
        E::kernel(d, &Specialization::new()).unwrap()
    }

    fn up<T: bytemuck::Pod>(d: &CpuDevice, data: &[T]) -> TypedBuffer<T> {
        TypedBuffer::from_slice(d, data).unwrap()
    }

    /// One dispatch over 3 workgroups, in its own submission.
    fn run<'a, B: Bindings<'a>>(
        d: &CpuDevice,
        k: &'a TypedKernel<B::Entry>,
        bindings: &B,
        params: &<B::Entry as EntryPoint>::Params,
    ) -> Result<()> {
        let mut rec = Recording::new();
        k.dispatch(&mut rec, bindings, params, [3, 1, 1]);
        rec.submit(d, SubmitOptions::default()).map(|_| ())
    }

    fn march_params(n_rays: u32, capacity: u32) -> MarchParams {
        MarchParams {
            n_rays,
            max_samples: 64,
            capacity,
            grid_res: 8,
            aabb_max_x: 1.0,
            aabb_max_y: 1.0,
            aabb_max_z: 1.0,
            min_step: 1.0 / 32.0,
            max_step: 0.1,
            cone_angle: 0.02,
            jitter: 1,
            seed: 9,
            ..Default::default()
        }
    }

    fn rays(n: u32) -> Vec<Ray> {
        (0..n)
            .map(|i| {
                let a = 0.7 * i as f32;
                let d = [0.6 * a.cos(), 0.6 * a.sin(), -0.8];
                Ray { origin: [0.5, 0.5, 1.2, 0.0], direction: [d[0], d[1], d[2], 10.0], view: [d[0], d[1], d[2], 0.0] }
            })
            .collect()
    }

    #[test]
    fn the_march_passes_store_the_oracle_and_nothing_past_the_capacity() {
        let d = crate::device();
        let (count_k, write_k) = (kernel::<MarchCount>(&d), kernel::<MarchWrite>(&d));
        let bits: Vec<u32> = (0..16).map(|i| pcg(i) | pcg(i + 7)).collect();
        let rays = rays(12);
        let mut p = march_params(12, 1 << 12);
        let (ray_buf, bit_buf) = (up(&d, &rays), up(&d, &bits));
        let counts = TypedBuffer::<u32>::zeroed(&d, 12).unwrap();
        run(&d, &count_k, &MarchCount { march_rays: &ray_buf, march_bits: &bit_buf, mc_counts: &counts }, &p).unwrap();
        let counts = counts.read(&d).unwrap();
        assert_eq!(counts, ray_march::march_count(&rays, &bits, &p).unwrap());
        let offsets: Vec<u32> = counts.iter().scan(0, |s, &c| Some(std::mem::replace(s, *s + c))).collect();
        // Cut ray 4 short; sentinels show what is written.
        p.capacity = offsets[4] + 1;
        let cap = p.capacity as usize;
        let sentinel = Sample { sigma: -1.0, ..Default::default() };
        let outs = (
            up(&d, &[RayRange { first: 77, count: 77 }; 12]),
            up(&d, &vec![-1.0f32; 3 * cap]),
            up(&d, &vec![-1.0f32; 3 * cap]),
            up(&d, &vec![sentinel; cap]),
        );
        let off_buf = up(&d, &offsets);
        let bufs = MarchWrite {
            march_rays: &ray_buf,
            march_bits: &bit_buf,
            mw_offsets: &off_buf,
            mw_ranges: &outs.0,
            mw_positions: &outs.1,
            mw_directions: &outs.2,
            mw_samples: &outs.3,
        };
        run(&d, &write_k, &bufs, &p).unwrap();
        let w = ray_march::march_write(&rays, &bits, &offsets, &p).unwrap();
        assert_eq!(outs.0.read(&d).unwrap(), w.ranges);
        assert_eq!(w.ranges[4].count, 1);
        let (pos, dir, samples) = (outs.1.read(&d).unwrap(), outs.2.read(&d).unwrap(), outs.3.read(&d).unwrap());
        assert_eq!(w.slots().count(), cap);
        for (slot, s) in w.slots() {
            assert_eq!(pos[3 * slot..3 * slot + 3], s.position);
            assert_eq!(dir[3 * slot..3 * slot + 3], s.direction);
            assert_eq!(samples[slot], MarchWritten::sample(s));
        }
        // A buffer shorter than the capacity, or a step that cannot advance, is refused.
        let small = up(&d, &vec![sentinel; cap - 1]);
        let short = MarchWrite { mw_samples: &small, ..bufs };
        assert!(matches!(run(&d, &write_k, &short, &p), Err(Error::InvalidLaunch { .. })));
        let still = MarchParams { min_step: 0.0, ..p };
        assert!(matches!(run(&d, &write_k, &bufs, &still), Err(Error::InvalidLaunch { .. })));
    }

    #[test]
    fn generate_rays_checks_every_pixel_a_ray_can_read() {
        let d = crate::device();
        let k = kernel::<GenerateRays>(&d);
        let id = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let cams = [Camera { c2w: id, intrinsics: [4.0, 4.0, 2.0, 2.0], distortion: [0.05, 0.0, 0.0, 0.0], lens: [0; 4] }; 2];
        let pixels: Vec<u32> = (0..32).map(pcg).collect();
        let p = RayGenParams { n_rays: 40, n_images: 2, width: 4, height: 4, seed: 1, bg_mode: 1, far: 4.0, ..Default::default() };
        let (rays, targets, bg) = (
            TypedBuffer::<Ray>::zeroed(&d, 40).unwrap(),
            TypedBuffer::<f32>::zeroed(&d, 120).unwrap(),
            TypedBuffer::<f32>::zeroed(&d, 120).unwrap(),
        );
        let (cam_buf, pix_buf) = (up(&d, &cams), up(&d, &pixels));
        let no_kept = up(&d, &[0u32]);
        let bufs = GenerateRays {
            gen_cameras: &cam_buf,
            gen_pixels: &pix_buf,
            gen_rays: &rays,
            gen_targets: &targets,
            gen_background: &bg,
            gen_kept: &no_kept,
        };
        run(&d, &k, &bufs, &p).unwrap();
        let g = ray_march::generate_rays(&cams, &pixels, &p).unwrap();
        assert_eq!(rays.read(&d).unwrap(), g.rays);
        assert_eq!(targets.read(&d).unwrap(), g.targets);
        assert_eq!(bg.read(&d).unwrap(), g.background);
        // Three images need 48 pixels, even if no ray happened to draw the third.
        let three = RayGenParams { n_images: 3, ..p };
        let cams3 = up(&d, &[cams[0]; 3]);
        let bufs3 = GenerateRays { gen_cameras: &cams3, ..bufs };
        assert!(matches!(run(&d, &k, &bufs3, &three), Err(Error::InvalidLaunch { .. })));
        // An image's pixels past its end.
        let image = RayGenParams { n_rays: 10, mode: 1, image: 1, first_pixel: 7, ..p };
        assert!(matches!(run(&d, &k, &bufs, &image), Err(Error::InvalidLaunch { .. })));
        // Masked training: the oracle's rays, only kept pixels; n_kept past
        // the list, and an id past the images even if no ray drew it, refused.
        let kept_ids = [1u32, 5, 16 + 3, 16 + 9];
        let kept = up(&d, &kept_ids);
        let masked = RayGenParams { mode: 2, n_kept: 4, ..p };
        let bufs_kept = GenerateRays { gen_kept: &kept, ..bufs };
        run(&d, &k, &bufs_kept, &masked).unwrap();
        let g = ray_march::generate_rays_kept(&cams, &pixels, &kept_ids, &masked).unwrap();
        assert!(g.sources.iter().all(|&(i, px)| kept_ids.contains(&(16 * i + px))));
        assert_eq!(rays.read(&d).unwrap(), g.rays);
        assert_eq!(targets.read(&d).unwrap(), g.targets);
        assert!(matches!(run(&d, &k, &bufs_kept, &RayGenParams { n_kept: 5, ..masked }), Err(Error::InvalidLaunch { .. })));
        assert!(matches!(run(&d, &k, &bufs_kept, &RayGenParams { n_kept: 0, ..masked }), Err(Error::InvalidLaunch { .. })));
        let beyond = up(&d, &[1u32, 5, 19, 32]);
        let bufs_beyond = GenerateRays { gen_kept: &beyond, ..bufs };
        assert!(matches!(run(&d, &k, &bufs_beyond, &masked), Err(Error::InvalidLaunch { .. })));
    }

    #[test]
    fn an_occupancy_update_stores_the_oracle() {
        let d = crate::device();
        let res = 4u32;
        let grid_p = |n: u32| GridParams { n, res, n_uniform: 20, seed: 3, decay: 0.9, threshold: 0.5, step_size: 0.25, ..Default::default() };
        let bits = up(&d, &[0x0f0f_0f0fu32, 0xff00_0000]);
        let cells = TypedBuffer::<u32>::zeroed(&d, 40).unwrap();
        let positions = TypedBuffer::<f32>::zeroed(&d, 120).unwrap();
        let sample_k = kernel::<SampleCells>(&d);
        run(&d, &sample_k, &SampleCells { sc_bits: &bits, sc_cells: &cells, sc_positions: &positions }, &grid_p(40)).unwrap();
        let (want_cells, want_pos) = occupancy::sample_cells(&bits.read(&d).unwrap(), &grid_p(40)).unwrap();
        assert_eq!(cells.read(&d).unwrap(), want_cells);
        assert_eq!(positions.read(&d).unwrap(), want_pos);

        let sigma: Vec<f32> = (0..40).map(|i| if i == 5 { f32::NAN } else { i as f32 * 0.3 }).collect();
        let sigma_buf = up(&d, &sigma);
        let tmp = TypedBuffer::<u32>::zeroed(&d, 64).unwrap();
        let splat_k = kernel::<SplatMax>(&d);
        run(&d, &splat_k, &SplatMax { sm_cells: &cells, sm_sigma: &sigma_buf, sm_tmp: &tmp }, &grid_p(40)).unwrap();
        let mut want_tmp = vec![0u32; 64];
        occupancy::splat_max(&want_cells, &sigma, &mut want_tmp, &grid_p(40)).unwrap();
        assert_eq!(tmp.read(&d).unwrap(), want_tmp);

        let grid0: Vec<f32> = (0..64).map(|c| (c % 7) as f32 * 0.2).collect();
        let grid = up(&d, &grid0);
        run(&d, &kernel::<Decay>(&d), &Decay { dc_tmp: &tmp, dc_grid: &grid }, &grid_p(64)).unwrap();
        let mut want_grid = grid0.clone();
        occupancy::decay(&mut want_tmp, &mut want_grid, &grid_p(64)).unwrap();
        assert_eq!(grid.read(&d).unwrap(), want_grid);
        assert_eq!(tmp.read(&d).unwrap(), vec![0; 64]);

        let sum: f32 = want_grid.iter().sum();
        let (sum_buf, out) = (up(&d, &[sum]), TypedBuffer::<u32>::zeroed(&d, 2).unwrap());
        run(&d, &kernel::<Bitfield>(&d), &Bitfield { bf_grid: &grid, bf_sum: &sum_buf, bf_bits: &out }, &grid_p(2)).unwrap();
        assert_eq!(out.read(&d).unwrap(), occupancy::bitfield(&want_grid, sum, &grid_p(2)).unwrap());

        // A cell beyond the grid: refused, nothing written.
        let bad_cells = up(&d, &[3u32, 64]);
        let err = run(&d, &splat_k, &SplatMax { sm_cells: &bad_cells, sm_sigma: &sigma_buf, sm_tmp: &tmp }, &grid_p(2));
        assert!(matches!(err, Err(Error::InvalidLaunch { .. })));
        assert_eq!(tmp.read(&d).unwrap(), vec![0; 64]);
    }

    #[test]
    fn pack_and_unpack_through_the_device() {
        let d = crate::device();
        let samples = up(&d, &[Sample { delta: 0.5, t: 1.5, ..Default::default() }; 3]);
        let (sigma, rgb) = (up(&d, &[1.0f32, 2.0, 3.0]), up(&d, &(0..9).map(|i| i as f32).collect::<Vec<_>>()));
        let n = CountParams { n: 2 };
        run(&d, &kernel::<PackSamples>(&d), &PackSamples { ps_sigma: &sigma, ps_rgb: &rgb, ps_samples: &samples }, &n).unwrap();
        let got = samples.read(&d).unwrap();
        assert_eq!(got[1], Sample { sigma: 2.0, r: 3.0, g: 4.0, b: 5.0, delta: 0.5, t: 1.5 });
        assert_eq!(got[2], Sample { delta: 0.5, t: 1.5, ..Default::default() });
        let grads = up(&d, &[[1.0f32, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]);
        let (ds, dc) = (TypedBuffer::<f32>::zeroed(&d, 2).unwrap(), TypedBuffer::<f32>::zeroed(&d, 6).unwrap());
        // Each row is a `SampleGrad` (d sigma, d rgb).
        let rows = ArrayView::reinterpret(&grads).unwrap();
        run(&d, &kernel::<UnpackGrads>(&d), &UnpackGrads { ug_grads: rows, ug_d_sigma: &ds, ug_d_rgb: &dc }, &n).unwrap();
        assert_eq!(ds.read(&d).unwrap(), [1.0, 5.0]);
        assert_eq!(dc.read(&d).unwrap(), [2.0, 3.0, 4.0, 6.0, 7.0, 8.0]);
    }

    #[test]
    fn truncate_rays_stores_the_oracle_and_refuses_a_range_past_the_samples() {
        let d = crate::device();
        let k = kernel::<TruncateRays>(&d);
        let samples: Vec<Sample> = (0..12).map(|i| Sample { delta: 0.1, t: 0.5 + 0.1 * i as f32, ..Default::default() }).collect();
        let sigma: Vec<f32> = (0..12).map(|i| if i == 7 { 1e4 } else { 0.5 * i as f32 }).collect();
        let ranges = [RayRange { first: 0, count: 4 }, RayRange { first: 4, count: 8 }, RayRange { first: 2, count: 0 }, RayRange { first: 0, count: 12 }];
        let rays0 = rays(4);
        let p = TruncateParams { n_rays: 3, min_transmittance: 1e-3 };
        let (r_buf, s_buf, g_buf, ray_buf) = (up(&d, &ranges), up(&d, &samples), up(&d, &sigma), up(&d, &rays0));
        let bufs = TruncateRays { tr_ranges: &r_buf, tr_samples: &s_buf, tr_sigma: &g_buf, tr_rays: &ray_buf };
        run(&d, &k, &bufs, &p).unwrap();
        let mut want = rays0.clone();
        ray_march::truncate_rays(&ranges, &samples, &sigma, &mut want, &p).unwrap();
        let got = ray_buf.read(&d).unwrap();
        assert_eq!(got, want);
        // Ray 1 stops at its opaque sample 7 (t = 1.2); ray 3 is past n_rays.
        assert_eq!(got[1].direction[3], samples[7].t + 0.05);
        assert_eq!(got[3], rays0[3]);
        // A range past the samples: refused before any ray is written.
        let bad = up(&d, &[ranges[1], RayRange { first: 10, count: 3 }]);
        let fresh = up(&d, &rays0);
        let bufs = TruncateRays { tr_ranges: &bad, tr_rays: &fresh, ..bufs };
        let two = TruncateParams { n_rays: 2, ..p };
        assert!(matches!(run(&d, &k, &bufs, &two), Err(Error::InvalidLaunch { .. })));
        assert_eq!(fresh.read(&d).unwrap(), rays0);
        // More rays than ranges: refused by the plan.
        let many = TruncateParams { n_rays: 5, ..p };
        assert!(matches!(run(&d, &k, &bufs, &many), Err(Error::InvalidLaunch { .. })));
    }
}
