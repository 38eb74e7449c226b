//! The training flags `train` and `demo` share, the instant-ngp hold-out
//! flags `train`, `eval` and `render` share, and what they turn into: the
//! run's settings, its network and its job.

use std::path::PathBuf;

use anyhow::Context;
use yamata_nerf::dataset::{Background, NgpSplit, Split};
use yamata_nerf::march::OccupancySettings;
use yamata_nerf::model::adam::AdamConfig;
use yamata_nerf::model::loss::{LossConfig, DEFAULT_HUBER_DELTA};
use yamata_nerf::model::network::{ModelConfig, NetworkConfig};
use yamata_nerf::model::hash_grid::TablePrecision;
use yamata_nerf::run::{Budget, TrainJob};
use yamata_nerf::train::{MachineDefaults, TrainSettings};

/// `--background`: `auto`, or a fixed choice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BackgroundArg {
    Auto,
    Fixed(Background),
}

impl std::str::FromStr for BackgroundArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            Ok(BackgroundArg::Auto)
        } else {
            s.parse().map(BackgroundArg::Fixed).map_err(|e: String| format!("{e}, or auto"))
        }
    }
}

impl BackgroundArg {
    pub fn fixed(self) -> Option<Background> {
        match self {
            BackgroundArg::Auto => None,
            BackgroundArg::Fixed(b) => Some(b),
        }
    }

    /// The background for training on `train`, and a line saying why.
    pub fn resolve(self, train: &yamata_nerf::dataset::Dataset) -> (Background, String) {
        match self {
            BackgroundArg::Fixed(b) => (b, format!("training background: {} (--background)", b.name())),
            BackgroundArg::Auto => {
                let b = Background::default_for(train);
                let why = match b {
                    Background::Random => "random (auto: the images have transparent pixels)".to_string(),
                    other => format!("{} (auto: no transparent pixel, so the images' backdrop: the median of their border pixels)", other.name()),
                };
                (b, format!("training background: {why}"))
            }
        }
    }
}

/// Training settings shared by `train` and `demo`.
#[derive(clap::Args, Clone, Debug)]
pub struct SettingsArgs {
    /// Compacted samples per step the ray count adapts to [default: 2^18
    /// on a GPU, 2^13 on a CPU driver].
    #[arg(long)]
    pub batch_samples: Option<u32>,
    /// Rays per step at most [default: 2^18 on a GPU, 2^12 on a CPU driver].
    #[arg(long)]
    pub max_rays: Option<u32>,
    /// March every step in the box (ablation).
    #[arg(long)]
    pub no_occupancy: bool,
    /// Composite every sample (no early termination at T < 1e-4; ablation).
    #[arg(long)]
    pub no_early_stop: bool,
    /// March empty space cell by cell instead of leaving empty blocks of
    /// the occupancy grid's mip levels in one step (ablation: with uniform
    /// steps the same samples, more steps).
    #[arg(long)]
    pub no_mip_skip: bool,
    /// Encode again the samples the occlusion pass's density-only
    /// evaluation already encoded, instead of copying their encodings
    /// (ablation: the same bits, more hash-grid work).
    #[arg(long)]
    pub no_encoding_reuse: bool,
    /// Occupancy grid cells per axis [default: 128 on a GPU, 64 on a CPU driver].
    #[arg(long)]
    pub occupancy_res: Option<u32>,
    /// The occupancy grid's first update's earliest step; every cell is
    /// marched until then [default: 16].
    #[arg(long)]
    pub occupancy_start: Option<u32>,
    /// ...and the training samples per grid cell it waits for: culling
    /// starts when the field has seen enough, whatever the batch or the
    /// backend's speed [default: 2 on a GPU, 2.5 on a CPU driver].
    #[arg(long)]
    pub occupancy_start_samples: Option<f32>,
    /// Training steps between occupancy-grid updates (each evaluates the
    /// density at half the cells) [default: 16 on a GPU, 64 on a CPU driver].
    #[arg(long)]
    pub occupancy_update_every: Option<u32>,
    /// Nested occupancy grids of --occupancy-res^3 cells each, every one
    /// twice the size of the last (instant-ngp's cascades); 0: one per
    /// doubling of the dataset's aabb_scale (1 for a bounded scene, 4 for
    /// aabb_scale 8) [default: 0 on a GPU, 1 (one grid over the box) on a
    /// CPU driver, where it measured better].
    #[arg(long)]
    pub occupancy_cascades: Option<u32>,
    /// Training background: white, black, random, #rrggbb, or auto:
    /// random when some training pixel is transparent, else the images'
    /// backdrop colour (the median of their border pixels).
    #[arg(long, default_value = "auto")]
    pub background: BackgroundArg,
    /// Background of the evaluation (fixed).
    #[arg(long, default_value = "white")]
    pub eval_background: Background,
    /// Split evaluated at the end.
    #[arg(long, default_value = "test", value_parser = parse_split)]
    pub split: Split,
    /// Evaluate only the first N views of the split.
    #[arg(long)]
    pub eval_views: Option<usize>,
    /// huber or l2.
    #[arg(long, default_value = "huber")]
    pub loss: String,
    /// Adam's learning rate [default: instant-ngp's 1e-2 on a GPU, 2e-2 on
    /// a CPU driver].
    #[arg(long)]
    pub lr: Option<f32>,
    #[arg(long, default_value_t = 1337)]
    pub seed: u64,
    /// Forward-facing scene: march in normalised device coordinates.
    #[arg(long)]
    pub ndc: bool,
    /// Integer image downscale factor.
    #[arg(long, default_value_t = 1)]
    pub downscale: u32,
    #[command(flatten)]
    pub holdout: HoldoutArgs,
    /// Steps between checkpoints (besides --checkpoint-seconds; a run is
    /// always saved before its first step and at its end).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Wall-clock seconds between checkpoints; 0: none but the first and
    /// the last.
    #[arg(long, default_value_t = 60.0)]
    pub checkpoint_seconds: f64,
    /// Points on the PSNR-vs-seconds curve.
    #[arg(long, default_value_t = 30)]
    pub curve_points: u32,
    /// Test rays per curve point, from the evaluated views: every pixel of
    /// them when they have no more, else this many fixed random pixels
    /// through their centers (on a demo run the estimate's 10th to 90th
    /// percentiles spanned 3.2 dB at 2048 pixels, 1.5 at 8192, 0.9 at
    /// 32768).
    #[arg(long, default_value_t = 16384)]
    pub curve_rays: u32,
    /// Smallest march steps along the scene box's diagonal [default:
    /// instant-ngp's 1024 on a GPU, 256 on a CPU driver].
    #[arg(long)]
    pub steps_per_diagonal: Option<f32>,
    /// Cone stepping: the march step grows as distance x this angle, from
    /// the smallest step up to 16 x aabb_scale of them [default: instant-ngp's 1/256 = 0.0039 for an
    /// unbounded scene (aabb_scale > 1), 0 (uniform steps) for a bounded one].
    #[arg(long)]
    pub cone_angle: Option<f32>,
    /// log2 of hash-table entries per level [default: instant-ngp's 19 on
    /// a GPU, 17 on a CPU driver; a --config's value wins over the default].
    #[arg(long)]
    pub log2_hashmap_size: Option<u32>,
    /// How the hash table the forward reads is stored: f32, or f16 (half
    /// the bytes, each value rounded to within 2^-10 of itself; the
    /// optimizer keeps an f32 master copy) [default: f32; a --config's
    /// `table_precision` wins over the default].
    #[arg(long, value_parser = parse_precision)]
    pub table_precision: Option<TablePrecision>,
    /// How both MLPs' weights are stored for the kernels: f32, or f16 (each
    /// weight rounded to within 2^-10 of itself, the arithmetic f32; the
    /// optimizer keeps an f32 master copy) [default: f32; a --config's
    /// `weight_precision` wins over the default].
    #[arg(long, value_parser = parse_precision)]
    pub weight_precision: Option<TablePrecision>,
}

pub fn parse_precision(s: &str) -> Result<TablePrecision, String> {
    s.parse()
}

impl SettingsArgs {
    /// The job these settings describe (not resuming).
    pub fn job(
        &self,
        data: &std::path::Path,
        out: &std::path::Path,
        budget: Budget,
        config: Option<&ModelConfig>,
        network: NetworkConfig,
        info: &yamata::DeviceInfo,
    ) -> anyhow::Result<TrainJob> {
        if self.checkpoint_every == Some(0) {
            anyhow::bail!("--checkpoint-every 0: expected at least 1 step");
        }
        Ok(TrainJob {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            budget,
            settings: self.settings(config, &MachineDefaults::for_device(info))?,
            network: Some(network),
            downscale: self.downscale,
            allow_outside_paths: self.holdout.allow_outside_paths,
            ngp_split: self.holdout.split()?,
            eval_split: self.split,
            eval_background: self.eval_background,
            eval_views: self.eval_views,
            checkpoint_every: self.checkpoint_every,
            checkpoint_seconds: match self.checkpoint_seconds {
                s if s == 0.0 => None,
                s if s.is_finite() && s > 0.0 => Some(s),
                s => anyhow::bail!("--checkpoint-seconds {s}: expected a positive number of seconds, or 0 for none"),
            },
            stop: None,
            curve_points: self.curve_points,
            curve_rays: self.curve_rays,
            resume: false,
            backend: info.backend.to_string(),
            device: info.name.clone(),
        })
    }
}

/// How a one-file instant-ngp dataset is split into train and val/test.
#[derive(clap::Args, Clone, Debug)]
pub struct HoldoutArgs {
    /// instant-ngp data: hold out every Nth frame for val/test.
    #[arg(long, default_value_t = 8, conflicts_with = "holdout_fraction")]
    pub holdout_every: u32,
    /// instant-ngp data: hold out the last fraction of the frames instead.
    #[arg(long)]
    pub holdout_fraction: Option<f32>,
    /// Read frames whose `file_path` leaves the dataset folder (absolute,
    /// `..`, or a symbolic link out of it).
    #[arg(long)]
    pub allow_outside_paths: bool,
}

impl HoldoutArgs {
    /// The loader options for `downscale`.
    pub fn load_options(&self, downscale: u32) -> yamata_nerf::dataset::LoadOptions {
        yamata_nerf::dataset::LoadOptions { downscale, allow_outside_paths: self.allow_outside_paths }
    }

    pub fn split(&self) -> anyhow::Result<NgpSplit> {
        match self.holdout_fraction {
            Some(f) if f > 0.0 && f < 1.0 => Ok(NgpSplit::HeldOutFraction(f)),
            Some(f) => anyhow::bail!("--holdout-fraction {f} is not in (0, 1)"),
            None if self.holdout_every >= 2 => Ok(NgpSplit::EveryNth(self.holdout_every)),
            None => anyhow::bail!("--holdout-every {} must be at least 2", self.holdout_every),
        }
    }
}

pub fn parse_split(s: &str) -> Result<Split, String> {
    match s {
        "train" => Ok(Split::Train),
        "val" => Ok(Split::Val),
        "test" => Ok(Split::Test),
        _ => Err(format!("`{s}`: expected train, val or test")),
    }
}

impl SettingsArgs {
    pub fn settings(&self, config: Option<&ModelConfig>, m: &MachineDefaults) -> anyhow::Result<TrainSettings> {
        let mut loss = match self.loss.to_ascii_lowercase().as_str() {
            "huber" => LossConfig::Huber { delta: DEFAULT_HUBER_DELTA },
            "l2" => LossConfig::L2,
            other => anyhow::bail!("--loss `{other}`: expected huber or l2"),
        };
        let machine = m.settings();
        let mut adam = AdamConfig { learning_rate: self.lr.unwrap_or(machine.adam.learning_rate), ..machine.adam };
        if let Some(c) = config {
            if let Some(l) = c.loss {
                loss = l;
            }
            if let Some(o) = c.optimizer {
                adam = o;
            }
        }
        let s = TrainSettings {
            batch_samples: self.batch_samples.unwrap_or(machine.batch_samples),
            max_rays: self.max_rays.unwrap_or(machine.max_rays),
            occupancy: (!self.no_occupancy).then_some(OccupancySettings {
                res: self.occupancy_res.unwrap_or(m.occupancy_res),
                first_update: self.occupancy_start.unwrap_or(m.occupancy_start),
                start_samples_per_cell: self.occupancy_start_samples.unwrap_or(m.occupancy_start_samples),
                cascades: self.occupancy_cascades.unwrap_or(m.occupancy_cascades),
                update_every: self.occupancy_update_every.unwrap_or(m.occupancy_update_every),
                mip_skip: !self.no_mip_skip,
                ..m.occupancy()
            }),
            early_stop: !self.no_early_stop,
            reuse_encodings: !self.no_encoding_reuse,
            background: self.background.fixed().unwrap_or(Background::Random),
            loss,
            adam,
            seed: self.seed,
            ndc: self.ndc,
            steps_per_diagonal: self.steps_per_diagonal.unwrap_or(machine.steps_per_diagonal),
            cone_angle: self.cone_angle,
            ..machine
        };
        s.validate()?;
        Ok(s)
    }
}

/// The network: `--config`, else instant-ngp's for the scene with the
/// machine's table size; `--log2-hashmap-size` and `--table-precision` win
/// over both.
pub fn network(
    config: Option<&ModelConfig>,
    aabb_scale: f64,
    settings: &SettingsArgs,
    m: &MachineDefaults,
) -> anyhow::Result<NetworkConfig> {
    let mut n = match config {
        Some(c) => c.network.clone(),
        None => m.network(aabb_scale),
    };
    if let Some(t) = settings.log2_hashmap_size {
        n.encoding.log2_hashmap_size = t;
    }
    if let Some(p) = settings.table_precision {
        n.encoding.table_precision = p;
    }
    if let Some(p) = settings.weight_precision {
        n.density.weight_precision = p;
        n.color.weight_precision = p;
    }
    n.encoding.validate().context("--log2-hashmap-size")?;
    Ok(n)
}

/// The `--config` file; an error names the file and the field's path.
pub fn read_config(path: Option<&PathBuf>) -> anyhow::Result<Option<ModelConfig>> {
    let Some(p) = path else { return Ok(None) };
    let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
    let config = ModelConfig::from_json(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    Ok(Some(config))
}
