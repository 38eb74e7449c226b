//! Training on PoCL is the same bits on every run (issue 10): its float
//! atomics are compare-exchange loops, so every gradient a step sums on the
//! device is summed in a fixed order instead (the MLP's weight gradients
//! per workgroup into their own slice, added in slice order; the hash
//! grid's per level, one invocation walking the points in order; the
//! occupancy grid's mean density, its threshold, in one workgroup). Two
//! trainers of the tiny scene (tests/tests/train_tiny.rs) with one seed, 48
//! steps each with the occupancy grid's first updates between them, must
//! agree to the bit in every loss, ray and sample count, and in every
//! parameter at the end. The occlusion pass's copied encodings
//! (`reuse_encodings`) must leave the same bits as encoding every sample
//! again. Without a driver the test prints why and passes, except in CI
//! (`CI=true`).

use std::path::Path;
use std::sync::{Arc, OnceLock};

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_conformance::cases::device_or_skip;
use yamata_conformance::tiny;
use yamata_nerf::dataset::Split;
use yamata_nerf::run;
use yamata_nerf::scene::write_nerf_synthetic;
use yamata_nerf::train::{TrainSettings, Trainer};

const STEPS: usize = 48;

fn scene() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::Builder::new().prefix("train_deterministic-scene-").tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        write_nerf_synthetic(dir.path(), tiny::SCENE).unwrap();
        dir
    })
    .path()
}

/// Every step's (loss bits, rays, samples) and the parameters' bits at the end.
type Run = (Vec<(u32, u32, u32)>, Vec<Vec<u32>>);

fn run_steps(device: Arc<dyn Device>, settings: TrainSettings) -> Run {
    let train = run::load_split(scene(), Split::Train, 1).unwrap();
    let mut t = Trainer::new(device.clone(), &train, tiny::network(), settings).unwrap();
    let steps = (0..STEPS).map(|_| t.train_step().unwrap()).map(|s| (s.loss.to_bits(), s.rays, s.samples)).collect();
    let params = t
        .adam()
        .groups()
        .map(|g| {
            let mut bytes = vec![0u8; 4 * g.len as usize];
            device.read(&g.params, 0, &mut bytes).unwrap();
            bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        })
        .collect();
    (steps, params)
}

#[test]
fn opencl_training_is_the_same_bits_on_every_run() {
    let Some(device) = device_or_skip(BackendKind::OpenCl, "train_deterministic") else { return };
    let a = run_steps(device.clone(), tiny::settings());
    let b = run_steps(device, tiny::settings());
    assert_same_bits(&a, &b);
}

#[test]
fn copying_the_occlusion_pass_encodings_changes_no_bit() {
    let Some(device) = device_or_skip(BackendKind::OpenCl, "train_deterministic") else { return };
    let settings = tiny::settings();
    assert!(settings.reuse_encodings && settings.early_stop, "the tiny settings train with the occlusion pass and its reuse");
    let reused = run_steps(device.clone(), settings.clone());
    let encoded = run_steps(device, TrainSettings { reuse_encodings: false, ..settings });
    assert_same_bits(&reused, &encoded);
}

fn assert_same_bits((a, pa): &Run, (b, pb): &Run) {
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(x, y, "step {i}: (loss bits, rays, samples)");
    }
    assert_eq!(pa.len(), pb.len());
    for (g, (x, y)) in pa.iter().zip(pb).enumerate() {
        let differing = x.iter().zip(y).filter(|(p, q)| p != q).count();
        assert_eq!(differing, 0, "parameter group {g}: {differing} of {} parameters differ", x.len());
    }
}
