//! The training loop (instant-ngp, Mueller et al. 2022, section 5 and
//! appendix E; docs/design.md, "The NeRF"). One step, all on the device:
//!
//! ```text
//! generate_rays (random pixels over all images, random background)
//!   -> march_count (capped per ray) -> exclusive scan     | submit, read the total (4 bytes)
//! march_write -> density-only network -> truncate_rays (the occlusion pass)
//!   -> march_count_resume -> exclusive scan               | submit, read the total (4 bytes)
//! march_write -> reuse_sources -> network forward (the occlusion pass's
//!   encodings copied) -> pack_samples -> volume_render forward
//!   -> loss (Huber / L2) -> volume_render backward -> unpack_grads
//!   -> network backward -> Adam                           | submit, read the loss (4 bytes)
//! every 64 steps on a CPU driver, 16 on a GPU: the occupancy grid update
//! ```
//!
//! The ray count adapts so the compacted sample count hits
//! `batch_samples` (instant-ngp's "rays per batch" from the measured
//! samples per ray). The host only schedules: it reads three numbers a
//! step (without early termination, one march: two).

pub mod state;

use std::sync::Arc;

use yamata_compute::{Device, Recording, TypedBuffer};

use crate::dataset::{Background, Dataset};
use crate::field::Field;
use crate::march::{MarchSettings, OccupancySettings, RayBackground, RaySource, SceneBox, Views};
use crate::render::{composite, composite_backward, CompositeGrads, DEFAULT_MIN_TRANSMITTANCE};
use crate::model::adam::{Adam, AdamConfig};
use crate::model::loss::{Loss, LossBatch, LossConfig};
use crate::model::network::NetworkConfig;
use yamata_reference::ray_march::pcg;

pub use crate::error::{Result, RunError};

/// Everything that shapes a run besides the network.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSettings {
    /// Compacted samples per step the ray count is adapted to.
    pub batch_samples: u32,
    /// Rays per step at most.
    pub max_rays: u32,
    /// `None`: march every step in the box (`--no-occupancy`).
    pub occupancy: Option<OccupancySettings>,
    /// Stop compositing a ray at T < 1e-4 (`--no-early-stop` turns it off).
    pub early_stop: bool,
    /// The occlusion pass's second march copies the encodings of the
    /// samples the first one evaluated ([`Field::reuse_encodings`]; the
    /// same bits either way: `--no-encoding-reuse` is an A/B switch, and a
    /// checkpoint does not record it).
    pub reuse_encodings: bool,
    pub background: Background,
    pub loss: LossConfig,
    pub adam: AdamConfig,
    pub seed: u64,
    /// Forward-facing scene in NDC (`--ndc`).
    pub ndc: bool,
    /// Learning-rate decay: constant until this fraction of the run, then
    /// exponential down to `lr_final_factor` x at the end ("late" decay,
    /// as instant-ngp's step schedule, expressed in run fractions because a
    /// run may be bounded by time).
    pub lr_decay_start: f64,
    pub lr_final_factor: f64,
    /// Smallest march steps along the box's diagonal (instant-ngp: 1024).
    pub steps_per_diagonal: f32,
    /// Cone stepping, dt = clamp(t cone_angle, min_step, max_step): the
    /// step grows with the distance, as a pixel's footprint does. `None`:
    /// instant-ngp's 1/256 for an unbounded box (`aabb_scale` > 1), 0
    /// (uniform steps) for a bounded one.
    pub cone_angle: Option<f32>,
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            batch_samples: 1 << 16,
            max_rays: 1 << 16,
            occupancy: Some(OccupancySettings::default()),
            early_stop: true,
            reuse_encodings: true,
            background: Background::Random,
            loss: LossConfig::Huber { delta: crate::model::loss::DEFAULT_HUBER_DELTA },
            adam: AdamConfig::default(),
            seed: 1337,
            ndc: false,
            lr_decay_start: 0.6,
            lr_final_factor: 0.1,
            steps_per_diagonal: crate::march::marcher::STEPS_PER_DIAGONAL,
            cone_angle: None,
        }
    }
}

/// The sizes that depend on the machine: instant-ngp's on a GPU, smaller
/// ones where the "device" is a CPU driver (lavapipe, PoCL, the reference),
/// which evaluates ~10^5 samples per second rather than ~10^8.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MachineDefaults {
    pub batch_samples: u32,
    pub max_rays: u32,
    pub occupancy_res: u32,
    /// The occupancy grid's first update's earliest step, and the samples
    /// per cell training must have seen first (see [`OccupancyGrid::due`]).
    pub occupancy_start: u32,
    pub occupancy_start_samples: f32,
    /// Training steps between occupancy-grid updates
    /// ([`OccupancySettings::update_every`]).
    pub occupancy_update_every: u32,
    /// [`OccupancySettings::cascades`]: 0, one per doubling of
    /// `aabb_scale` (instant-ngp); 1, one grid over the box.
    pub occupancy_cascades: u32,
    pub steps_per_diagonal: f32,
    pub log2_hashmap_size: u32,
    /// Adam's learning rate (before the schedule's late decay).
    pub learning_rate: f32,
}

impl MachineDefaults {
    pub fn for_device(info: &yamata_compute::DeviceInfo) -> Self {
        match info.device_type {
            yamata_compute::DeviceType::Cpu => Self::CPU,
            _ => Self::GPU,
        }
    }

    /// instant-ngp (docs/design.md, "The NeRF"): 2^18 samples per step.
    pub const GPU: Self = Self {
        batch_samples: 1 << 18,
        max_rays: 1 << 18,
        occupancy_res: 128,
        occupancy_start: 16,
        occupancy_start_samples: 2.0,
        occupancy_update_every: 16,
        occupancy_cascades: 0,
        steps_per_diagonal: crate::march::marcher::STEPS_PER_DIAGONAL,
        log2_hashmap_size: 19,
        learning_rate: 1e-2,
    };

    /// Measured on the 2-core CI machine (the issue-4 note): small steps
    /// so a 300 s budget is hundreds of steps (2^13 samples beat 2^14 and
    /// 2^15 at 60 s), coarser marching for the 200-pixel demo images, a
    /// smaller table so Adam's pass stays cheap, and a later first grid
    /// update: with ~400 rays a step, culling at step 16 (0.5 samples per
    /// cell) lost the demo's small floating sphere for good (no samples, no
    /// gradient, no return); step 160 (5 per cell) keeps it. The start is
    /// 2.5 samples per cell, whatever the batch: measured on opencl, 500
    /// steps of the bench scene, 21.88 dB at 2.5 against 21.45 at 5 (and
    /// 21.43 for step 160); with 4096-sample steps, 18.57 dB at 2.5 against
    /// 16.33 at 5. (Those runs held the first update to the next multiple
    /// of `occupancy_update_every`, step 128; it now comes at step 80, where
    /// the samples are: on the demo scene, 60 s on opencl, two runs each,
    /// 0.6-1.1 dB ahead at the same step between steps 400 and 750, and the
    /// same final PSNR within noise, 25.63 / 25.78 against 25.45 / 26.10.) One occupancy grid even for an unbounded box: on the
    /// built-in unbounded capture (96x72, 40 views, aabb_scale 8, cone
    /// angle 4 pixels, PoCL) one 64^3 grid beat every cascade rule tried,
    /// 18.92 dB at 600 steps against 16.2-19.0 dB with 1.3-3x the samples
    /// per ray, and 22.85 dB in 60 s against 21.13 at best (the table in
    /// docs/design.md, "Skipping what a scene does not need"). The grid is
    /// updated every 64 steps, not 16: an update evaluates the density at
    /// half the cells, 2^17 points for the 64^3 grid, as many as 16
    /// training steps of 2^13 samples, so at 16 steps it cost a third of
    /// every hash-grid forward. Every 64 steps it is a quarter of the
    /// training samples, instant-ngp's own ratio (2^20 points per update
    /// against 16 steps of 2^18). Measured on opencl (bench scene, 60 s,
    /// one run each): every 16 steps 135k samples/s and 27.93 dB, every 32
    /// 152k and 27.94 dB, every 64 156k and 28.02 dB. Twice instant-ngp's
    /// learning rate: on the demo scene, 60 s on opencl, whole-view test
    /// PSNR over 20 views, three runs each, 2e-2 gave 28.24 / 28.95 / 29.17
    /// dB in 967 / 1122 / 1204 steps against 26.23 / 27.78 / 28.03 in
    /// 869 / 1087 / 1166 at 1e-2, and 27.45 / 27.94 (1021 / 1127 steps) at
    /// 3e-2; 4096-sample steps at 1e-2 gave 25.82 / 26.00 in 1438 / 1488.
    /// At 300 s, one run each: 32.93 dB in 5321 steps at 2e-2, 33.10 in
    /// 5518 at 1e-2 (27.84 against 27.17 on their curves at 60 s).
    pub const CPU: Self = Self {
        batch_samples: 1 << 13,
        max_rays: 1 << 12,
        occupancy_res: 64,
        occupancy_start: 16,
        occupancy_start_samples: 2.5,
        occupancy_update_every: 64,
        occupancy_cascades: 1,
        steps_per_diagonal: 256.0,
        log2_hashmap_size: 17,
        learning_rate: 2e-2,
    };
}

impl MachineDefaults {
    /// The training settings `yamata train` uses with no flags.
    pub fn settings(&self) -> TrainSettings {
        TrainSettings {
            batch_samples: self.batch_samples,
            max_rays: self.max_rays,
            occupancy: Some(self.occupancy()),
            steps_per_diagonal: self.steps_per_diagonal,
            adam: AdamConfig { learning_rate: self.learning_rate, ..AdamConfig::default() },
            ..TrainSettings::default()
        }
    }

    /// The occupancy grid these defaults train with.
    pub fn occupancy(&self) -> OccupancySettings {
        OccupancySettings {
            res: self.occupancy_res,
            first_update: self.occupancy_start,
            start_samples_per_cell: self.occupancy_start_samples,
            update_every: self.occupancy_update_every,
            cascades: self.occupancy_cascades,
            ..OccupancySettings::default()
        }
    }

    /// instant-ngp's network for a scene of `aabb_scale`, with this
    /// machine's hash-table size.
    pub fn network(&self, aabb_scale: f64) -> NetworkConfig {
        let mut n = NetworkConfig::instant_ngp(aabb_scale);
        n.encoding.log2_hashmap_size = self.log2_hashmap_size;
        n
    }
}

/// The most samples (and rays) a step may take: see [`TrainSettings::validate`].
pub const MAX_BATCH_SAMPLES: u32 = 1 << 24;

impl TrainSettings {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(RunError::Settings(m));
        if self.batch_samples < 64 {
            return bad(format!("--batch-samples {} is below 64", self.batch_samples));
        }
        // The kernels index activations as u32: twice the batch (the
        // buffers' room) times the widest layer (128 floats) must stay
        // below 2^32 elements, so 2^24 samples at most.
        if self.batch_samples > MAX_BATCH_SAMPLES {
            return bad(format!("--batch-samples {} is above {MAX_BATCH_SAMPLES} (2^24: u32 activation indices)", self.batch_samples));
        }
        if self.max_rays < 1 || self.max_rays > MAX_BATCH_SAMPLES {
            return bad(format!("--max-rays {} is not in [1, {MAX_BATCH_SAMPLES}]", self.max_rays));
        }
        if !(0.0..=1.0).contains(&self.lr_decay_start) || self.lr_final_factor <= 0.0 || self.lr_final_factor > 1.0 || self.lr_final_factor.is_nan() {
            return bad(format!(
                "learning-rate decay start {} / final factor {} out of range",
                self.lr_decay_start, self.lr_final_factor
            ));
        }
        if !(self.steps_per_diagonal >= 1.0 && self.steps_per_diagonal <= 65536.0) {
            return bad(format!("--steps-per-diagonal {} is not in [1, 65536]", self.steps_per_diagonal));
        }
        if let Some(c) = self.cone_angle {
            if !(0.0..=1.0).contains(&c) {
                return bad(format!("--cone-angle {c} is not in [0, 1] (radians of step per unit of distance)"));
            }
        }
        if let Some(o) = &self.occupancy {
            if let Some(problem) = o.problem() {
                return bad(problem);
            }
            if !(o.start_samples_per_cell.is_finite() && (0.0..=1e6).contains(&o.start_samples_per_cell)) {
                return bad(format!("--occupancy-start-samples {}: expected 0 to 1e6 samples per cell", o.start_samples_per_cell));
            }
        }
        Ok(())
    }

    /// The learning-rate factor at `progress` in [0, 1] of the run.
    pub fn lr_factor(&self, progress: f64) -> f64 {
        let p = progress.clamp(0.0, 1.0);
        if p <= self.lr_decay_start || self.lr_decay_start >= 1.0 {
            return 1.0;
        }
        let f = (p - self.lr_decay_start) / (1.0 - self.lr_decay_start);
        self.lr_final_factor.powf(f)
    }
}

/// instant-ngp's cone angle, 1/256, is about this many pixel footprints
/// (1 / fx radians) of its 800-pixel views (fx ~ 1100): the default cone
/// of an unbounded box is this many footprints of the dataset's own views,
/// so a 100-pixel capture does not march 8x finer than its pixels. Measured
/// on the built-in unbounded capture (96x72, fx 132, 60 s on PoCL): 1/256
/// gave 275 samples per ray and 13.2 dB; see docs/design.md.
pub const CONE_PIXELS: f32 = 4.0;

/// What a run marches on a dataset: the box, its `aabb_scale`, the march
/// and the occupancy grid with its cascades resolved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarchPlan {
    pub scene: SceneBox,
    pub aabb_scale: f32,
    pub march: MarchSettings,
    pub occupancy: Option<OccupancySettings>,
}

impl TrainSettings {
    /// The box (the dataset's, or NDC), instant-ngp's march for it with
    /// `cone_angle` if set (else [`CONE_PIXELS`] pixel footprints of the
    /// median focal length for an unbounded box, uniform steps for a
    /// bounded one), and the grid with one cascade per doubling of
    /// `aabb_scale` unless set.
    pub fn march_plan(&self, train: &Dataset) -> MarchPlan {
        let scene = if self.ndc { SceneBox::ndc() } else { SceneBox::of_dataset(train) };
        let aabb_scale = if self.ndc { 1.0 } else { train.aabb_scale };
        let mut march = MarchSettings::for_scene(scene, aabb_scale, self.steps_per_diagonal);
        if aabb_scale > 1.0 {
            let mut focal: Vec<f32> = train.cameras.iter().map(|c| c.fx).filter(|f| f.is_finite() && *f > 0.0).collect();
            focal.sort_by(f32::total_cmp);
            if let Some(&f) = focal.get(focal.len() / 2) {
                march.cone_angle = CONE_PIXELS / f;
            }
        }
        if let Some(c) = self.cone_angle {
            march.cone_angle = c;
        }
        MarchPlan { scene, aabb_scale, march, occupancy: self.occupancy.map(|o| o.resolved(aabb_scale)) }
    }
}

impl MarchPlan {
    /// One line for the log: the grid's cascades and the march's steps.
    pub fn describe(&self) -> String {
        let grid = match self.occupancy {
            None => "no occupancy grid".to_string(),
            Some(o) if o.n_cascades() == 1 => format!("one {}^3 occupancy grid over the box", o.res),
            Some(o) => format!(
                "{} nested {}^3 occupancy cascades (aabb_scale {}: each twice the size of the last, the last the box)",
                o.n_cascades(),
                o.res,
                self.aabb_scale
            ),
        };
        let m = &self.march;
        let steps = if m.cone_angle > 0.0 {
            format!("cone angle {:.4}: steps of {:.3} to {:.3}", m.cone_angle, m.min_step, m.max_step)
        } else {
            format!("uniform steps of {:.4}", m.min_step)
        };
        format!("marching: {grid}; {steps}")
    }
}

/// One step's numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepStats {
    pub step: u64,
    pub loss: f32,
    pub rays: u32,
    /// Compacted samples that went through the network.
    pub samples: u32,
}

impl StepStats {
    pub fn samples_per_ray(&self) -> f64 {
        f64::from(self.samples) / f64::from(self.rays.max(1))
    }
}

/// A training run on one device.
pub struct Trainer {
    pub field: Field,
    pub settings: TrainSettings,
    pub views: Views,
    adam: Adam,
    loss: Loss,
    grad_results: TypedBuffer<f32>,
    grad_samples: TypedBuffer<f32>,
    grad_background: TypedBuffer<f32>,
    d_sigma: TypedBuffer<f32>,
    d_rgb: TypedBuffer<f32>,
    loss_out: TypedBuffer<f32>,
    /// Rays of the next step.
    n_rays: u32,
    step: u64,
    /// Samples trained on by this trainer (the occupancy grid's start); a
    /// resumed run starts over, but its restored grid has started already.
    samples_seen: u64,
    /// Factor on the scheduled learning rate: 1, lowered by each rollback
    /// after a divergence (see `run::train`).
    lr_scale: f64,
}

/// Rays of the first step: a guess of 16 samples per ray.
const FIRST_SAMPLES_PER_RAY: u32 = 16;

impl Trainer {
    pub fn new(device: Arc<dyn Device>, train: &Dataset, config: NetworkConfig, settings: TrainSettings) -> Result<Self> {
        settings.validate()?;
        let d = device.as_ref();
        let MarchPlan { scene, march, occupancy, .. } = settings.march_plan(train);
        // Cascades "auto" become the box's count here, so the checkpoint
        // records what was built.
        let settings = TrainSettings { occupancy, ..settings };
        // Room for twice the target: a step whose rays want more than the
        // target (before the ray count adapts) loses nothing.
        let max_samples = settings.batch_samples.saturating_mul(2);
        let max_rays = settings.max_rays;
        let mut field = Field::new(
            device.clone(),
            config,
            scene,
            march,
            settings.occupancy,
            settings.ndc,
            max_rays,
            max_samples,
            settings.seed,
        )?;
        field.reuse_encodings = settings.reuse_encodings;
        let adam = Adam::new(d, settings.adam, field.network.param_groups())?;
        let loss = Loss::new(d, settings.loss)?;
        let (r, s) = (max_rays as usize, max_samples as usize);
        Ok(Self {
            views: Views::upload(d, train)?,
            adam,
            loss,
            grad_results: TypedBuffer::zeroed(d, 4 * r)?,
            grad_samples: TypedBuffer::zeroed(d, 4 * s)?,
            grad_background: TypedBuffer::zeroed(d, 3 * r)?,
            d_sigma: TypedBuffer::zeroed(d, s)?,
            d_rgb: TypedBuffer::zeroed(d, 3 * s)?,
            loss_out: TypedBuffer::zeroed(d, 1)?,
            n_rays: (settings.batch_samples / FIRST_SAMPLES_PER_RAY).clamp(1, max_rays),
            step: 0,
            samples_seen: 0,
            lr_scale: 1.0,
            field,
            settings,
        })
    }

    pub fn step(&self) -> u64 {
        self.step
    }

    /// The factor on the scheduled learning rate (1 unless a divergence
    /// lowered it); saved in the checkpoint.
    pub fn lr_scale(&self) -> f64 {
        self.lr_scale
    }

    /// Takes effect at the next [`Trainer::set_progress`].
    pub fn set_lr_scale(&mut self, scale: f64) {
        self.lr_scale = scale;
    }

    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    fn device(&self) -> &dyn Device {
        self.field.device.as_ref()
    }

    /// The per-step seed: a hash of the run's seed and the step, so a run
    /// is repeatable (and a resumed run continues the same sequence).
    fn step_seed(&self, salt: u32) -> u32 {
        let s = self.settings.seed;
        pcg(pcg((s as u32) ^ pcg((s >> 32) as u32 ^ salt)) ^ self.step as u32)
    }

    /// Set the learning rate for a run `progress` in [0, 1] done.
    pub fn set_progress(&self, progress: f64) -> Result<()> {
        let lr = f64::from(self.settings.adam.learning_rate) * self.settings.lr_factor(progress) * self.lr_scale;
        self.adam
            .set_learning_rate(lr as f32)
            .map_err(|e| RunError::Settings(e.to_string()))
    }

    /// One training step (occupancy update included when due).
    pub fn train_step(&mut self) -> Result<StepStats> {
        if let Some(grid) = &self.field.grid {
            if grid.due(self.step, self.samples_seen) {
                let mut rec = Recording::new();
                grid.record_update(
                    &mut rec,
                    self.device(),
                    &self.field.network,
                    self.step,
                    self.field.march.grid_step,
                    self.step_seed(0x6f63),
                )?;
                rec.submit(self.device(), Default::default())?;
            }
        }
        let stats = self.record_and_run()?;
        self.step += 1;
        self.samples_seen += u64::from(stats.samples);
        if !stats.loss.is_finite() {
            return Err(RunError::Diverged { step: stats.step, loss: stats.loss });
        }
        // Next step's rays from this step's samples per ray (instant-ngp).
        let per_ray = stats.samples_per_ray().max(1.0);
        let want = (f64::from(self.settings.batch_samples) / per_ray).round() as u32;
        self.n_rays = want.clamp(1, self.field.max_rays());
        Ok(stats)
    }

    fn record_and_run(&self) -> Result<StepStats> {
        let dev = self.device();
        let f = &self.field;
        let n_rays = self.n_rays;
        let jitter = Some(self.step_seed(0x6a74));
        let background = match self.settings.background.color() {
            Some(c) => RayBackground::Fixed(c),
            None => RayBackground::Random,
        };
        let mut rec = Recording::new();
        f.generator.record(
            &mut rec,
            dev,
            &self.views,
            RaySource::Random { seed: self.step_seed(0x7261) },
            background,
            f.ndc,
            0,
            n_rays,
            f.batch.ray_buffers(),
        );
        let min_t = if self.settings.early_stop { DEFAULT_MIN_TRANSMITTANCE } else { 0.0 };
        let (marched, mut rec, reuse) = f.march_batch(rec, n_rays, jitter, self.settings.early_stop.then_some(min_t))?;
        let n = marched.samples;
        f.network.record_forward(
            &mut rec,
            dev,
            crate::model::network::NetworkBatch {
                positions: f.marcher.positions.buffer(),
                directions: f.marcher.directions.buffer(),
                n,
                sigma: f.batch.sigma.buffer(),
                rgb: f.batch.rgb.buffer(),
                reuse,
            },
        )?;
        f.marcher.record_pack(&mut rec, dev, f.batch.sigma.buffer(), f.batch.rgb.buffer(), n);
        let rays = f.packed_rays(n_rays, min_t);
        composite(&mut rec, dev, &f.compositor, &rays, f.batch.results.buffer());
        self.loss
            .record(
                &mut rec,
                &LossBatch {
                    pred: f.batch.results.buffer(),
                    pred_stride: 8,
                    target: f.batch.targets.buffer(),
                    weight: None,
                    grad: self.grad_results.buffer(),
                    grad_stride: 4,
                    n_rows: n_rays,
                    channels: 3,
                },
                self.loss_out.buffer(),
            )
            .map_err(RunError::Device)?;
        composite_backward(
            &mut rec,
            dev,
            &f.compositor,
            &rays,
            f.batch.results.buffer(),
            &CompositeGrads {
                d_results: self.grad_results.buffer(),
                d_samples: self.grad_samples.buffer(),
                d_background: self.grad_background.buffer(),
            },
        );
        f.marcher.record_unpack(&mut rec, dev, self.grad_samples.buffer(), self.d_sigma.buffer(), self.d_rgb.buffer(), n);
        f.network.record_backward(
            &mut rec,
            dev,
            f.marcher.positions.buffer(),
            n,
            self.d_sigma.buffer(),
            self.d_rgb.buffer(),
        )?;
        self.adam.record_step(&mut rec, dev);
        rec.submit(dev, Default::default())?;
        let mut bytes = [0u8; 4];
        dev.read(self.loss_out.buffer(), 0, &mut bytes)?;
        Ok(StepStats { step: self.step, loss: f32::from_le_bytes(bytes), rays: n_rays, samples: n })
    }

    /// Restore the step counter and the next ray count (resume).
    pub(crate) fn restore_progress(&mut self, step: u64, n_rays: u32, samples_seen: u64) {
        self.step = step;
        self.n_rays = n_rays.clamp(1, self.field.max_rays());
        self.samples_seen = samples_seen;
    }

    /// Samples trained on so far.
    pub fn samples_seen(&self) -> u64 {
        self.samples_seen
    }

    pub(crate) fn next_rays(&self) -> u32 {
        self.n_rays
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lr_schedule_is_flat_then_decays_to_the_final_factor() {
        let s = TrainSettings::default();
        assert_eq!(s.lr_factor(0.0), 1.0);
        assert_eq!(s.lr_factor(0.6), 1.0);
        assert!((s.lr_factor(0.8) - 0.1f64.powf(0.5)).abs() < 1e-12);
        assert!((s.lr_factor(1.0) - 0.1).abs() < 1e-12);
        assert!((s.lr_factor(7.0) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn bad_settings_name_the_setting() {
        let s = TrainSettings { batch_samples: 3, ..TrainSettings::default() };
        assert!(s.validate().unwrap_err().to_string().contains("--batch-samples"));
        let s = TrainSettings { cone_angle: Some(-0.1), ..TrainSettings::default() };
        assert!(s.validate().unwrap_err().to_string().contains("--cone-angle"));
    }

    fn dataset(aabb_scale: f32, focals: &[f32]) -> Dataset {
        let camera = |fx| crate::dataset::Camera {
            c2w: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
            fx,
            fy: fx,
            cx: 0.5,
            cy: 0.5,
            distortion: Default::default(),
        };
        Dataset {
            width: 1,
            height: 1,
            images: Vec::new(),
            cameras: focals.iter().map(|&f| camera(f)).collect(),
            aabb_scale,
            scale: 0.33,
            offset: [0.5; 3],
        }
    }

    #[test]
    fn an_unbounded_box_cone_steps_by_four_pixels_and_nests_its_grids() {
        let s = TrainSettings::default();
        // Bounded: uniform steps, one grid.
        let p = s.march_plan(&dataset(1.0, &[100.0]));
        assert_eq!((p.march.cone_angle, p.occupancy.map(|o| o.cascades)), (0.0, Some(1)));
        assert!(p.describe().contains("one 128^3 occupancy grid"), "{}", p.describe());
        // aabb_scale 8: the median focal's four pixels, four cascades.
        let p = s.march_plan(&dataset(8.0, &[50.0, 200.0, 100.0]));
        assert_eq!(p.march.cone_angle, CONE_PIXELS / 100.0);
        assert_eq!(p.occupancy.map(|o| o.cascades), Some(4));
        assert!(p.describe().contains("4 nested 128^3 occupancy cascades"), "{}", p.describe());
        // instant-ngp's 800-pixel views: about its 1/256.
        let ngp = s.march_plan(&dataset(16.0, &[1111.0])).march.cone_angle;
        assert!((ngp * 256.0 - 1.0).abs() < 0.1, "{ngp}");
        // Set: kept.
        let set = TrainSettings { cone_angle: Some(0.0), occupancy: Some(OccupancySettings { cascades: 1, ..OccupancySettings::default() }), ..s };
        let p = set.march_plan(&dataset(8.0, &[100.0]));
        assert_eq!((p.march.cone_angle, p.occupancy.map(|o| o.cascades)), (0.0, Some(1)));
    }
}
