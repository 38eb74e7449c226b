//! `march_count` / `march_write` / `pack_samples` / `unpack_grads` of
//! `kernels/ray_march.wgsl`: the occupancy-grid march and the stream
//! compaction that hands only the surviving samples to the network
//! (instant-ngp appendix E.1). Count pass -> exclusive scan of the counts
//! (`kernels::ops::scan`) -> the host reads the total (4 bytes) and sizes
//! the network's batch -> write pass at the scanned offsets.

use yamata_compute::{Buffer, Device, Error, Recording, Result, Specialization, TypedBuffer};
use yamata_kernels::ops::scan::ExclusiveScan;
use yamata_kernels::ray_march::{MarchCount, MarchCountResume, MarchWrite, PackSamples, ReuseParams, ReuseSources, TruncateRays, UnpackGrads};
use yamata_kernels::volume_render::{RayRange, SampleGrad};
use yamata_kernels::{ArrayView, EntryPoint, TypedKernel};

use super::{CountParams, MarchParams, Ray, SceneBox, TruncateParams};
use crate::render::Sample;

/// How rays are marched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarchSettings {
    pub scene: SceneBox,
    /// Smallest step: instant-ngp's sqrt(3) / 1024 of the unit cube, i.e.
    /// 1024 steps along the box's diagonal.
    pub min_step: f32,
    /// Largest step (cone stepping grows up to it).
    pub max_step: f32,
    /// dt = clamp(t cone_angle, min_step, max_step); 0: uniform steps.
    pub cone_angle: f32,
    /// Samples per ray at most (instant-ngp's NERF_STEPS, 1024).
    pub max_samples: u32,
    /// The occupancy grid's unit of optical thickness: instant-ngp's
    /// smallest step (1024 per diagonal of the `aabb_scale` 1 box),
    /// whatever `min_step` is, so the occupied threshold (0.01) always
    /// means the same density.
    pub grid_step: f32,
}

/// Steps along the box's diagonal at the smallest step (instant-ngp).
pub const STEPS_PER_DIAGONAL: f32 = 1024.0;

impl MarchSettings {
    /// instant-ngp's marching for a box: uniform steps for a unit scene,
    /// cone angle 1/256 once the box is larger than that (`aabb_scale` > 1).
    /// `steps_per_diagonal`: instant-ngp's [`STEPS_PER_DIAGONAL`] suits
    /// 800-pixel images; smaller images need fewer.
    pub fn for_scene(scene: SceneBox, aabb_scale: f32, steps_per_diagonal: f32) -> Self {
        let min_step = scene.diagonal() / (steps_per_diagonal.max(1.0) * aabb_scale.max(1.0));
        Self {
            scene,
            min_step,
            grid_step: scene.diagonal() / (STEPS_PER_DIAGONAL * aabb_scale.max(1.0)),
            max_step: min_step * aabb_scale.max(1.0) * 16.0,
            cone_angle: if aabb_scale > 1.0 { 1.0 / 256.0 } else { 0.0 },
            max_samples: 1024,
        }
    }

    fn params(&self, n_rays: u32, capacity: u32, grid: &GridView<'_>, jitter: Option<u32>) -> MarchParams {
        let s = &self.scene;
        MarchParams {
            n_rays,
            max_samples: self.max_samples,
            capacity,
            grid_res: grid.res,
            aabb_min_x: s.min[0],
            aabb_min_y: s.min[1],
            aabb_min_z: s.min[2],
            min_step: self.min_step,
            aabb_max_x: s.max[0],
            aabb_max_y: s.max[1],
            aabb_max_z: s.max[2],
            max_step: self.max_step,
            cone_angle: self.cone_angle,
            jitter: u32::from(jitter.is_some()),
            seed: jitter.unwrap_or(0),
            cascades: grid.cascades,
            mips: grid.mips,
        }
    }
}

/// The grid the march consults: its bitfield, cells per axis and
/// cascades, or none.
#[derive(Clone, Copy)]
pub struct GridView<'a> {
    /// One bit per cell (u32 words), cascade after cascade.
    pub bits: &'a Buffer,
    /// 0: no grid (every step is a sample).
    pub res: u32,
    /// Nested grids of `res`^3 cells (at least 1).
    pub cascades: u32,
    /// Mip levels after the cells in `bits` the march skips by (0: none).
    pub mips: u32,
}

/// The march's scratch and outputs for up to `max_rays` rays and
/// `max_samples` compacted samples.
pub struct Marcher {
    count: TypedKernel<MarchCount<'static>>,
    count_resume: TypedKernel<MarchCountResume<'static>>,
    write: TypedKernel<MarchWrite<'static>>,
    pack: TypedKernel<PackSamples<'static>>,
    unpack: TypedKernel<UnpackGrads<'static>>,
    truncate: TypedKernel<TruncateRays<'static>>,
    reuse: TypedKernel<ReuseSources<'static>>,
    scan: ExclusiveScan,
    max_rays: u32,
    max_samples: u32,
    pub counts: TypedBuffer<u32>,
    pub offsets: TypedBuffer<u32>,
    /// (first, count) per ray: the compositor's `rays`.
    pub ranges: TypedBuffer<RayRange>,
    /// xyz per sample in the box's unit cube (the hash grid's input).
    pub positions: TypedBuffer<f32>,
    /// Unit view direction per sample (the SH encoding's input).
    pub directions: TypedBuffer<f32>,
    pub samples: TypedBuffer<Sample>,
    /// The first march's `ranges` in the occlusion pass
    /// ([`Self::record_keep_ranges`]).
    pub previous_ranges: TypedBuffer<RayRange>,
    /// Per sample of the last write, its row in the first march's samples
    /// or `NO_SOURCE` ([`Self::record_reuse_sources`]).
    pub sources: TypedBuffer<u32>,
}

/// How [`Marcher::record_count`] counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Counting {
    /// Each ray marched from its start (`march_count`).
    Whole,
    /// The occlusion pass's second march, from the first march's samples
    /// (still in `samples`, their ranges kept in `previous_ranges` by
    /// [`Marcher::record_keep_ranges`]) with the rays as `truncate_rays`
    /// left them (`march_count_resume`): the same counts, without walking
    /// again the empty space before each ray's first sample, nor any of a
    /// ray cut within the first march. Recorded before the second
    /// march's write, with the first march's grid and jitter.
    FromFirstMarch,
}

/// What the count pass found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Marched {
    pub n_rays: u32,
    /// Samples the rays want.
    pub wanted: u32,
    /// Samples written (wanted, capped at the capacity).
    pub samples: u32,
}

impl Marcher {
    pub fn new(device: &dyn Device, max_rays: u32, max_samples: u32) -> Result<Self> {
        let spec = Specialization::new();
        let (r, s) = (max_rays.max(1) as usize, max_samples.max(1) as usize);
        Ok(Self {
            count: MarchCount::kernel(device, &spec)?,
            count_resume: MarchCountResume::kernel(device, &spec)?,
            write: MarchWrite::kernel(device, &spec)?,
            pack: PackSamples::kernel(device, &spec)?,
            unpack: UnpackGrads::kernel(device, &spec)?,
            truncate: TruncateRays::kernel(device, &spec)?,
            reuse: ReuseSources::kernel(device, &spec)?,
            scan: ExclusiveScan::new(device, max_rays + 1)?,
            max_rays,
            max_samples,
            counts: TypedBuffer::zeroed(device, r + 1)?,
            offsets: TypedBuffer::zeroed(device, r + 1)?,
            ranges: TypedBuffer::zeroed(device, r)?,
            positions: TypedBuffer::zeroed(device, 3 * s)?,
            directions: TypedBuffer::zeroed(device, 3 * s)?,
            samples: TypedBuffer::zeroed(device, s)?,
            previous_ranges: TypedBuffer::zeroed(device, r)?,
            sources: TypedBuffer::zeroed(device, s)?,
        })
    }

    pub fn max_rays(&self) -> u32 {
        self.max_rays
    }
    pub fn max_samples(&self) -> u32 {
        self.max_samples
    }

    fn check(&self, n_rays: u32) -> Result<()> {
        if n_rays > self.max_rays {
            return Err(Error::InvalidLaunch {
                kernel: format!("{}::{}", MarchCount::FAMILY.family, MarchCount::NAME),
                reason: format!("{n_rays} rays, the marcher was built for {}", self.max_rays),
            });
        }
        Ok(())
    }

    /// Count pass and scan: afterwards `offsets[n_rays]` is the total.
    /// `jitter`: the per-step seed of the first sample's offset (training).
    /// [`Counting::FromFirstMarch`] counts the occlusion pass's second
    /// march from the first march's samples (`march_count_resume`).
    #[allow(clippy::too_many_arguments)]
    pub fn record_count<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        rays: &'a Buffer,
        grid: GridView<'a>,
        settings: &MarchSettings,
        n_rays: u32,
        jitter: Option<u32>,
        counting: Counting,
    ) -> Result<()> {
        self.check(n_rays)?;
        let p = settings.params(n_rays, self.max_samples, &grid, jitter);
        // counts[n_rays] stays 0, so the scan's last element is the total.
        rec.fill(self.counts.buffer(), 0);
        let (march_rays, march_bits) = (ArrayView::<Ray>::assume(rays), ArrayView::<u32>::assume(grid.bits));
        match counting {
            Counting::Whole => {
                let bindings = MarchCount { march_rays, march_bits, mc_counts: &self.counts };
                self.count.dispatch_items(rec, device, &bindings, &p, u64::from(n_rays));
            }
            Counting::FromFirstMarch => {
                let bindings = MarchCountResume {
                    march_rays,
                    march_bits,
                    mc_counts: &self.counts,
                    mr_previous: &self.previous_ranges,
                    mr_samples: &self.samples,
                };
                self.count_resume.dispatch_items(rec, device, &bindings, &p, u64::from(n_rays));
            }
        }
        self.scan.record(rec, &self.counts, &self.offsets, n_rays + 1)
    }

    /// Reads the count pass's total (one u32 a march: with the loss, a
    /// step's only reads).
    pub fn read_total(&self, device: &dyn Device, n_rays: u32) -> Result<Marched> {
        let mut bytes = [0u8; 4];
        device.read(self.offsets.buffer(), 4 * u64::from(n_rays), &mut bytes)?;
        let wanted = u32::from_le_bytes(bytes);
        Ok(Marched { n_rays, wanted, samples: wanted.min(self.max_samples) })
    }

    /// Write pass: positions, directions, samples (delta, t) and ranges.
    /// Must see the same rays, grid, settings and jitter as the count pass.
    #[allow(clippy::too_many_arguments)]
    pub fn record_write<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        rays: &'a Buffer,
        grid: GridView<'a>,
        settings: &MarchSettings,
        n_rays: u32,
        jitter: Option<u32>,
    ) -> Result<()> {
        self.check(n_rays)?;
        let p = settings.params(n_rays, self.max_samples, &grid, jitter);
        let bindings = MarchWrite {
            march_rays: ArrayView::<Ray>::assume(rays),
            march_bits: ArrayView::<u32>::assume(grid.bits),
            mw_offsets: &self.offsets,
            mw_ranges: &self.ranges,
            mw_positions: &self.positions,
            mw_directions: &self.directions,
            mw_samples: &self.samples,
        };
        self.write.dispatch_items(rec, device, &bindings, &p, u64::from(n_rays));
        Ok(())
    }

    /// samples[i].(sigma, rgb) = the network's outputs, for i < n.
    pub fn record_pack<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, sigma: &'a Buffer, rgb: &'a Buffer, n: u32) {
        let bindings = PackSamples {
            ps_sigma: ArrayView::<f32>::assume(sigma),
            ps_rgb: ArrayView::<f32>::assume(rgb),
            ps_samples: &self.samples,
        };
        self.pack.dispatch_items(rec, device, &bindings, &CountParams { n }, u64::from(n));
    }

    /// Pull each ray's far end in to where its transmittance, from the
    /// density `sigma` of the last written samples, drops below
    /// `min_transmittance` (`truncate_rays`): a second march then emits no
    /// occluded samples.
    pub fn record_truncate<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        rays: &'a Buffer,
        sigma: &'a Buffer,
        n_rays: u32,
        min_transmittance: f32,
    ) {
        let bindings = TruncateRays {
            tr_ranges: &self.ranges,
            tr_samples: &self.samples,
            tr_sigma: ArrayView::<f32>::assume(sigma),
            tr_rays: ArrayView::<Ray>::assume(rays),
        };
        self.truncate.dispatch_items(rec, device, &bindings, &TruncateParams { n_rays, min_transmittance }, u64::from(n_rays));
    }

    /// Keep the last write's ranges as the first march's
    /// (`previous_ranges`), before a second march overwrites them.
    pub fn record_keep_ranges<'a>(&'a self, rec: &mut Recording<'a>, n_rays: u32) {
        if n_rays > 0 {
            rec.copy(self.ranges.buffer(), self.previous_ranges.buffer(), 8 * u64::from(n_rays.min(self.max_rays)));
        }
    }

    /// `sources` of the last write's samples (`reuse_sources`): where the
    /// first march, whose ranges [`Self::record_keep_ranges`] kept, wrote
    /// the same sample. Record after the second march's write.
    pub fn record_reuse_sources<'a>(&'a self, rec: &mut Recording<'a>, device: &dyn Device, n_rays: u32) -> Result<()> {
        self.check(n_rays)?;
        let bindings = ReuseSources { rs_ranges: &self.ranges, rs_previous: &self.previous_ranges, rs_sources: &self.sources };
        self.reuse.dispatch_items(rec, device, &bindings, &ReuseParams { n_rays }, u64::from(n_rays));
        Ok(())
    }

    /// The compositor's (dsigma, drgb) per sample -> the network's layout.
    pub fn record_unpack<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        grad_samples: &'a Buffer,
        d_sigma: &'a Buffer,
        d_rgb: &'a Buffer,
        n: u32,
    ) {
        let bindings = UnpackGrads {
            ug_grads: ArrayView::<SampleGrad>::assume(grad_samples),
            ug_d_sigma: ArrayView::<f32>::assume(d_sigma),
            ug_d_rgb: ArrayView::<f32>::assume(d_rgb),
        };
        self.unpack.dispatch_items(rec, device, &bindings, &CountParams { n }, u64::from(n));
    }
}
