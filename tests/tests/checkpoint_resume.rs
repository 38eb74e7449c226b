//! Checkpoint / resume end to end (issue 4): a run interrupted after `N`
//! steps, saved, loaded and resumed into a new `Trainer` must continue as
//! the uninterrupted run does; broken checkpoints must be reported as
//! errors naming what is wrong.
//!
//! The cpu device is deterministic (two fresh runs from one seed agree bit
//! for bit; the check below includes that), so there the resumed losses
//! must equal the uninterrupted run's bit for bit: any difference is state
//! the checkpoint lost. PoCL's training is deterministic too (every sum
//! that feeds the state has a fixed order), so there the steps' rays and
//! samples and the final state must agree exactly; only the reported loss
//! is summed with float atomics across workgroups (see [`OPENCL_LOSS_REL`]).

use std::path::Path;
use std::sync::Arc;

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_conformance::cases::device_or_skip;
use yamata_nerf::checkpoint::{self, Checkpoint};
use yamata_nerf::dataset::{Dataset, Split};
use yamata_nerf::run;
use yamata_nerf::march::OccupancySettings;
use yamata_nerf::model::network::NetworkConfig;
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};
use yamata_nerf::train::state::RunInfo;
use yamata_nerf::train::{StepStats, TrainSettings, Trainer};

/// Steps before the interruption: past the occupancy grid's first update,
/// which waits for 0.55 samples per cell (~9 steps of 2048; not a multiple
/// of `update_every`), so the saved grid, its update counter and the step
/// of its last update matter.
const N: u64 = 12;
/// Steps after it: through the next update, 16 steps after the first
/// (resumed as multiples of 16 it would come at 16 instead), whose draws
/// are seeded by the restored update counter.
const M: u64 = 22;
/// The learning-rate schedule runs over this many steps and decays from the
/// middle on, so the resumed run also continues the schedule.
const RUN: u64 = N + M;

/// The PoCL resume check's loss tolerance: the loss is summed with one
/// float atomic per workgroup, in an order that follows their timing, so
/// two PoCL runs of the same state may report losses a few ulps apart
/// (the state itself, and every step's rays and samples, agree exactly).
const OPENCL_LOSS_REL: f64 = 1e-6;

/// The scene's seed. Seed 3 split the straight and the resumed PoCL runs
/// at an occupancy update in about half the runs (stop 31), seed 4 once
/// in CI at step 13: the grid's threshold took the mean density from a
/// sum with one float atomic per workgroup, whose last bit followed their
/// timing and flipped a cell at the threshold. The sum now runs in one
/// workgroup (`Sum::record_in_order`); seed 3 passed 8 of 8 runs since.
fn scene() -> (tempfile::TempDir, Dataset) {
    let dir = tempfile::tempdir().unwrap();
    let opts = SceneOptions { width: 24, height: 24, n_train: 8, n_val: 1, n_test: 1, seed: 4 };
    write_nerf_synthetic(dir.path(), opts).unwrap();
    let train = run::load_split(dir.path(), Split::Train, 1).unwrap();
    (dir, train)
}

fn network() -> NetworkConfig {
    let mut c = NetworkConfig::instant_ngp(1.0);
    c.encoding.n_levels = 8;
    c.encoding.log2_hashmap_size = 14;
    c.encoding.max_resolution = Some(256.0);
    c.density.n_input_dims = c.encoding.n_levels * c.encoding.n_features_per_level;
    c
}

fn settings() -> TrainSettings {
    TrainSettings {
        batch_samples: 2048,
        max_rays: 2048,
        occupancy: Some(OccupancySettings {
            res: 32,
            first_update: 4,
            start_samples_per_cell: 0.55,
            ..OccupancySettings::default()
        }),
        steps_per_diagonal: 256.0,
        seed: 0xc4ec,
        lr_decay_start: 0.5,
        ..TrainSettings::default()
    }
}

/// Train up to step `until`, as `run::train` does for a step budget.
fn steps(t: &mut Trainer, until: u64) -> Vec<StepStats> {
    let mut out = Vec::new();
    while t.step() < until {
        t.set_progress(t.step() as f64 / RUN as f64).unwrap();
        out.push(t.train_step().unwrap());
    }
    out
}

/// The straight run's and the interrupted-and-resumed run's steps, and
/// each one's final state.
struct Runs {
    straight: Vec<StepStats>,
    resumed: Vec<StepStats>,
    straight_end: Checkpoint,
    resumed_end: Checkpoint,
}

/// The uninterrupted run's `N + M` steps, and the interrupted run's: its
/// first `N`, then the `M` after the resume.
fn interrupted_and_straight(device: Arc<dyn Device>, train: &Dataset, dir: &Path) -> Runs {
    let mut straight = Trainer::new(device.clone(), train, network(), settings()).unwrap();
    let whole = steps(&mut straight, RUN);
    let straight_end = straight.checkpoint(RunInfo::default()).unwrap();
    drop(straight);

    let mut first = Trainer::new(device.clone(), train, network(), settings()).unwrap();
    let mut interrupted = steps(&mut first, N);
    let grid = first.field.grid.as_ref().unwrap();
    let last = grid.last_update().unwrap_or_else(|| panic!("no occupancy update in the first {N} steps"));
    assert!(grid.updates() == 1 && !last.is_multiple_of(16), "updates {}, the last at step {last}", grid.updates());
    first.save(dir, RunInfo::default()).unwrap();
    let saved = first.checkpoint(RunInfo::default()).unwrap();
    drop(first);

    let ckpt = Checkpoint::load(dir).unwrap();
    let (mut resumed, meta) = Trainer::resume(device, train, &ckpt).unwrap();
    assert_eq!(meta.step, N);
    assert_eq!(resumed.step(), N);
    // Every tensor (weights, Adam moments, grid) comes back bit for bit.
    assert_eq!(resumed.checkpoint(RunInfo::default()).unwrap(), saved, "the resumed state differs from the saved one");
    interrupted.extend(steps(&mut resumed, RUN));
    let resumed_end = resumed.checkpoint(RunInfo::default()).unwrap();
    Runs { straight: whole, resumed: interrupted, straight_end, resumed_end }
}

fn print(backend: BackendKind, straight: &[StepStats], resumed: &[StepStats]) {
    for (a, b) in straight.iter().zip(resumed) {
        let at = if a.step == N { "  <- resumed here" } else { "" };
        println!(
            "{backend:<6} step {:>2}: straight loss {:.8e} ({} rays, {} samples), interrupted {:.8e} ({} rays, {} samples){at}",
            a.step, a.loss, a.rays, a.samples, b.loss, b.rays, b.samples
        );
    }
}

#[test]
fn cpu_resume_continues_bit_for_bit() {
    let (_scene, train) = scene();
    let dir = tempfile::tempdir().unwrap();
    let device = device_or_skip(BackendKind::Cpu, "the resume check").expect("the cpu reference is always available");
    let runs = interrupted_and_straight(device, &train, dir.path());
    print(BackendKind::Cpu, &runs.straight, &runs.resumed);
    assert_eq!(runs.resumed.len(), RUN as usize);
    assert_eq!(runs.resumed, runs.straight, "cpu: the interrupted run differs from the uninterrupted one");
    same_tensors(BackendKind::Cpu, &runs);
}

/// The two runs end with every tensor equal (weights, moments, occupancy),
/// compared one by one so that the first that differs is named.
fn same_tensors(backend: BackendKind, runs: &Runs) {
    assert_eq!(runs.straight_end.tensors.len(), runs.resumed_end.tensors.len());
    for (name, t) in &runs.straight_end.tensors {
        assert!(runs.resumed_end.tensors.get(name) == Some(t), "{backend}: the interrupted run ends with another `{name}`");
    }
}

#[test]
fn opencl_resume_continues_exactly() {
    let Some(device) = device_or_skip(BackendKind::OpenCl, "the resume check") else { return };
    let (_scene, train) = scene();
    let dir = tempfile::tempdir().unwrap();
    let runs = interrupted_and_straight(device, &train, dir.path());
    print(BackendKind::OpenCl, &runs.straight, &runs.resumed);
    assert_eq!(runs.resumed.len(), RUN as usize);
    for (a, b) in runs.straight.iter().zip(&runs.resumed) {
        assert_eq!((a.step, a.rays, a.samples), (b.step, b.rays, b.samples), "opencl step {}: rays or samples differ", a.step);
        let rel = (f64::from(a.loss) - f64::from(b.loss)).abs() / f64::from(a.loss).abs();
        assert!(
            rel <= OPENCL_LOSS_REL,
            "opencl step {}: resumed loss {:e} vs {:e} (rel {rel:.2e} > {OPENCL_LOSS_REL:e})",
            a.step,
            b.loss,
            a.loss
        );
    }
    same_tensors(BackendKind::OpenCl, &runs);
}

/// A saved tiny run on the cpu device, in `dir`.
fn saved_run(train: &Dataset, dir: &Path) -> Arc<dyn Device> {
    let device = device_or_skip(BackendKind::Cpu, "the resume check").expect("the cpu reference is always available");
    let mut t = Trainer::new(device.clone(), train, network(), settings()).unwrap();
    steps(&mut t, 2);
    t.save(dir, RunInfo::default()).unwrap();
    device
}

#[test]
fn a_truncated_checkpoint_is_an_error() {
    let (_scene, train) = scene();
    let dir = tempfile::tempdir().unwrap();
    let device = saved_run(&train, dir.path());
    let weights = checkpoint::weights_path(dir.path()).unwrap();
    let bytes = std::fs::read(&weights).unwrap();
    for keep in [bytes.len() / 2, 7, 0] {
        std::fs::write(&weights, &bytes[..keep]).unwrap();
        let e = Checkpoint::load(dir.path()).unwrap_err().to_string();
        println!("truncated to {keep} bytes: {e}");
        assert!(e.contains(&checkpoint::generation_file(1)), "the error names the file: {e}");
        let e = run::load_field(device.clone(), dir.path()).err().unwrap().to_string();
        assert!(e.contains(&checkpoint::generation_file(1)), "load_field: {e}");
    }
}

fn edit_meta(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = checkpoint::json_path(dir);
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut json["meta"]);
    std::fs::write(&path, serde_json::to_string_pretty(&json).unwrap()).unwrap();
}

fn resume_error(device: Arc<dyn Device>, train: &Dataset, dir: &Path) -> String {
    // The pair itself is intact (the JSON's checksum covers the weights).
    let ckpt = Checkpoint::load(dir).unwrap();
    match Trainer::resume(device, train, &ckpt) {
        Ok(_) => panic!("resuming a mismatched checkpoint succeeded"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_checkpoint_with_another_network_names_the_tensor() {
    let (_scene, train) = scene();
    let dir = tempfile::tempdir().unwrap();
    let device = saved_run(&train, dir.path());
    // 2^15 entries per level: the saved hash table is half as long.
    edit_meta(dir.path(), |m| m["network"]["encoding"]["log2_hashmap_size"] = 15.into());
    let e = resume_error(device.clone(), &train, dir.path());
    println!("log2_hashmap_size edited: {e}");
    assert!(e.contains("hash_grid.params") && e.contains("elements"), "the error names the tensor and its length: {e}");
    let e = run::load_field(device.clone(), dir.path()).err().unwrap().to_string();
    assert!(e.contains("hash_grid.params"), "load_field: {e}");

    // A network config that does not parse names the field.
    edit_meta(dir.path(), |m| m["network"]["encoding"]["n_levels"] = "sixteen".into());
    let e = resume_error(device, &train, dir.path());
    println!("n_levels edited: {e}");
    assert!(
        e.contains(checkpoint::JSON_FILE) && e.contains("meta.network"),
        "the error names the file and the field: {e}"
    );
}
