//! Training with parameters stored in f16 (issue 10, item 6): the hash
//! table (`table_precision: f16`) or both MLPs' weights (`weight_precision:
//! f16`). The tiny scene of tests/tests/train_tiny.rs (the same network,
//! settings, seed and step budget) trained through `nerf::run::train` with
//! the f16 storage and with f32 on the same device, and the f16 run's
//! checkpoint reloaded (the loader uploads the f32 master copy, which must
//! refresh the f16 one the kernels read).
//!
//! Run on opencl (PoCL, the fast CPU driver) and the cpu reference; the
//! f16 kernels of vulkan and wgpu are the conformance rows
//! `hash_grid.forward f16 table*` and `mlp.* f16 weights` (each including
//! one after an Adam step).
//! Without a driver a backend's test prints why and passes, except in CI
//! (`CI=true`).

use std::path::Path;
use std::sync::OnceLock;

use yamata::BackendKind;
use yamata_conformance::cases::device_or_skip;
use yamata_conformance::tiny;
use yamata_nerf::dataset::{Background, Split};
use yamata_nerf::model::hash_grid::TablePrecision;
use yamata_nerf::run::{self, Budget, Metrics, TrainJob};
use yamata_nerf::scene::write_nerf_synthetic;

const STEPS: u64 = 150;
/// The f16 storage may cost at most this much test PSNR against f32 after
/// the same steps. Measured (32x32, 16 views, 150 steps, seed 1337): f32
/// 14.91 dB (cpu) and 14.92 dB (PoCL); f16 table 15.04 and 15.25 dB; f16
/// weights 14.90 and 14.92 dB. Each stored value is within 2^-10 of itself, below what 150
/// steps of Adam at lr 1e-2 resolve, so the runs differ by rounding
/// carried through training, either way; 0.5 dB down would be a loss the
/// storage caused.
const MAX_PSNR_LOSS_DB: f64 = 0.5;

fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new().prefix("train_f16-scene-").tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        write_nerf_synthetic(dir.path(), tiny::SCENE).unwrap();
        dir
    })
    .path()
}

/// What is stored in f16.
#[derive(Clone, Copy, Debug)]
enum Half {
    Table,
    Weights,
}

fn train(device: &std::sync::Arc<dyn yamata_compute::Device>, half: Option<Half>, out: &Path) -> Metrics {
    let mut network = tiny::network();
    match half {
        Some(Half::Table) => network.encoding.table_precision = TablePrecision::F16,
        Some(Half::Weights) => {
            network.density.weight_precision = TablePrecision::F16;
            network.color.weight_precision = TablePrecision::F16;
        }
        None => {}
    }
    let job = TrainJob {
        curve_points: 2,
        curve_rays: 512,
        ..TrainJob::new(scene(), out, Budget::Steps(STEPS), tiny::settings(), Some(network), device.info())
    };
    run::train(device.clone(), &job, &mut |_| {}).unwrap()
}

fn trains_with_f16(backend: BackendKind, what: Half) {
    let Some(device) = device_or_skip(backend, "train_f16") else { return };
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let full = train(&device, None, dirs[0].path());
    let half = train(&device, Some(what), dirs[1].path());
    println!(
        "{backend}: {STEPS} steps, test PSNR f32 {:.3} dB, f16 {what:?} {:.3} dB ({:+.3}); {:.1} vs {:.1} s training",
        full.psnr,
        half.psnr,
        half.psnr - full.psnr,
        full.train_seconds,
        half.train_seconds
    );
    assert_eq!((full.steps, half.steps), (STEPS, STEPS));
    assert!(
        half.psnr >= full.psnr - MAX_PSNR_LOSS_DB,
        "{backend}: f16 {what:?}: {:.2} dB is more than {MAX_PSNR_LOSS_DB} dB below f32's {:.2} dB",
        half.psnr,
        full.psnr
    );

    // The checkpoint keeps the precision and renders what the run did.
    let (field, meta) = run::load_field(device, dirs[1].path()).unwrap();
    assert_eq!(meta.step, STEPS);
    let network = &field.network;
    match what {
        Half::Table => {
            assert_eq!(network.hash_grid().config().table_precision, TablePrecision::F16);
            assert!(network.hash_grid().half_table().is_some());
        }
        Half::Weights => {
            for mlp in [network.density_mlp(), network.color_mlp()] {
                assert_eq!(mlp.config().weight_precision, TablePrecision::F16);
                assert!(mlp.half_params().is_some());
            }
        }
    }
    let test = run::load_split(scene(), Split::Test, 1).unwrap();
    let white = Background::White.color().unwrap();
    let again = run::evaluate(&field, &test, None, white, &dirs[1].path().join("reloaded")).unwrap();
    assert!(
        (again.psnr - half.psnr).abs() < 1e-3,
        "{backend}: the reloaded f16 {what:?} checkpoint renders {:.4} dB, the trained model {:.4} dB",
        again.psnr,
        half.psnr
    );
}

#[test]
fn opencl_trains_with_an_f16_table() {
    trains_with_f16(BackendKind::OpenCl, Half::Table)
}

#[test]
fn cpu_trains_with_an_f16_table() {
    trains_with_f16(BackendKind::Cpu, Half::Table)
}

#[test]
fn opencl_trains_with_f16_weights() {
    trains_with_f16(BackendKind::OpenCl, Half::Weights)
}

#[test]
fn cpu_trains_with_f16_weights() {
    trains_with_f16(BackendKind::Cpu, Half::Weights)
}
