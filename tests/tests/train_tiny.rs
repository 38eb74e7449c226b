//! End-to-end training on every backend (issue 4): the built-in analytic
//! scene at 32x32, a small instant-ngp model trained for a fixed number of
//! steps with a fixed seed through `nerf::run::train` (the CLI's path: data
//! loading, the trainer, the curve, the checkpoint, the evaluation and
//! `metrics.json`), then the test split rendered on a white background;
//! and the first steps' loss curves of every backend against the cpu
//! reference device.
//!
//! Like the conformance suite, the same body runs per backend; without a
//! driver a backend's test prints why and passes, except in CI
//! (`CI=true`), where every backend must run.

use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_conformance::cases::device_or_skip;
use yamata_conformance::tiny;
use yamata_nerf::dataset::{Background, Dataset, Split};
use yamata_nerf::eval;
use yamata_nerf::run::curve::CurvePixels;
use yamata_nerf::run::{self, Budget, TrainJob};
use yamata_nerf::scene::write_nerf_synthetic;
use yamata_nerf::train::{StepStats, Trainer};

/// Training steps of the end-to-end run (see [`PSNR_GAIN_DB`]).
const STEPS: u64 = 150;

/// The trained model's test PSNR must beat the untrained model's (the same
/// seed, evaluated the same way) by this much. Measured (32x32, 16 views,
/// 150 steps of 2048 samples, white background): untrained 7.56 dB on
/// every backend (the weights are initialised on the host from the seed);
/// trained 14.88 dB (lavapipe: vulkan, wgpu) and 14.91 dB (PoCL, cpu), i.e.
/// +7.3 dB, a 5.4x lower MSE. +5 dB (3.2x lower MSE) leaves 2.3 dB of
/// margin for a backend or a change that converges more slowly.
const PSNR_GAIN_DB: f64 = 5.0;
/// ...and a model that renders everything white (the background: what a
/// network that learnt no geometry converges to on a white-background
/// scene) by this much, so the gain is not only "learnt the background".
const PSNR_OVER_WHITE_DB: f64 = 3.0;

/// The scene, rendered once per test process. A static is never dropped,
/// so the folder lives under cargo's per-target scratch dir
/// (`CARGO_TARGET_TMPDIR`) rather than the system temp dir; the random name
/// keeps concurrent test processes apart.
fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new().prefix("train_tiny-scene-").tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        write_nerf_synthetic(dir.path(), tiny::SCENE).unwrap();
        dir
    })
    .path()
}

fn load(split: Split) -> Dataset {
    run::load_split(scene(), split, 1).unwrap()
}

/// PSNR of rendering every test pixel as the white background.
fn all_white_psnr(test: &Dataset) -> f64 {
    let target: Vec<f32> = test.images.iter().flat_map(|im| Background::White.composite(im, 0)).collect();
    eval::psnr(&vec![1.0; target.len()], &target).unwrap()
}

fn train_tiny(backend: BackendKind) {
    let Some(device) = device_or_skip(backend, "train_tiny") else { return };
    let out = tempfile::tempdir().unwrap();
    let test = load(Split::Test);
    let white = Background::White.color().unwrap();
    let white_psnr = all_white_psnr(&test);

    // The untrained model, same seed, evaluated the same way.
    let untrained = Trainer::new(device.clone(), &load(Split::Train), tiny::network(), tiny::settings()).unwrap();
    let before = run::evaluate(&untrained.field, &test, None, white, &out.path().join("untrained")).unwrap();
    // A curve point measures what the evaluation does: on the untrained
    // field, the same PSNR (3 views of 32x32: a point renders them whole).
    let curve = CurvePixels::new(device.as_ref(), &test, None, 4096).unwrap();
    assert!(curve.is_final_measure(), "{backend}: whole views");
    let point = curve.psnr(&untrained.field, &test, white).unwrap();
    assert!((point - before.psnr).abs() < 1e-9, "{backend}: a curve point gives {point:.6} dB, the evaluation {:.6} dB", before.psnr);
    drop((curve, untrained));

    // 3 views of 32x32: a curve point renders them whole.
    let run = TrainJob {
        curve_points: 2,
        curve_rays: 4096,
        ..TrainJob::new(scene(), out.path(), Budget::Steps(STEPS), tiny::settings(), Some(tiny::network()), device.info())
    };
    let t0 = Instant::now();
    let m = run::train(device.clone(), &run, &mut |_| {}).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "{backend:<7} test PSNR {:.2} dB (untrained {:.2} dB, all-white {:.2} dB), SSIM {:.3}, {} steps, \
         {:.1} s training + {:.1} s eval ({:.1} s in all), {:.1} samples/ray, {:.0} rays/s, final loss {:.4e}, \
         occupied {:.3}",
        m.psnr,
        before.psnr,
        white_psnr,
        m.ssim,
        m.steps,
        m.train_seconds,
        m.eval_seconds,
        wall,
        m.samples_per_ray,
        m.rays_per_second,
        m.final_loss,
        m.occupied_fraction.unwrap_or(f64::NAN),
    );
    assert_eq!(m.steps, STEPS, "{backend}: the step budget");
    assert_eq!(m.eval_views, tiny::SCENE.n_test, "{backend}: every test view evaluated");
    // The curve's last point, which the run takes from its final
    // evaluation instead of rendering the same views twice, is at the last
    // step (that a point measures what the evaluation does is checked on
    // the untrained field above).
    let end = m.curve.last().map_or((f64::NAN, 0), |p| (p.psnr, p.step));
    assert_eq!(end, (m.psnr, STEPS), "{backend}: the curve's last point is the final evaluation at the last step");
    let floor = (before.psnr + PSNR_GAIN_DB).max(white_psnr + PSNR_OVER_WHITE_DB);
    assert!(
        m.psnr >= floor,
        "{backend}: test PSNR {:.2} dB is below the floor {floor:.2} dB (untrained {:.2} + {PSNR_GAIN_DB}, \
         all-white {white_psnr:.2} + {PSNR_OVER_WHITE_DB})",
        m.psnr,
        before.psnr
    );
    assert!(m.samples_per_ray > 1.0 && m.samples_per_ray < 256.0, "{backend}: {} samples/ray", m.samples_per_ray);
    assert!(out.path().join("metrics.json").is_file() && out.path().join("test/000.png").is_file());

    // The checkpoint the job left renders the same images.
    let (field, meta) = run::load_field(device, out.path()).unwrap();
    assert_eq!(meta.step, STEPS);
    let again = run::evaluate(&field, &test, None, white, &out.path().join("reloaded")).unwrap();
    assert!(
        (again.psnr - m.psnr).abs() < 1e-3,
        "{backend}: the reloaded checkpoint renders {:.4} dB, the trained model {:.4} dB",
        again.psnr,
        m.psnr
    );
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

/// Steps compared across backends: through the first occupancy-grid
/// update (step 16) and 8 steps past it.
const AGREE_STEPS: usize = 24;
/// The step of the first grid update (`OccupancyGrid::due`).
const FIRST_UPDATE: u64 = 16;
/// Before the first grid update every cell is occupied, so every march
/// decision is a function of the seeded rays and the box only: every
/// backend marches the same samples (the ray and sample counts must match
/// the cpu oracle's exactly) and the losses differ by rounding alone (the
/// cpu oracle evaluates each kernel in f64, the devices in f32 with
/// float-atomic gradient sums in varying order). Adam's normalised steps
/// carry those differences forward, so they grow with the steps (as in
/// tests/tests/network_fit.rs, 3e-7 over 10 steps there, where no march or
/// hash grid adds rounding). Measured over steps 0-15: at most 4.6e-5
/// relative (PoCL at step 15; lavapipe 2.6e-5). 5e-4 is ~10x above it.
const AGREE_REL: f64 = 5e-4;
/// From the first update on, a cell whose density lies within rounding of
/// the occupancy threshold can flip, which moves a ray's samples and the
/// ray count of the next step: the trajectories then differ by more than
/// rounding. Measured over steps 16-23: up to 5.7e-2 relative in the loss
/// and 4.5% in the sample count (PoCL; lavapipe 2.7e-3 and 0.2%). These
/// bounds (3.5x and 2x) only catch a backend whose training goes elsewhere
/// after the update (a broken grid update or bitfield); how well it
/// trains is the PSNR test's job.
const AGREE_REL_LATER: f64 = 0.2;
const AGREE_SAMPLES_LATER: f64 = 0.1;

/// The first [`AGREE_STEPS`] steps of the tiny run on `device`.
fn first_steps(device: Arc<dyn Device>) -> Vec<StepStats> {
    let mut t = Trainer::new(device, &load(Split::Train), tiny::network(), tiny::settings()).unwrap();
    (0..AGREE_STEPS).map(|_| t.train_step().unwrap()).collect()
}

fn rel(a: f32, b: f32) -> f64 {
    (f64::from(a) - f64::from(b)).abs() / f64::from(b).abs()
}

#[test]
fn first_steps_agree_with_the_cpu_reference() {
    let mut runs = Vec::new();
    for backend in BackendKind::ALL {
        if let Some(d) = device_or_skip(backend, "the loss-curve comparison") {
            let t0 = Instant::now();
            runs.push((backend, first_steps(d), t0.elapsed().as_secs_f64()));
        }
    }
    let Some((_, reference, _)) = runs.iter().find(|(b, ..)| *b == BackendKind::Cpu).cloned() else {
        panic!("the cpu reference is always available");
    };
    for (backend, steps, seconds) in &runs {
        let worst = |later: bool| {
            steps
                .iter()
                .zip(&reference)
                .filter(|(s, _)| (s.step >= FIRST_UPDATE) == later)
                .map(|(s, r)| rel(s.loss, r.loss))
                .fold(0.0, f64::max)
        };
        println!(
            "{backend:<7} {seconds:.1} s; loss vs cpu: at most {:.1e} relative before the first grid update, {:.1e} after",
            worst(false),
            worst(true)
        );
        for (s, r) in steps.iter().zip(&reference) {
            println!(
                "  step {:>2}: loss {:.7e} (cpu {:.7e}, rel {:.1e}), {} rays (cpu {}), {} samples (cpu {})",
                s.step,
                s.loss,
                r.loss,
                rel(s.loss, r.loss),
                s.rays,
                r.rays,
                s.samples,
                r.samples
            );
        }
    }
    for (backend, steps, _) in &runs {
        assert_eq!(steps.len(), AGREE_STEPS);
        for (s, r) in steps.iter().zip(&reference) {
            let e = rel(s.loss, r.loss);
            if s.step < FIRST_UPDATE {
                assert_eq!((s.rays, s.samples), (r.rays, r.samples), "{backend} step {}: rays, samples vs cpu", s.step);
                assert!(
                    e <= AGREE_REL,
                    "{backend} step {}: loss {:e} vs cpu {:e} (rel {e:.2e} > {AGREE_REL:e})",
                    s.step,
                    s.loss,
                    r.loss
                );
            } else {
                let ds = (f64::from(s.samples) - f64::from(r.samples)).abs() / f64::from(r.samples.max(1));
                assert!(
                    ds <= AGREE_SAMPLES_LATER,
                    "{backend} step {}: {} samples vs cpu {}",
                    s.step,
                    s.samples,
                    r.samples
                );
                assert!(
                    e <= AGREE_REL_LATER,
                    "{backend} step {} (after the grid update): loss {:e} vs cpu {:e} (rel {e:.2e} > {AGREE_REL_LATER:e})",
                    s.step,
                    s.loss,
                    r.loss
                );
            }
        }
    }
}
