//! The tiny training setup the end-to-end tests share (`train_tiny`,
//! `train_emulated_atomics`): the built-in scene at 32x32, a small
//! instant-ngp network and small steps.

use yamata_nerf::march::OccupancySettings;
use yamata_nerf::model::network::NetworkConfig;
use yamata_nerf::scene::SceneOptions;
use yamata_nerf::train::TrainSettings;

/// The tiny scene: 32x32, 16 training views, 1 val, 3 test views. 16
/// rather than 8 training views: a step draws random pixels from all
/// views, so more views cost nothing per step, and with 8 the test views
/// are poorly constrained (measured on PoCL after 200 steps, before the
/// occupancy grid skipped its step-0 update: 15.3 dB with 8 views, 17.0 dB
/// with 16, 17.0 dB with 32).
pub const SCENE: SceneOptions = SceneOptions { width: 32, height: 32, n_train: 16, n_val: 1, n_test: 3, seed: 7 };
/// The training seed of every tiny run.
pub const SEED: u64 = 0x5eed;

/// instant-ngp's network shrunk to the tiny scene: 8 levels from 16 to 256
/// cells per axis (the images are 32 pixels across, so finer levels would
/// only add parameters no ray resolves), 2^14 entries per level.
pub fn network() -> NetworkConfig {
    let mut c = NetworkConfig::instant_ngp(1.0);
    c.encoding.n_levels = 8;
    c.encoding.log2_hashmap_size = 14;
    c.encoding.max_resolution = Some(256.0);
    c.density.n_input_dims = c.encoding.n_levels * c.encoding.n_features_per_level;
    c
}

/// The CLI's defaults with a small batch: 2048 compacted samples (at most
/// 2048 rays) a step, a 32^3 occupancy grid, 256 march steps along the
/// diagonal. 2048 rather than 4096 samples: PoCL reached the same PSNR per
/// step with either (16.4 vs 16.7 dB after 400 steps) in half the time.
pub fn settings() -> TrainSettings {
    TrainSettings {
        batch_samples: 2048,
        max_rays: 2048,
        occupancy: Some(OccupancySettings { res: 32, ..OccupancySettings::default() }),
        steps_per_diagonal: 256.0,
        seed: SEED,
        ..TrainSettings::default()
    }
}
