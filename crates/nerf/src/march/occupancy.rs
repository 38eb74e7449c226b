//! The occupancy grid (instant-ngp appendix E.2): `cascades` nested
//! `res`^3 density grids over the scene box (cascade k covers the box
//! shrunk by 2^(k - cascades + 1) around its centre, the last one the box)
//! and their bitfield, updated on the device every few steps from the
//! density network: see `kernels/occupancy.wgsl`. One cascade is the
//! single grid of a bounded scene; an unbounded one (`aabb_scale` > 1) gets
//! one per doubling, so the centre keeps fine cells while the far field,
//! which the cone-stepped march crosses in large steps, gets coarse ones.

use yamata_compute::{Device, Recording, Result, Specialization, TypedBuffer};
use yamata_kernels::occupancy::{Bitfield, BitfieldMip, BitfieldPool, Decay, SampleCells, SplatMax};
use yamata_reference::ray_march::{bitfield_words, mip_words, mips_for};
use yamata_kernels::ops::reduce::Sum;
use yamata_kernels::{EntryPoint, TypedKernel};

pub use yamata_kernels::occupancy::GridParams;

use super::marcher::GridView;
use crate::model::network::NerfNetwork;
use crate::model::ModelError;

/// The update schedule and rule (docs/design.md, "The NeRF").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OccupancySettings {
    /// Cells per axis.
    pub res: u32,
    /// Steps between updates.
    pub update_every: u32,
    /// Before this step every update visits all cells; afterwards 1/4 of
    /// the cells uniformly and 1/4 among the occupied ones.
    pub warmup_steps: u32,
    /// grid = max(decay grid, new).
    pub decay: f32,
    /// Occupied iff grid > min(threshold, mean grid).
    pub threshold: f32,
    /// The first update's earliest step (every cell stays occupied until
    /// then).
    #[serde(default = "default_first_update")]
    pub first_update: u32,
    /// The first update also waits until training has sent this many
    /// samples per cell through the network (0: the step alone decides).
    /// What makes culling safe is what the field has seen, not the step
    /// count: a step of another batch size, or on a backend that makes
    /// fewer steps in the same time, has seen another amount. instant-ngp's
    /// first update (step 16 of 2^18 samples, a 128^3 grid) comes after 2
    /// samples per cell; the CPU drivers' default is 2.5 (measured:
    /// `train::MachineDefaults::CPU`).
    #[serde(default)]
    pub start_samples_per_cell: f32,
    /// Nested grids, each `res`^3 (instant-ngp's cascades); 0: one per
    /// doubling of the dataset's `aabb_scale` ([`cascades_for`]), resolved
    /// by the trainer. A saved run without the field predates cascades and
    /// had one grid.
    #[serde(default = "one_cascade")]
    pub cascades: u32,
    /// Max-pooled mip levels of the bitfield (blocks of 2, 4, ... cells
    /// per axis, [`mips_for`] the resolution) that the march leaves empty
    /// space by, a block per step instead of a cell; false: cell by cell.
    /// With uniform steps the samples are the same either way (only t's
    /// rounding differs; kernels/ray_march.wgsl says what cone steps change).
    #[serde(default = "yes")]
    pub mip_skip: bool,
}

fn yes() -> bool {
    true
}

fn default_first_update() -> u32 {
    16
}

fn one_cascade() -> u32 {
    1
}

/// The most cascades a grid may have (instant-ngp's `NERF_CASCADES`).
pub const MAX_CASCADES: u32 = 8;

/// instant-ngp's cascade count for a box of `aabb_scale` times the unit
/// scene: cascade 0 is the unit scene and each further one doubles it
/// until the box is covered, `1 + ceil(log2 aabb_scale)` (at most
/// [`MAX_CASCADES`]).
pub fn cascades_for(aabb_scale: f32) -> u32 {
    let mut k = 1;
    while k < MAX_CASCADES && ((1u32 << (k - 1)) as f32) < aabb_scale {
        k += 1;
    }
    k
}

impl Default for OccupancySettings {
    fn default() -> Self {
        Self {
            res: 128,
            update_every: 16,
            warmup_steps: 256,
            decay: 0.95,
            threshold: 0.01,
            first_update: default_first_update(),
            start_samples_per_cell: 0.0,
            cascades: 0,
            mip_skip: true,
        }
    }
}

impl OccupancySettings {
    /// These settings with `cascades` 0 replaced by [`cascades_for`]
    /// the box's `aabb_scale`.
    pub fn resolved(self, aabb_scale: f32) -> Self {
        let cascades = if self.cascades == 0 { cascades_for(aabb_scale) } else { self.cascades };
        Self { cascades, ..self }
    }

    /// Cascades of a resolved grid (0 counts as 1).
    pub fn n_cascades(&self) -> u32 {
        self.cascades.max(1)
    }

    /// The bitfield's mip levels (0 without `mip_skip`).
    pub fn mips(&self) -> u32 {
        if self.mip_skip {
            mips_for(self.res)
        } else {
            0
        }
    }

    /// Why these settings cannot make a grid, if they cannot.
    pub fn problem(&self) -> Option<String> {
        if self.res == 0 || self.res > 512 || self.update_every == 0 || !(0.0..1.0).contains(&self.decay) {
            return Some(format!("occupancy grid settings out of range: {self:?}"));
        }
        if self.cascades > MAX_CASCADES {
            return Some(format!("--occupancy-cascades {}: at most {MAX_CASCADES}", self.cascades));
        }
        if self.cascades > 1 && !self.res.is_multiple_of(4) {
            return Some(format!(
                "--occupancy-res {}: nested cascades need a multiple of 4 (each holds the next one in its central half)",
                self.res
            ));
        }
        None
    }

    /// [`OccupancyGrid::due`] for a grid updated `updates` times so far,
    /// the last time at step `last_update` (`None` with updates: restored
    /// from a checkpoint that predates the field, whose updates came at
    /// multiples of `update_every`).
    pub fn due(&self, updates: u64, last_update: Option<u64>, step: u64, samples_seen: u64) -> bool {
        let every = u64::from(self.update_every.max(1));
        match (updates, last_update) {
            (0, _) => {}
            (_, Some(last)) => return step >= last.saturating_add(every),
            (_, None) => return step.is_multiple_of(every),
        }
        let cells = f64::from(self.res).powi(3);
        let seen = samples_seen as f64 >= f64::from(self.start_samples_per_cell) * cells;
        seen && step >= u64::from(self.first_update)
    }
}

pub struct OccupancyGrid {
    settings: OccupancySettings,
    sample: TypedKernel<SampleCells<'static>>,
    splat: TypedKernel<SplatMax<'static>>,
    decay: TypedKernel<Decay<'static>>,
    bitfield: TypedKernel<Bitfield<'static>>,
    pool: TypedKernel<BitfieldPool<'static>>,
    mip: TypedKernel<BitfieldMip<'static>>,
    sum: Sum,
    /// Cells evaluated per network batch.
    chunk: u32,
    /// One bit per cell, cell = k res^3 + x + res (y + res z) in cascade k,
    /// then the mip levels (`kernels/common/bitfield.wgsl`).
    pub bits: TypedBuffer<u32>,
    /// Optical thickness of a minimal step per cell (decayed maximum).
    pub density: TypedBuffer<f32>,
    tmp: TypedBuffer<u32>,
    cells: TypedBuffer<u32>,
    positions: TypedBuffer<f32>,
    sigma: TypedBuffer<f32>,
    total: TypedBuffer<f32>,
    /// Updates so far (seeds each update's draws).
    updates: std::cell::Cell<u64>,
    /// The step of the last update (schedules the next).
    last_update: std::cell::Cell<Option<u64>>,
}

impl OccupancyGrid {
    /// A grid with every cell occupied (nothing is known yet) and zero
    /// density; `chunk` cells go through the network at a time (at most
    /// the network's batch). `settings.cascades` 0 counts as 1 (the trainer
    /// resolves it first).
    pub fn new(device: &dyn Device, settings: OccupancySettings, chunk: u32) -> Result<Self> {
        let spec = Specialization::new();
        let n_cells = (settings.res as usize).pow(3) * settings.n_cascades() as usize;
        let words = bitfield_words(settings.res, settings.n_cascades(), settings.mips())
            .ok_or_else(|| yamata_compute::Error::BufferRange(format!("--occupancy-res {}: too many cells", settings.res)))?;
        let chunk = chunk.max(32);
        let c = chunk as usize;
        Ok(Self {
            settings,
            sample: SampleCells::kernel(device, &spec)?,
            splat: SplatMax::kernel(device, &spec)?,
            decay: Decay::kernel(device, &spec)?,
            bitfield: Bitfield::kernel(device, &spec)?,
            pool: BitfieldPool::kernel(device, &spec)?,
            mip: BitfieldMip::kernel(device, &spec)?,
            sum: Sum::new(device)?,
            chunk,
            bits: TypedBuffer::from_slice(device, &vec![u32::MAX; words])?,
            density: TypedBuffer::zeroed(device, n_cells)?,
            tmp: TypedBuffer::zeroed(device, n_cells)?,
            cells: TypedBuffer::zeroed(device, c)?,
            positions: TypedBuffer::zeroed(device, 3 * c)?,
            sigma: TypedBuffer::zeroed(device, c)?,
            total: TypedBuffer::zeroed(device, 1)?,
            updates: std::cell::Cell::new(0),
            last_update: std::cell::Cell::new(None),
        })
    }

    pub fn settings(&self) -> &OccupancySettings {
        &self.settings
    }

    /// Cells of all cascades.
    pub fn n_cells(&self) -> u32 {
        self.cells_per_cascade() * self.settings.n_cascades()
    }

    pub fn cells_per_cascade(&self) -> u32 {
        self.settings.res.pow(3)
    }

    pub fn view(&self) -> GridView<'_> {
        GridView { bits: self.bits.buffer(), res: self.settings.res, cascades: self.settings.n_cascades(), mips: self.settings.mips() }
    }

    /// Whether step `step` updates the grid: `update_every` steps after the
    /// last update, and the first not before `first_update`. The untrained network's density is noise around
    /// one value, and `min(threshold, mean)` would then cull about half the
    /// cells at random; a culled cell gets no training signal, so a small
    /// object there could never come back (measured: the demo scene's
    /// floating sphere was lost). After `update_every` steps empty space has
    /// been pushed down and the objects up.
    /// The first update is the first step at or after `first_update` by
    /// which `samples_seen` (samples trained on so far) has reached
    /// `start_samples_per_cell` per cell, whatever its remainder by
    /// `update_every` (waiting for the next multiple held the CPU drivers'
    /// first update at step 128 where the samples were there at step 80);
    /// once the grid has been updated, only the step decides: every
    /// `update_every` steps from the last update.
    pub fn due(&self, step: u64, samples_seen: u64) -> bool {
        self.settings.due(self.updates.get(), self.last_update.get(), step, samples_seen)
    }

    /// Record one update at training step `step`, evaluating the density
    /// network at a jittered point per chosen cell; `step_size` converts
    /// density to optical thickness (the marcher's minimal step).
    pub fn record_update<'a>(
        &'a self,
        rec: &mut Recording<'a>,
        device: &dyn Device,
        network: &'a NerfNetwork,
        step: u64,
        step_size: f32,
        seed: u32,
    ) -> std::result::Result<(), ModelError> {
        let s = self.settings;
        let n_cells = self.n_cells();
        let warmup = step < u64::from(s.warmup_steps);
        // All cells during warm-up; afterwards half of them, half of those
        // uniformly and half among the occupied cells.
        let n_total = if warmup { n_cells } else { (n_cells / 2).max(2) };
        let n_uniform_total = if warmup { n_cells } else { n_total / 2 };
        self.updates.set(self.updates.get() + 1);
        self.last_update.set(Some(step));
        let update_seed = seed ^ (self.updates.get() as u32).wrapping_mul(0x9e37_79b9);
        let this = self;
        let mut done = 0u32;
        while done < n_total {
            let n = this.chunk.min(n_total - done);
            let p = GridParams {
                n,
                res: s.res,
                n_uniform: n_uniform_total.saturating_sub(done).min(n),
                sequential: u32::from(warmup),
                first_cell: done,
                seed: update_seed ^ done.wrapping_mul(0x85eb_ca6b),
                decay: s.decay,
                threshold: s.threshold,
                step_size,
                cascades: s.n_cascades(),
                ..GridParams::default()
            };
            let sample = SampleCells { sc_bits: &this.bits, sc_cells: &this.cells, sc_positions: &this.positions };
            this.sample.dispatch_items(rec, device, &sample, &p, u64::from(n));
            network.record_density(rec, device, this.positions.buffer(), n, this.sigma.buffer())?;
            let splat = SplatMax { sm_cells: &this.cells, sm_sigma: &this.sigma, sm_tmp: &this.tmp };
            this.splat.dispatch_items(rec, device, &splat, &p, u64::from(n));
            done += n;
        }
        let p = GridParams {
            n: n_cells,
            res: s.res,
            decay: s.decay,
            threshold: s.threshold,
            step_size,
            cascades: s.n_cascades(),
            ..GridParams::default()
        };
        this.decay.dispatch_items(rec, device, &Decay { dc_tmp: &this.tmp, dc_grid: &this.density }, &p, u64::from(n_cells));
        // The threshold's mean is over all cascades (not instant-ngp's
        // cascade 0 alone: see kernels/occupancy.wgsl), summed in one
        // workgroup: with several, the order of their float atomics (so
        // the mean's last bit, so a cell at the threshold) followed their
        // timing, and two runs from one seed could march different samples.
        this.sum.record_in_order(rec, &this.density, &this.total, n_cells);
        let words = n_cells.div_ceil(32);
        let p = GridParams { n: words, ..p };
        let bitfield = Bitfield { bf_grid: &this.density, bf_sum: &this.total, bf_bits: &this.bits };
        this.bitfield.dispatch_items(rec, device, &bitfield, &p, u64::from(words));
        let words_per_cascade = this.cells_per_cascade() / 32;
        for level in 1..s.n_cascades() {
            let p = GridParams { n: words_per_cascade, level, ..p };
            this.pool.dispatch_items(rec, device, &BitfieldPool { bp_bits: &this.bits }, &p, u64::from(words_per_cascade));
        }
        for level in 1..=s.mips() {
            let words = mip_words(s.res, s.n_cascades(), level).unwrap_or(0) as u32;
            let p = GridParams { n: words, level, ..p };
            this.mip.dispatch_items(rec, device, &BitfieldMip { bm_bits: &this.bits }, &p, u64::from(words));
        }
        Ok(())
    }

    /// Fraction of occupied cells of all cascades (reads the bitfield).
    pub fn occupied_fraction(&self, device: &dyn Device) -> Result<f64> {
        Ok(self.occupied_per_cascade(device)?.iter().sum::<f64>() / f64::from(self.settings.n_cascades()))
    }

    /// Fraction of occupied cells per cascade, innermost first (reads the
    /// bitfield).
    pub fn occupied_per_cascade(&self, device: &dyn Device) -> Result<Vec<f64>> {
        let bits = self.bits.read(device)?;
        let per = self.cells_per_cascade() as usize;
        Ok((0..self.settings.n_cascades() as usize)
            .map(|k| {
                let set = (k * per..(k + 1) * per).filter(|&c| bits[c / 32] >> (c % 32) & 1 == 1).count();
                set as f64 / per as f64
            })
            .collect())
    }

    /// The words of the bitfield that hold the cells (the mip levels follow).
    pub fn cell_words(&self) -> usize {
        (self.n_cells() as usize).div_ceil(32)
    }

    /// Restore a saved grid (checkpoint): its cells (the bitfield's first
    /// [`Self::cell_words`] words; the mip levels are pooled from them
    /// here), its update count and the step of its last update.
    pub fn restore(
        &self,
        device: &dyn Device,
        density: &[f32],
        cells: &[u32],
        updates: u64,
        last_update: Option<u64>,
    ) -> Result<()> {
        let s = self.settings;
        let mut bits = cells.to_vec();
        bits.resize(self.bits.len(), 0);
        yamata_reference::occupancy::bitfield_mips(&mut bits, s.res, s.n_cascades(), s.mips())
            .map_err(yamata_compute::Error::BufferRange)?;
        self.density.write(device, density)?;
        self.bits.write(device, &bits)?;
        self.updates.set(updates);
        self.last_update.set(last_update);
        Ok(())
    }

    pub fn updates(&self) -> u64 {
        self.updates.get()
    }

    /// The step of the last update (`None` before the first).
    pub fn last_update(&self) -> Option<u64> {
        self.last_update.get()
    }
}

#[cfg(test)]
mod tests {
    use super::{cascades_for, OccupancySettings, MAX_CASCADES};

    #[test]
    fn one_cascade_per_doubling_of_the_box_and_settings_that_cannot_nest_are_refused() {
        assert_eq!([1.0, 1.5, 2.0, 8.0, 16.0, 128.0, 1e9].map(cascades_for), [1, 2, 2, 4, 5, 8, MAX_CASCADES]);
        let auto = OccupancySettings::default();
        assert_eq!(auto.cascades, 0);
        assert_eq!(auto.resolved(8.0).cascades, 4);
        assert_eq!(OccupancySettings { cascades: 1, ..auto }.resolved(8.0).cascades, 1, "set: kept");
        assert!(auto.problem().is_none());
        let odd = OccupancySettings { res: 30, cascades: 2, ..auto };
        assert!(odd.problem().unwrap().contains("multiple of 4"));
        assert!(OccupancySettings { res: 30, cascades: 1, ..auto }.problem().is_none());
        assert!(OccupancySettings { cascades: 9, ..auto }.problem().unwrap().contains("at most 8"));
        // A saved run from before the cascades had one grid.
        let old: OccupancySettings = serde_json::from_str(
            r#"{"res":64,"update_every":16,"warmup_steps":256,"decay":0.95,"threshold":0.01}"#,
        )
        .unwrap();
        assert_eq!(old.cascades, 1);
    }

    #[test]
    fn the_first_update_waits_for_samples_per_cell_then_only_for_the_step() {
        // A 64^3 grid (262144 cells) that needs 5 samples per cell.
        let s = OccupancySettings { res: 64, first_update: 16, start_samples_per_cell: 5.0, ..OccupancySettings::default() };
        let needed = 5 * 64u64.pow(3);
        assert!(!s.due(0, None, 16, needed - 1), "not before the samples");
        assert!(s.due(0, None, 16, needed), "at the samples, on an update step");
        assert!(s.due(0, None, 17, needed) && s.due(0, None, 81, needed), "the first update comes as soon as the samples do");
        assert!(!s.due(0, None, 0, u64::MAX) && !s.due(0, None, 15, u64::MAX), "never before first_update");
        // Whatever the batch: the same samples at step 160 or step 320.
        assert!(s.due(0, None, 160, needed) && s.due(0, None, 320, needed));
        // Once the grid has been updated (or restored), the step decides:
        // update_every steps after the last update (81 -> 97, never 96).
        assert!(!s.due(1, Some(81), 96, u64::MAX) && s.due(1, Some(81), 97, 0) && s.due(1, Some(81), 100, 0));
        // Restored from a checkpoint without the last step: the multiples.
        assert!(s.due(1, None, 32, 0) && !s.due(1, None, 33, u64::MAX));
        // 0 samples per cell: the step alone, as before.
        let steps_only = OccupancySettings { start_samples_per_cell: 0.0, ..s };
        assert!(steps_only.due(0, None, 16, 0));
    }
}
