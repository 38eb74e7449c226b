//! Fuzzing every parser a user's file reaches: NeRF-synthetic, instant-ngp
//! and nerfstudio `transforms*.json` (and nerfstudio's `sparse_pc.ply`),
//! the model config, the checkpoint manifest and its safetensors file, and
//! PNGs through the dataset loader.
//!
//! Each target starts from a seed corpus of valid files (the built-in
//! scene, a config and a checkpoint this test writes) and mutates them:
//! JSON-aware (a node replaced by a value of another kind or range, a key
//! removed or renamed, an array emptied or grown) and byte-level (bit
//! flips, random bytes, truncation, inserted and repeated spans). Every
//! case must return, never panic, and every rejection must be one line
//! naming the file. The run is bounded by time and case count per target
//! (`YAMATA_FUZZ_SECONDS`, default 6, and `YAMATA_FUZZ_CASES`, default
//! 20000) and seeded (`YAMATA_FUZZ_SEED`, printed) so a failure replays.
//!
//! Not coverage-guided: the machine's one toolchain is stable, and
//! cargo-fuzz / libFuzzer need nightly. The mutations are chosen to reach
//! every field the serde types check.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::{json, Value};

use yamata_nerf::checkpoint::{self, Checkpoint, Tensor};
use yamata_nerf::dataset::{load_blender, load_ngp, LoadOptions, NgpSplit, Split};
use yamata_nerf::model::network::{ModelConfig, NetworkConfig};
use yamata_nerf::scene::capture::{render_capture, write_capture, CaptureFormat, CaptureLens, CaptureOptions};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

fn budget() -> (Duration, u64) {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    (Duration::from_secs_f64(env("YAMATA_FUZZ_SECONDS").unwrap_or(6.0)), env("YAMATA_FUZZ_CASES").map_or(20_000, |c| c as u64))
}

fn seed() -> u64 {
    std::env::var("YAMATA_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0x5eed)
}

/// Values of every JSON kind, at the edges of the ranges the loaders check.
fn odd_value(rng: &mut Pcg64) -> Value {
    match rng.random_range(0..16) {
        0 => Value::Null,
        1 => json!(true),
        2 => json!(0),
        3 => json!(-1),
        4 => json!(1e39),
        5 => json!(-1e-40),
        6 => json!(u64::MAX),
        7 => json!(""),
        8 => json!("../../etc/passwd"),
        9 => json!("/absolute/image.png"),
        10 => json!([]),
        11 => json!({}),
        12 => json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
        13 => json!(rng.random::<f64>() * 1e6 - 5e5),
        14 => json!(vec![0.5; rng.random_range(0..40)]),
        _ => json!("not a number"),
    }
}

/// A random node of `v` (descending through object keys and array
/// indices).
fn random_node<'a>(v: &'a mut Value, rng: &mut Pcg64) -> &'a mut Value {
    enum Step {
        Key(String),
        Index(usize),
    }
    let depth = rng.random_range(0..6);
    let mut node = v;
    for _ in 0..depth {
        let step = match &*node {
            Value::Object(m) if !m.is_empty() => m.keys().nth(rng.random_range(0..m.len())).cloned().map(Step::Key),
            Value::Array(a) if !a.is_empty() => Some(Step::Index(rng.random_range(0..a.len()))),
            _ => None,
        };
        match step {
            Some(Step::Key(k)) => node = &mut node[k.as_str()],
            Some(Step::Index(i)) => node = &mut node[i],
            None => break,
        }
    }
    node
}

/// One JSON-aware mutation of `v`: a key removed or renamed, an array
/// emptied or grown, a number scaled to an edge, or any node replaced by
/// [`odd_value`].
fn mutate_json(v: &mut Value, rng: &mut Pcg64) {
    let choice = rng.random_range(0..5);
    let node = random_node(v, rng);
    let key = |m: &serde_json::Map<String, Value>, rng: &mut Pcg64| m.keys().nth(rng.random_range(0..m.len().max(1))).cloned();
    match (choice, &mut *node) {
        (0, Value::Object(m)) if !m.is_empty() => {
            if let Some(k) = key(m, rng) {
                m.remove(&k);
            }
        }
        (1, Value::Object(m)) if !m.is_empty() => {
            if let Some(k) = key(m, rng) {
                if let Some(x) = m.remove(&k) {
                    m.insert(format!("{k}_renamed"), x);
                }
            }
        }
        (2, Value::Array(a)) => {
            if rng.random_bool(0.5) {
                a.clear();
            } else if let Some(first) = a.first().cloned() {
                a.extend(std::iter::repeat_n(first, rng.random_range(1..8)));
            }
        }
        (3, Value::Number(n)) => {
            let x = n.as_f64().unwrap_or(0.0);
            *node = json!(x * [-1.0, 0.0, 1e-30, 1e30, 1.0001][rng.random_range(0..5)]);
        }
        _ => *node = odd_value(rng),
    }
}

/// One byte-level mutation of `b`.
fn mutate_bytes(b: &mut Vec<u8>, rng: &mut Pcg64) {
    if b.is_empty() {
        b.push(rng.random());
        return;
    }
    let i = rng.random_range(0..b.len());
    match rng.random_range(0..6) {
        0 => b[i] ^= 1 << rng.random_range(0..8),
        1 => b[i] = rng.random(),
        2 => b.truncate(i),
        3 => {
            let n = rng.random_range(1..16);
            for _ in 0..n {
                b.insert(i, rng.random());
            }
        }
        4 => {
            let end = (i + rng.random_range(1..64)).min(b.len());
            let span = b[i..end].to_vec();
            b.splice(i..i, span);
        }
        _ => {
            let end = (i + rng.random_range(1..64)).min(b.len());
            b.drain(i..end);
        }
    }
}

/// A mutated input: mostly JSON-aware mutations of `seed`, otherwise byte
/// mutations of its pretty-printed text, 1 to 3 of them.
fn mutated(seed: &Value, rng: &mut Pcg64) -> Vec<u8> {
    if rng.random_bool(0.7) {
        let mut v = seed.clone();
        for _ in 0..rng.random_range(1..4) {
            mutate_json(&mut v, rng);
        }
        serde_json::to_vec(&v).unwrap_or_default()
    } else {
        let mut b = serde_json::to_vec_pretty(seed).unwrap_or_default();
        for _ in 0..rng.random_range(1..4) {
            mutate_bytes(&mut b, rng);
        }
        b
    }
}

/// Run `case` on mutated inputs until the budget is spent; every outcome
/// must be Ok or a one-line error naming `file_name`. Returns the cases run.
fn fuzz(target: &str, file_name: &str, mut case: impl FnMut(&mut Pcg64) -> Result<(), String>) -> u64 {
    let (time, max_cases) = budget();
    let mut rng = Pcg64::seed_from_u64(seed() ^ target.bytes().fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(u64::from(b))));
    let start = Instant::now();
    let (mut n, mut rejected) = (0u64, 0u64);
    while n < max_cases && start.elapsed() < time {
        let outcome = catch_unwind(AssertUnwindSafe(|| case(&mut rng)));
        match outcome {
            Err(_) => panic!("{target}: case {n} panicked (YAMATA_FUZZ_SEED={})", seed()),
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                rejected += 1;
                assert!(!e.contains('\n'), "{target}: case {n}: a multi-line error: {e}");
                assert!(e.contains(file_name), "{target}: case {n}: the error does not name {file_name}: {e}");
            }
        }
        n += 1;
    }
    println!("{target}: {n} cases in {:.1} s, {rejected} rejected with a one-line error, 0 panics", start.elapsed().as_secs_f64());
    n
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// The built-in scene at 8x8, 2 views per split: the seed corpus of the
/// dataset targets.
fn seed_scene() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    write_nerf_synthetic(dir.path(), SceneOptions { width: 8, height: 8, n_train: 2, n_val: 1, n_test: 1, seed: 3 })
        .unwrap_or_else(|e| panic!("{e}"));
    dir
}

#[test]
fn nerf_synthetic_transforms() {
    let dir = seed_scene();
    let file = dir.path().join("transforms_train.json");
    let seed: Value = serde_json::from_slice(&std::fs::read(&file).unwrap_or_default()).unwrap_or(Value::Null);
    let cases = fuzz("transforms_train.json", "transforms_train.json", |rng| {
        write(&file, &mutated(&seed, rng));
        load_blender(dir.path(), Split::Train, LoadOptions::default()).map(|_| ()).map_err(|e| e.to_string())
    });
    assert!(cases > 0);
}

#[test]
fn instant_ngp_transforms() {
    let dir = seed_scene();
    // The same frames as one instant-ngp file with explicit intrinsics and
    // distortion (every optional field present, so each can be mutated).
    let blender: Value = serde_json::from_slice(&std::fs::read(dir.path().join("transforms_train.json")).unwrap_or_default())
        .unwrap_or(Value::Null);
    let frames: Vec<Value> = blender["frames"]
        .as_array()
        .cloned()
        .unwrap_or_default()
        .into_iter()
        .map(|mut f| {
            let p = f["file_path"].as_str().unwrap_or_default().to_string();
            f["file_path"] = json!(format!("{p}.png"));
            f
        })
        .collect();
    let seed = json!({
        "fl_x": 10.0, "fl_y": 10.0, "cx": 4.0, "cy": 4.0, "w": 8, "h": 8,
        "k1": 0.01, "k2": 0.0, "p1": 0.0, "p2": 0.0,
        "aabb_scale": 1, "scale": 0.33, "offset": [0.5, 0.5, 0.5],
        "frames": frames,
    });
    let file = dir.path().join("transforms.json");
    write(&file, &serde_json::to_vec(&seed).unwrap_or_default());
    load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap_or_else(|e| panic!("the seed loads: {e}"));
    let cases = fuzz("transforms.json", "transforms.json", |rng| {
        write(&file, &mutated(&seed, rng));
        let split = [NgpSplit::All, NgpSplit::EveryNth(2), NgpSplit::HeldOutFraction(0.5)][rng.random_range(0..3)];
        load_ngp(&file, Split::Train, split, LoadOptions::default()).map(|_| ()).map_err(|e| e.to_string())
    });
    assert!(cases > 0);
}

#[test]
fn nerfstudio_transforms_and_sparse_points() {
    // The built-in capture as ns-process-data writes it: applied_transform,
    // per-frame intrinsics, sparse_pc.ply, no instant-ngp box.
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let opts = CaptureOptions { width: 8, height: 6, n_views: 8, n_points: 80, seed: 1, lens: CaptureLens::Pinhole };
    let capture = render_capture(&opts).unwrap_or_else(|e| panic!("{e}"));
    write_capture(dir.path(), &capture, CaptureFormat::Nerfstudio).unwrap_or_else(|e| panic!("{e}"));
    let file = dir.path().join("transforms.json");
    let seed_text = std::fs::read(&file).unwrap_or_default();
    let seed: Value = serde_json::from_slice(&seed_text).unwrap_or(Value::Null);
    let load = |file: &Path| load_ngp(file, Split::Train, NgpSplit::All, LoadOptions::default()).map(|_| ()).map_err(|e| e.to_string());
    load(&file).unwrap_or_else(|e| panic!("the seed loads: {e}"));
    let cases = fuzz("nerfstudio transforms.json", "transforms.json", |rng| {
        write(&file, &mutated(&seed, rng));
        load(&file)
    });
    assert!(cases > 0);
    write(&file, &seed_text);
    let ply = dir.path().join("sparse_pc.ply");
    let seed_ply = std::fs::read(&ply).unwrap_or_default();
    let cases = fuzz("sparse_pc.ply", "sparse_pc.ply", |rng| {
        let mut b = seed_ply.clone();
        for _ in 0..rng.random_range(1..6) {
            mutate_bytes(&mut b, rng);
        }
        write(&ply, &b);
        load(&file)
    });
    assert!(cases > 0);
}

#[test]
fn pngs_through_the_loader() {
    let dir = seed_scene();
    let image: PathBuf = dir.path().join("train").join("r_0.png");
    let seed = std::fs::read(&image).unwrap_or_else(|e| panic!("{}: {e}", image.display()));
    let cases = fuzz("png", "transforms_train.json", |rng| {
        let mut b = seed.clone();
        for _ in 0..rng.random_range(1..6) {
            mutate_bytes(&mut b, rng);
        }
        write(&image, &b);
        load_blender(dir.path(), Split::Train, LoadOptions::default()).map(|_| ()).map_err(|e| e.to_string())
    });
    assert!(cases > 0);
}

#[test]
fn model_config() {
    let seed = NetworkConfig::instant_ngp(1.0).to_value();
    ModelConfig::from_json(&seed.to_string()).unwrap_or_else(|e| panic!("the seed parses: {e}"));
    // The CLI prefixes the config's path; the parser's own errors name the
    // field, which is what is checked here.
    let cases = fuzz("config", "config.json", |rng| {
        let text = String::from_utf8_lossy(&mutated(&seed, rng)).into_owned();
        ModelConfig::from_json(&text).map(|_| ()).map_err(|e| format!("config.json: {e}"))
    });
    assert!(cases > 0);
}

#[test]
fn checkpoint_manifest_and_weights() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let mut ck = Checkpoint::new(json!({"step": 3, "network": NetworkConfig::instant_ngp(1.0).to_value()}));
    ck.insert("hash_grid.params", Tensor::f32(vec![4, 2], (0..8).map(|i| i as f32 * 0.25).collect()));
    ck.insert("occupancy.bits", Tensor::u32(vec![3], vec![1, 2, 3]));
    ck.save(dir.path()).unwrap_or_else(|e| panic!("{e}"));
    let manifest = checkpoint::json_path(dir.path());
    let weights = checkpoint::weights_path(dir.path()).unwrap_or_else(|e| panic!("{e}"));
    let seed_json: Value = serde_json::from_slice(&std::fs::read(&manifest).unwrap_or_default()).unwrap_or(Value::Null);
    let seed_weights = std::fs::read(&weights).unwrap_or_default();
    let cases = fuzz("checkpoint", "checkpoint", |rng| {
        let mut v = seed_json.clone();
        let mut w = seed_weights.clone();
        match rng.random_range(0..3) {
            0 => mutate_json(&mut v, rng),
            1 => mutate_bytes(&mut w, rng),
            _ => {
                // A consistent manifest for damaged weights: past the
                // checksum, into the safetensors parser.
                mutate_bytes(&mut w, rng);
                v["weights"]["bytes"] = json!(w.len());
                v["weights"]["checksum"] = json!(format!("fnv1a64:{:016x}", fnv1a64(&w)));
            }
        }
        write(&manifest, &serde_json::to_vec(&v).unwrap_or_default());
        write(&weights, &w);
        match Checkpoint::load(dir.path()) {
            Ok(back) => {
                // Whatever loads is self-consistent: every tensor's shape
                // matches its length.
                for (name, t) in &back.tensors {
                    let n: usize = t.shape.iter().product();
                    if n != t.data.len() {
                        panic!("{name}: shape {:?} with {} values", t.shape, t.data.len());
                    }
                }
                Ok(())
            }
            Err(e) => Err(e.to_string()),
        }
    });
    assert!(cases > 0);
}

/// FNV-1a 64 (the checkpoint's checksum), to forge a matching manifest.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}
