//! A run's state as a [`Checkpoint`]: the weights, Adam's moments and the
//! occupancy grid as tensors; configs, normalisation, counters and the
//! curve so far as JSON (`meta`).

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use yamata_compute::Device;

use super::{Field, Result, RunError, TrainSettings, Trainer};
use crate::checkpoint::{Checkpoint, CheckpointError, Tensor, JSON_FILE};
use crate::dataset::{Background, Dataset};
use crate::eval::CurvePoint;
use crate::march::{MarchSettings, OccupancySettings, SceneBox};
use crate::model::adam::AdamConfig;
use crate::model::loss::LossConfig;
use crate::model::network::NetworkConfig;

/// What `meta` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    /// instant-ngp's JSON layout.
    pub network: Value,
    pub scene: SceneBox,
    pub march: MarchMeta,
    pub ndc: bool,
    pub occupancy: Option<OccupancySettings>,
    pub occupancy_updates: u64,
    /// The step of the grid's last update (absent before it was saved:
    /// the updates came at multiples of `update_every`).
    #[serde(default)]
    pub occupancy_last_update: Option<u64>,
    /// Samples trained on so far, which the grid's first update waits for
    /// (absent before it was saved: 0).
    #[serde(default)]
    pub samples_seen: u64,
    pub train: TrainMeta,
    pub step: u64,
    pub adam_step: u64,
    pub learning_rate: f32,
    /// The factor a divergence put on the scheduled learning rate
    /// (absent before rollbacks existed: 1).
    #[serde(default = "one")]
    pub lr_scale: f64,
    pub next_rays: u32,
    /// Filled by the caller: where the data came from, the backend, time
    /// so far and the curve so far (a resumed run continues them).
    pub run: RunInfo,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarchMeta {
    pub min_step: f32,
    pub max_step: f32,
    pub cone_angle: f32,
    pub max_samples: u32,
    pub grid_step: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainMeta {
    pub batch_samples: u32,
    pub max_rays: u32,
    pub early_stop: bool,
    pub background: String,
    pub loss: Value,
    pub adam: Value,
    pub seed: u64,
    pub lr_decay_start: f64,
    pub lr_final_factor: f64,
    pub steps_per_diagonal: f32,
    /// `--cone-angle` (absent in runs saved before it: the default).
    #[serde(default)]
    pub cone_angle: Option<f32>,
}

fn one() -> f64 {
    1.0
}

/// The caller's part of the state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub data: String,
    pub backend: String,
    pub device: String,
    pub train_seconds: f64,
    pub curve: Vec<CurvePoint>,
    /// Divergences rolled back so far.
    #[serde(default)]
    pub rollbacks: u32,
    /// [`Dataset::fingerprint`] of the training split (absent in runs
    /// saved before it existed: not checked).
    #[serde(default)]
    pub dataset_fingerprint: Option<String>,
    /// What the curve's points render (`curve::CurvePixels::describe`;
    /// absent in runs saved before it was recorded).
    #[serde(default)]
    pub curve_pixels: Option<String>,
}

fn bad(field: &str, expected: String) -> RunError {
    RunError::Checkpoint(Box::new(CheckpointError::BadField {
        path: JSON_FILE.into(),
        field: format!("meta.{field}"),
        expected,
    }))
}

impl RunMeta {
    pub fn from_checkpoint(ckpt: &Checkpoint) -> Result<RunMeta> {
        serde_json::from_value(ckpt.meta.clone()).map_err(|e| bad("*", format!("a yamata training state ({e})")))
    }

    pub fn network_config(&self) -> Result<NetworkConfig> {
        NetworkConfig::from_json(&self.network.to_string()).map_err(|e| bad("network", e.to_string()))
    }

    pub fn march_settings(&self) -> MarchSettings {
        MarchSettings {
            scene: self.scene,
            min_step: self.march.min_step,
            max_step: self.march.max_step,
            cone_angle: self.march.cone_angle,
            max_samples: self.march.max_samples,
            grid_step: self.march.grid_step,
        }
    }

    pub fn train_settings(&self) -> Result<TrainSettings> {
        let t = &self.train;
        Ok(TrainSettings {
            batch_samples: t.batch_samples,
            max_rays: t.max_rays,
            occupancy: self.occupancy,
            early_stop: t.early_stop,
            reuse_encodings: true,
            background: t.background.parse::<Background>().map_err(|e| bad("train.background", e))?,
            loss: LossConfig::from_value(&t.loss).map_err(|e| bad("train.loss", e.to_string()))?,
            adam: AdamConfig::from_value(&t.adam).map_err(|e| bad("train.adam", e.to_string()))?,
            seed: t.seed,
            ndc: self.ndc,
            lr_decay_start: t.lr_decay_start,
            lr_final_factor: t.lr_final_factor,
            steps_per_diagonal: t.steps_per_diagonal,
            cone_angle: t.cone_angle,
        })
    }
}

const HASH: &str = "hash_grid.params";
const DENSITY: &str = "density_mlp.params";
const COLOR: &str = "color_mlp.params";
const GRID_DENSITY: &str = "occupancy.density";
const GRID_BITS: &str = "occupancy.bits";

impl Field {
    fn save_tensors(&self, ckpt: &mut Checkpoint) -> Result<()> {
        let d = self.device.as_ref();
        let net = &self.network;
        let hash = net.hash_grid().read_params(d)?;
        ckpt.insert(HASH, Tensor::f32(vec![hash.len()], hash));
        let density = net.density_mlp().params(d)?;
        ckpt.insert(DENSITY, Tensor::f32(vec![density.len()], density));
        let color = net.color_mlp().params(d)?;
        ckpt.insert(COLOR, Tensor::f32(vec![color.len()], color));
        if let Some(g) = &self.grid {
            let dens = g.density.read(d)?;
            ckpt.insert(GRID_DENSITY, Tensor::f32(vec![dens.len()], dens));
            // The cells alone: the mip levels are pooled from them on restore.
            let mut bits = g.bits.read(d)?;
            bits.truncate(g.cell_words());
            ckpt.insert(GRID_BITS, Tensor::u32(vec![bits.len()], bits));
        }
        Ok(())
    }

    fn load_tensors(&self, ckpt: &Checkpoint, meta: &RunMeta) -> Result<()> {
        let d = self.device.as_ref();
        let net = &self.network;
        let hash = ckpt.f32(HASH, net.hash_grid().n_params())?;
        net.hash_grid().write_params(d, hash)?;
        net.density_mlp().set_params(d, ckpt.f32(DENSITY, net.density_mlp().n_params())?)?;
        net.color_mlp().set_params(d, ckpt.f32(COLOR, net.color_mlp().n_params())?)?;
        if let Some(g) = &self.grid {
            let n = g.n_cells() as usize;
            let (density, bits) = (ckpt.f32(GRID_DENSITY, n)?, ckpt.u32(GRID_BITS, n.div_ceil(32))?);
            g.restore(d, density, bits, meta.occupancy_updates, meta.occupancy_last_update)?;
        }
        Ok(())
    }

    /// A field for rendering from a saved run (`eval`, `render`): batch
    /// buffers of `max_rays` rays and twice as many samples per ray budget
    /// as the run trained with.
    pub fn from_checkpoint(device: Arc<dyn Device>, ckpt: &Checkpoint) -> Result<(Field, RunMeta)> {
        let meta = RunMeta::from_checkpoint(ckpt)?;
        let max_samples = meta.train.batch_samples.saturating_mul(2);
        let field = Field::new(
            device,
            meta.network_config()?,
            meta.scene,
            meta.march_settings(),
            meta.occupancy,
            meta.ndc,
            meta.train.max_rays,
            max_samples,
            meta.train.seed,
        )?;
        field.load_tensors(ckpt, &meta)?;
        Ok((field, meta))
    }
}

impl Trainer {
    /// The whole state; `run` is the caller's part.
    pub fn checkpoint(&self, run: RunInfo) -> Result<Checkpoint> {
        let s = &self.settings;
        let f = &self.field;
        let meta = RunMeta {
            network: f.network.config().to_value(),
            scene: f.scene,
            march: MarchMeta {
                min_step: f.march.min_step,
                max_step: f.march.max_step,
                cone_angle: f.march.cone_angle,
                max_samples: f.march.max_samples,
                grid_step: f.march.grid_step,
            },
            ndc: f.ndc,
            occupancy: s.occupancy,
            occupancy_updates: f.grid.as_ref().map_or(0, |g| g.updates()),
            occupancy_last_update: f.grid.as_ref().and_then(|g| g.last_update()),
            samples_seen: self.samples_seen(),
            train: TrainMeta {
                batch_samples: s.batch_samples,
                max_rays: s.max_rays,
                early_stop: s.early_stop,
                background: s.background.name().into(),
                loss: s.loss.to_value(),
                adam: s.adam.to_value(),
                seed: s.seed,
                lr_decay_start: s.lr_decay_start,
                lr_final_factor: s.lr_final_factor,
                steps_per_diagonal: s.steps_per_diagonal,
                cone_angle: s.cone_angle,
            },
            step: self.step(),
            adam_step: self.adam().step(),
            learning_rate: self.adam().learning_rate(),
            lr_scale: self.lr_scale(),
            next_rays: self.next_rays(),
            run,
        };
        let meta = serde_json::to_value(&meta).map_err(|e| bad("*", format!("serialisable ({e})")))?;
        let mut ckpt = Checkpoint::new(meta);
        f.save_tensors(&mut ckpt)?;
        let d = f.device.as_ref();
        for (i, _) in self.adam().groups().enumerate() {
            if let Some((m, r)) = self.adam().moments(i) {
                let m = m.read(d)?;
                ckpt.insert(format!("adam.{i}.m"), Tensor::f32(vec![m.len()], m));
                let r = r.read(d)?;
                ckpt.insert(format!("adam.{i}.r"), Tensor::f32(vec![r.len()], r));
            }
        }
        Ok(ckpt)
    }

    /// Save the state into `dir` (see [`crate::checkpoint`]), unless a
    /// tensor holds a non-finite value: then nothing is written, the last
    /// good checkpoint stays, and the error names the tensor.
    pub fn save(&self, dir: &Path, run: RunInfo) -> Result<()> {
        let ckpt = self.checkpoint(run)?;
        if let Some((tensor, index)) = first_non_finite(&ckpt) {
            return Err(RunError::NonFinite { step: self.step(), tensor, index });
        }
        ckpt.save(dir)?;
        Ok(())
    }

    /// Continue a saved run on `train` (the same dataset): every tensor and
    /// counter is restored, so the next step is the one that would have come.
    pub fn resume(device: Arc<dyn Device>, train: &Dataset, ckpt: &Checkpoint) -> Result<(Trainer, RunMeta)> {
        let meta = RunMeta::from_checkpoint(ckpt)?;
        let mut trainer = Trainer::new(device, train, meta.network_config()?, meta.train_settings()?)?;
        if trainer.field.scene != meta.scene {
            return Err(bad(
                "scene",
                format!("the box of this dataset ({:?}); the data differs from the run's", trainer.field.scene),
            ));
        }
        trainer.field.load_tensors(ckpt, &meta)?;
        let d = trainer.field.device.clone();
        for i in 0..trainer.adam().groups().count() {
            if let Some((m, r)) = trainer.adam().moments(i) {
                m.write(d.as_ref(), ckpt.f32(&format!("adam.{i}.m"), m.len())?)?;
                r.write(d.as_ref(), ckpt.f32(&format!("adam.{i}.r"), r.len())?)?;
            }
        }
        trainer.adam().set_step(meta.adam_step);
        trainer
            .adam()
            .set_learning_rate(meta.learning_rate)
            .map_err(|e| bad("learning_rate", e.to_string()))?;
        trainer.restore_progress(meta.step, meta.next_rays, meta.samples_seen);
        trainer.set_lr_scale(meta.lr_scale);
        Ok((trainer, meta))
    }
}

/// The first F32 tensor element that is NaN or infinite, by tensor name.
fn first_non_finite(ckpt: &Checkpoint) -> Option<(String, usize)> {
    ckpt.tensors.iter().find_map(|(name, t)| match &t.data {
        crate::checkpoint::TensorData::F32(v) => v.iter().position(|x| !x.is_finite()).map(|i| (name.clone(), i)),
        crate::checkpoint::TensorData::U32(_) => None,
    })
}
