//! End-to-end training on every backend (issue 4): the built-in analytic
//! scene at 32x32, a small instant-ngp model trained for a fixed number of
//! steps with a fixed seed through `nerf::job::train` (the CLI's path: data
//! loading, the trainer, the curve, the checkpoint, the evaluation and
//! `metrics.json`), then the test split rendered on a white background.
//!
//! Like the conformance suite, the same body runs per backend; without a
//! driver a backend's test prints why and passes, except in CI
//! (`CI=true`), where every backend must run.

use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_conformance::cases::every_backend_required;
use yamata_nerf::dataset::{Background, Dataset, Split};
use yamata_nerf::job::{self, Budget, TrainJob};
use yamata_nerf::march::OccupancySettings;
use yamata_nerf::model::network::NetworkConfig;
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};
use yamata_nerf::train::{TrainSettings, Trainer};

/// The tiny scene: 32x32, 8 training views, 1 val, 3 test views.
const SCENE: SceneOptions = SceneOptions { width: 32, height: 32, n_train: 8, n_val: 1, n_test: 3, seed: 7 };
const SEED: u64 = 0x5eed;
const STEPS: u64 = 300;

/// The scene, rendered once per test process. A static is never dropped,
/// so the folder lives under cargo's per-target scratch dir
/// (`CARGO_TARGET_TMPDIR`) rather than the system temp dir; the random name
/// keeps concurrent test processes apart.
fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new()
            .prefix("train_tiny-scene-")
            .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
            .unwrap();
        write_nerf_synthetic(dir.path(), SCENE).unwrap();
        dir
    })
    .path()
}

/// The first device of `backend`, or why there is none (a panic in CI).
fn device(backend: BackendKind, what: &str) -> Option<Arc<dyn Device>> {
    match yamata::probe(backend) {
        Ok(devices) if !devices.is_empty() => Some(devices[0].clone()),
        other => {
            let why = other.err().map_or("no device".to_string(), |e| e.to_string());
            assert!(!every_backend_required(), "{backend} is required in CI but unavailable: {why}");
            eprintln!("skipping {what} on {backend}: {why}");
            None
        }
    }
}

/// instant-ngp's network shrunk to the tiny scene: 8 levels from 16 to 256
/// cells per axis (the images have 32 pixels across, so finer levels would
/// only add parameters no ray can see), 2^14 entries per level.
fn tiny_network() -> NetworkConfig {
    let mut c = NetworkConfig::instant_ngp(1.0);
    c.encoding.n_levels = 8;
    c.encoding.log2_hashmap_size = 14;
    c.encoding.max_resolution = Some(256.0);
    c.density.n_input_dims = c.encoding.n_levels * c.encoding.n_features_per_level;
    c
}

/// The CLI's defaults with a small batch: 4096 samples (at most 2048 rays)
/// a step, a 32^3 occupancy grid and 256 march steps along the diagonal.
fn tiny_settings() -> TrainSettings {
    TrainSettings {
        batch_samples: std::env::var("TT_BATCH").map_or(4096, |v| v.parse().unwrap()),
        max_rays: 2048,
        occupancy: Some(OccupancySettings { res: 32, ..OccupancySettings::default() }),
        steps_per_diagonal: 256.0,
        seed: SEED,
        ..TrainSettings::default()
    }
}

fn load(split: Split) -> Dataset {
    job::load_split(scene(), split, 1).unwrap()
}

fn train_tiny(backend: BackendKind) {
    let Some(device) = device(backend, "train_tiny") else { return };
    let out = tempfile::tempdir().unwrap();
    let train = load(Split::Train);
    let test = load(Split::Test);
    let white = Background::White.color().unwrap();

    // The untrained model, same seed, evaluated the same way.
    let untrained = Trainer::new(device.clone(), &train, tiny_network(), tiny_settings()).unwrap();
    let before = job::evaluate(&untrained.field, &test, None, white, &out.path().join("untrained")).unwrap();
    drop(untrained);

    let run = TrainJob {
        data: scene().to_path_buf(),
        out: out.path().to_path_buf(),
        budget: Budget::Steps(std::env::var("TT_STEPS").map_or(STEPS, |v| v.parse().unwrap())),
        settings: tiny_settings(),
        network: Some(tiny_network()),
        downscale: 1,
        eval_split: Split::Test,
        eval_background: Background::White,
        eval_views: None,
        checkpoint_every: None,
        curve_points: 10,
        curve_rays: 512,
        resume: false,
        backend: backend.to_string(),
        device: device.info().name.clone(),
    };
    let t0 = Instant::now();
    let m = job::train(device.clone(), &run, &mut |_| {}).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "{backend:<7} untrained {:.2} dB -> {:.2} dB (SSIM {:.3}) after {} steps: {:.1} s training, {:.1} s total, \
         {:.1} samples/ray, {:.0} rays/s, final loss {:.4e}, occupied {:?}",
        before.psnr,
        m.psnr,
        m.ssim,
        m.steps,
        m.train_seconds,
        wall,
        m.samples_per_ray,
        m.rays_per_second,
        m.final_loss,
        m.occupied_fraction,
    );
    for c in &m.curve { println!("  step {} {:.1}s psnr {:.2} loss {:.4}", c.step, c.seconds, c.psnr, c.loss); }
    assert_eq!(m.steps, STEPS);
    assert!(m.psnr > before.psnr);
}

macro_rules! per_backend {
    ($($backend:ident => $kind:expr),* $(,)?) => {$(
        mod $backend {
            use super::*;
            #[test] fn trains_the_tiny_scene() { train_tiny($kind) }
        }
    )*};
}

per_backend! {
    vulkan => BackendKind::Vulkan,
    wgpu => BackendKind::Wgpu,
    opencl => BackendKind::OpenCl,
    cpu => BackendKind::Cpu,
}
