//! The radiance field as something to render: the network, the scene box,
//! the march settings and the occupancy grid, with the kernels and
//! per-batch buffers a batch of rays needs (shared by training, evaluation
//! and `render`). [`inference`] renders rays through it in chunks.

pub mod inference;
pub mod query;

use std::sync::Arc;

use yamata_compute::{Device, Recording, TypedBuffer};

use crate::march::{
    Counting, GridView, MarchSettings, Marcher, OccupancyGrid, OccupancySettings, RayBuffers, RayGenerator, SceneBox,
};
use crate::model::network::{NerfNetwork, NetworkConfig};
use crate::render::{Compositor, PackedRays, RayResult};
use crate::train::Result;

pub use inference::Rendered;

/// Per-ray and per-sample buffers of a batch.
pub(crate) struct BatchBuffers {
    pub rays: TypedBuffer<crate::march::Ray>,
    pub targets: TypedBuffer<f32>,
    pub background: TypedBuffer<f32>,
    pub sigma: TypedBuffer<f32>,
    pub rgb: TypedBuffer<f32>,
    pub results: TypedBuffer<RayResult>,
}

impl BatchBuffers {
    pub fn new(device: &dyn Device, rays: u32, samples: u32) -> yamata_compute::Result<Self> {
        let (r, s) = (rays.max(1) as usize, samples.max(1) as usize);
        Ok(Self {
            rays: TypedBuffer::zeroed(device, r)?,
            targets: TypedBuffer::zeroed(device, 3 * r)?,
            background: TypedBuffer::zeroed(device, 3 * r)?,
            sigma: TypedBuffer::zeroed(device, s)?,
            rgb: TypedBuffer::zeroed(device, 3 * s)?,
            results: TypedBuffer::zeroed(device, r)?,
        })
    }

    pub fn ray_buffers(&self) -> RayBuffers<'_> {
        RayBuffers { rays: self.rays.buffer(), targets: self.targets.buffer(), background: self.background.buffer() }
    }
}

/// The model and everything a render needs (shared by training,
/// evaluation and `render`).
pub struct Field {
    pub device: Arc<dyn Device>,
    pub network: NerfNetwork,
    pub scene: SceneBox,
    pub march: MarchSettings,
    pub grid: Option<OccupancyGrid>,
    pub ndc: bool,
    pub(crate) generator: RayGenerator,
    pub(crate) marcher: Marcher,
    pub(crate) compositor: Compositor,
    pub(crate) batch: BatchBuffers,
    /// Bound as the bitfield when there is no grid (never read).
    pub(crate) no_grid: TypedBuffer<u32>,
    /// The occlusion pass's second march copies the encodings the first
    /// one computed (the same bits; `true` unless set for an A/B run).
    pub reuse_encodings: bool,
}

impl Field {
    /// A fresh model for a dataset. `max_rays` / `max_samples` size the
    /// per-batch buffers (the network's batch is `max_samples`).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        device: Arc<dyn Device>,
        config: NetworkConfig,
        scene: SceneBox,
        march: MarchSettings,
        occupancy: Option<OccupancySettings>,
        ndc: bool,
        max_rays: u32,
        max_samples: u32,
        seed: u64,
    ) -> Result<Self> {
        let d = device.as_ref();
        let network = NerfNetwork::new(d, config, max_samples, seed)?;
        let grid = match occupancy {
            Some(o) => Some(OccupancyGrid::new(d, o, max_samples)?),
            None => None,
        };
        Ok(Self {
            generator: RayGenerator::new(d)?,
            marcher: Marcher::new(d, max_rays, max_samples)?,
            compositor: Compositor::new(d)?,
            batch: BatchBuffers::new(d, max_rays, max_samples)?,
            no_grid: TypedBuffer::zeroed(d, 1)?,
            reuse_encodings: true,
            device,
            network,
            scene,
            march,
            grid,
            ndc,
        })
    }

    pub fn grid_view(&self) -> GridView<'_> {
        match &self.grid {
            Some(g) => g.view(),
            None => GridView { bits: self.no_grid.buffer(), res: 0, cascades: 1, mips: 0 },
        }
    }

    /// March the `n_rays` rays in the batch buffers; `rec` holds what
    /// makes them (generation) and is submitted first. With `truncate`,
    /// occluded samples are skipped exactly: a first march (at most
    /// capacity / n_rays samples per ray, so it always fits) feeds the
    /// density-only network, `truncate_rays` ends each ray where T drops
    /// below the threshold -- where the compositor would stop -- and the
    /// second march emits only the samples before that. A ray that does not
    /// reach the threshold within the first march keeps its full length.
    /// The second march's count resumes from the first march's samples
    /// (`march_count_resume`): the same counts, less walking.
    /// Returns the count, a recording holding the second march's write
    /// pass, for the caller to extend with the network and submit (the
    /// written samples exist once that recording has run), and, after a
    /// first march with [`Field::reuse_encodings`], the samples' rows among
    /// the first march's ([`NetworkBatch::reuse`](crate::model::network::NetworkBatch::reuse)):
    /// the k-th sample of a ray is the same point in both marches, so its
    /// encoding is copied, not computed again.
    pub(crate) fn march_batch<'a>(
        &'a self,
        mut rec: Recording<'a>,
        n_rays: u32,
        jitter: Option<u32>,
        truncate: Option<f32>,
    ) -> Result<(crate::march::Marched, Recording<'a>, Option<&'a yamata_compute::Buffer>)> {
        let dev = self.device.as_ref();
        let rays = self.batch.rays.buffer();
        if let Some(min_t) = truncate {
            let first = MarchSettings {
                max_samples: (self.max_samples() / n_rays.max(1)).clamp(1, self.march.max_samples),
                ..self.march
            };
            self.marcher.record_count(&mut rec, dev, rays, self.grid_view(), &first, n_rays, jitter, Counting::Whole)?;
            rec.submit(dev, Default::default())?;
            let pass1 = self.marcher.read_total(dev, n_rays)?;
            rec = Recording::new();
            self.marcher.record_write(&mut rec, dev, rays, self.grid_view(), &first, n_rays, jitter)?;
            let positions = self.marcher.positions.buffer();
            self.network.record_occlusion_density(&mut rec, dev, positions, pass1.samples, self.batch.sigma.buffer())?;
            self.marcher.record_keep_ranges(&mut rec, n_rays);
            self.marcher.record_truncate(&mut rec, dev, rays, self.batch.sigma.buffer(), n_rays, min_t);
        }
        let reuse = truncate.is_some() && self.reuse_encodings;
        let counting = if truncate.is_some() { Counting::FromFirstMarch } else { Counting::Whole };
        self.marcher.record_count(&mut rec, dev, rays, self.grid_view(), &self.march, n_rays, jitter, counting)?;
        rec.submit(dev, Default::default())?;
        let marched = self.marcher.read_total(dev, n_rays)?;
        let mut rec = Recording::new();
        self.marcher.record_write(&mut rec, dev, rays, self.grid_view(), &self.march, n_rays, jitter)?;
        if reuse {
            self.marcher.record_reuse_sources(&mut rec, dev, n_rays)?;
        }
        Ok((marched, rec, reuse.then(|| self.marcher.sources.buffer())))
    }

    /// The marched, packed samples of the batch's first `n_rays` rays.
    pub(crate) fn packed_rays(&self, n_rays: u32, min_transmittance: f32) -> PackedRays<'_> {
        PackedRays {
            samples: self.marcher.samples.buffer(),
            ranges: self.marcher.ranges.buffer(),
            background: self.batch.background.buffer(),
            n_rays,
            min_transmittance,
        }
    }

    pub fn max_rays(&self) -> u32 {
        self.marcher.max_rays()
    }
    pub fn max_samples(&self) -> u32 {
        self.marcher.max_samples()
    }
}
