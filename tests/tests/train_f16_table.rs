//! Training with the hash table stored in f16 (issue 10, item 6:
//! `table_precision: f16`): the tiny scene of tests/tests/train_tiny.rs
//! (the same network, settings, seed and step budget) trained through
//! `nerf::run::train` with the f16 table and with the f32 one on the same
//! device, and the f16 run's checkpoint reloaded (the loader uploads the
//! f32 master copy, which must refresh the f16 one the forward reads).
//!
//! Run on opencl (PoCL, the fast CPU driver) and the cpu reference; the
//! f16 kernels of vulkan and wgpu are the conformance rows
//! `hash_grid.forward f16 table*` (including one after an Adam step).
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
/// The f16 table may cost at most this much test PSNR against the f32 one
/// after the same steps. Measured (32x32, 16 views, 150 steps, seed 1337):
/// f32 table 14.91 dB on both; f16 table 15.04 dB (cpu) and 15.25 dB
/// (PoCL). Each stored value is within 2^-10 of itself, below what 150
/// steps of Adam at lr 1e-2 resolve, so the runs differ by rounding
/// carried through training, either way; 0.5 dB down would be a loss the
/// storage caused.
const MAX_PSNR_LOSS_DB: f64 = 0.5;

fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new().prefix("train_f16_table-scene-").tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        write_nerf_synthetic(dir.path(), tiny::SCENE).unwrap();
        dir
    })
    .path()
}

fn train(device: &std::sync::Arc<dyn yamata_compute::Device>, precision: TablePrecision, out: &Path) -> Metrics {
    let mut network = tiny::network();
    network.encoding.table_precision = precision;
    let job = TrainJob {
        curve_points: 2,
        curve_rays: 512,
        ..TrainJob::new(scene(), out, Budget::Steps(STEPS), tiny::settings(), Some(network), device.info())
    };
    run::train(device.clone(), &job, &mut |_| {}).unwrap()
}

fn trains_with_an_f16_table(backend: BackendKind) {
    let Some(device) = device_or_skip(backend, "train_f16_table") else { return };
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let full = train(&device, TablePrecision::F32, dirs[0].path());
    let half = train(&device, TablePrecision::F16, dirs[1].path());
    println!(
        "{backend}: {STEPS} steps, test PSNR f32 table {:.3} dB, f16 table {:.3} dB ({:+.3}); {:.1} vs {:.1} s training",
        full.psnr,
        half.psnr,
        half.psnr - full.psnr,
        full.train_seconds,
        half.train_seconds
    );
    assert_eq!((full.steps, half.steps), (STEPS, STEPS));
    assert!(
        half.psnr >= full.psnr - MAX_PSNR_LOSS_DB,
        "{backend}: the f16 table's {:.2} dB is more than {MAX_PSNR_LOSS_DB} dB below the f32 table's {:.2} dB",
        half.psnr,
        full.psnr
    );

    // The checkpoint keeps the precision and renders what the run did.
    let (field, meta) = run::load_field(device, dirs[1].path()).unwrap();
    assert_eq!(meta.step, STEPS);
    assert_eq!(field.network.hash_grid().config().table_precision, TablePrecision::F16);
    assert!(field.network.hash_grid().half_table().is_some());
    let test = run::load_split(scene(), Split::Test, 1).unwrap();
    let white = Background::White.color().unwrap();
    let again = run::evaluate(&field, &test, None, white, &dirs[1].path().join("reloaded")).unwrap();
    assert!(
        (again.psnr - half.psnr).abs() < 1e-3,
        "{backend}: the reloaded f16 checkpoint renders {:.4} dB, the trained model {:.4} dB",
        again.psnr,
        half.psnr
    );
}

#[test]
fn opencl_trains_with_an_f16_table() {
    trains_with_an_f16_table(BackendKind::OpenCl)
}

#[test]
fn cpu_trains_with_an_f16_table() {
    trains_with_an_f16_table(BackendKind::Cpu)
}
