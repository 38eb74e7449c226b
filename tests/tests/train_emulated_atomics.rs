//! Training with float atomics lowered to compare-exchange loops (issue 10,
//! "every GPU API, float atomics or not"): the first steps of the tiny
//! scene's training (tests/tests/train_tiny.rs: the same scene, network and
//! settings) on Vulkan and wgpu opened with `FloatAtomicsPolicy::Emulated`,
//! which is what a device without float atomics (DX12 and Metal through
//! wgpu, Vulkan without VK_EXT_shader_atomic_float) builds, against the
//! same device running them natively.
//!
//! lavapipe has native float atomics, so both variants run here. Without a
//! driver a backend's test prints why and passes, except in CI (`CI=true`).

use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use yamata::{BackendKind, FloatAtomics, FloatAtomicsPolicy};
use yamata_compute::Device;
use yamata_conformance::cases::device_or_skip_with;
use yamata_conformance::tiny;
use yamata_nerf::dataset::{Dataset, Split};
use yamata_nerf::run;
use yamata_nerf::scene::write_nerf_synthetic;
use yamata_nerf::train::{StepStats, Trainer};

/// Steps compared: all before the occupancy grid's first update (step 16 at
/// the earliest, `OccupancySettings::due`),
/// so every march decision depends on the seeded rays and the box only and
/// both variants march the same samples (train_tiny.rs,
/// `first_steps_agree_with_the_cpu_reference`).
const STEPS: usize = 16;
/// Native and lowered runs differ only in the order the gradient sums are
/// added in (a float atomic and a compare-exchange loop both add in
/// whatever order the invocations arrive), so the losses differ by rounding
/// carried forward by Adam. The bound is train_tiny.rs's cross-backend one
/// over these steps, for the same cause (measured there: 2.6e-5 lavapipe vs
/// the cpu oracle, 4.6e-5 PoCL). Measured here, lowered vs native on
/// lavapipe: at most 2.0e-7 (Vulkan) and 9.8e-8 (wgpu) relative, most steps
/// bit for bit.
///
/// That the loss goes *down* is not measurable in these steps (each step's
/// rays are new and their number falls from 128 to ~15 as the sampler
/// spreads over the box; the loss moves by 2x between steps, and the test
/// PSNR after 16 steps is the untrained one's, 7.5 dB). Matching the
/// native run to rounding is the check here: the native run's training is
/// train_tiny.rs's (+7 dB in 150 steps), and the conformance row
/// `network.fit_batch` on `vulkan+cas` and `wgpu+cas` fits a batch with the
/// lowered kernels (loss 4.9e-1 -> 1.6e-5 in 200 steps).
const AGREE_REL: f64 = 5e-4;
fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new()
            .prefix("train_emulated_atomics-scene-")
            .tempdir_in(env!("CARGO_TARGET_TMPDIR"))
            .unwrap();
        write_nerf_synthetic(dir.path(), tiny::SCENE).unwrap();
        dir
    })
    .path()
}

fn train_split() -> Dataset {
    run::load_split(scene(), Split::Train, 1).unwrap()
}


fn first_steps(device: Arc<dyn Device>) -> (Vec<StepStats>, f64) {
    let t0 = Instant::now();
    let mut t = Trainer::new(device, &train_split(), tiny::network(), tiny::settings()).unwrap();
    let steps = (0..STEPS).map(|_| t.train_step().unwrap()).collect();
    (steps, t0.elapsed().as_secs_f64())
}

fn trains_with_float_atomics_emulated(backend: BackendKind) {
    let Some(native) = device_or_skip_with(backend, FloatAtomicsPolicy::Auto, "the native run") else { return };
    let Some(lowered) = device_or_skip_with(backend, FloatAtomicsPolicy::Emulated, "the lowered run") else { return };
    assert_eq!(lowered.float_atomics(), FloatAtomics::Emulated, "{backend}: the policy is honoured");
    if native.float_atomics() != FloatAtomics::Native {
        // Nothing to compare against: the device emulates them anyway.
        eprintln!("{backend}: `{}` has no native float atomics; checking the emulated run alone", native.info().name);
    }
    let (want, native_s) = first_steps(native.clone());
    let (got, lowered_s) = first_steps(lowered);
    println!("{backend}: {STEPS} steps native ({}) {native_s:.1} s, lowered {lowered_s:.1} s", native.float_atomics());
    let mut worst = 0.0f64;
    for (g, w) in got.iter().zip(&want) {
        let rel = (f64::from(g.loss) - f64::from(w.loss)).abs() / f64::from(w.loss).abs();
        worst = worst.max(rel);
        println!(
            "  step {:>2}: loss {:.7e} (native {:.7e}, rel {rel:.1e}), {} rays, {} samples",
            g.step, g.loss, w.loss, g.rays, g.samples
        );
        assert_eq!((g.rays, g.samples), (w.rays, w.samples), "{backend} step {}: the same samples", g.step);
        assert!(
            rel <= AGREE_REL,
            "{backend} step {}: lowered loss {:e} vs native {:e} (rel {rel:.2e} > {AGREE_REL:e})",
            g.step,
            g.loss,
            w.loss
        );
    }
    println!("{backend}: lowered vs native loss: at most {worst:.1e} relative");
}

#[test]
fn vulkan_trains_with_float_atomics_emulated() {
    trains_with_float_atomics_emulated(BackendKind::Vulkan)
}

#[test]
fn wgpu_trains_with_float_atomics_emulated() {
    trains_with_float_atomics_emulated(BackendKind::Wgpu)
}
