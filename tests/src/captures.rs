//! The small built-in captures the end-to-end tests train on PoCL
//! (tests/tests/unbounded_capture.rs, tests/tests/masks.rs): the capture
//! size, the network (the tiny scene's), and one training run with fixed settings, so
//! the tests compare like with like and their measured numbers stay
//! comparable.

use std::path::Path;
use std::sync::Arc;

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_nerf::dataset::{Background, Split};
use yamata_nerf::march::OccupancySettings;
use yamata_nerf::run::{self, Budget, Metrics, TrainJob};
use yamata_nerf::scene::capture::{CaptureLens, CaptureOptions};
use yamata_nerf::train::TrainSettings;

use crate::cases::every_backend_required;

/// 48x36 views, 24 of them (21 to train on, 3 held out).
pub const CAPTURE: CaptureOptions = CaptureOptions { width: 48, height: 36, n_views: 24, n_points: 3000, seed: 11, lens: CaptureLens::Pinhole };

/// Smallest march steps along the box's diagonal per unit of
/// `aabb_scale` (instant-ngp's 1024 suits 800-pixel views): the unbounded
/// capture's box is 8x (the sky dome has radius 10), so a step is 0.33
/// units. Measured on PoCL (exact poses, 400 steps, before the cone
/// default): 256 gave ~90 samples per ray, so 2048 samples a step fed ~23
/// rays, and the runs learnt little (13.6 dB, SSIM 0.16); 16 gave ~130 rays
/// a step (13.8-14.2 dB, SSIM 0.39); now ~11 samples per ray.
pub const STEPS_PER_DIAGONAL: f32 = 16.0;

/// The training seed of every run (the tiny scene's).
pub use crate::tiny::SEED;

/// The first OpenCL device, or `None` with the reason printed (`what`: the
/// test's subject) on a machine without a driver; in CI (`CI=true`) every
/// backend must run, so there it panics instead.
pub fn opencl(what: &str) -> Option<Arc<dyn Device>> {
    match yamata::probe(BackendKind::OpenCl) {
        Ok(devices) if !devices.is_empty() => Some(devices[0].clone()),
        other => {
            let why = other.err().map_or("no device".to_string(), |e| e.to_string());
            assert!(!every_backend_required(), "opencl is required in CI but unavailable: {why}");
            eprintln!("skipping {what} on opencl: {why}");
            None
        }
    }
}

/// Trains on `data` for `steps` steps of 2048 samples with `cascades`
/// nested 32^3 occupancy grids (1: one grid over the box, the CPU drivers'
/// default; 0: one per doubling of `aabb_scale`) and the CLI's default
/// background for the data (the images' border colour when they are
/// opaque), and evaluates on its test split.
pub fn train(device: &Arc<dyn Device>, data: &Path, out: &Path, steps: u64, cascades: u32) -> Metrics {
    let ds = run::load_split(data, Split::Train, 1).unwrap();
    let background = Background::default_for(&ds);
    let settings = TrainSettings {
        batch_samples: 2048,
        max_rays: 2048,
        occupancy: Some(OccupancySettings { res: 32, cascades, ..OccupancySettings::default() }),
        steps_per_diagonal: STEPS_PER_DIAGONAL,
        background,
        seed: SEED,
        ..TrainSettings::default()
    };
    let job = TrainJob {
        eval_background: background,
        curve_points: 1,
        curve_rays: 256,
        // The tiny scene's network: these views are 48 pixels across.
        ..TrainJob::new(data, out, Budget::Steps(steps), settings, Some(crate::tiny::network()), device.info())
    };
    run::train(device.clone(), &job, &mut |_| {}).unwrap()
}
