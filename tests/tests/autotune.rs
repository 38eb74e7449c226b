//! Autotune (issue 10, item 2; `yamata_nerf::model::autotune`): on a device
//! with kernel variants (PoCL here), the first network (and hash grid) built with autotune
//! on times every candidate and writes the cache; the next one reads the
//! choice back without timing; a corrupt cache is tuned afresh, never an
//! error; with autotune off the device's defaults are built.
//!
//! One test: the autotune's switch and cache are process-wide. Without a
//! driver the test prints why and passes, except in CI (`CI=true`).

use yamata::BackendKind;
use yamata_conformance::cases::device_or_skip;
use yamata_nerf::model::autotune;
use yamata_nerf::model::hash_grid::{BackwardMode, HashGrid, HashGridConfig};
use yamata_nerf::model::mlp::{tune_key, Mlp, MlpConfig, MlpVariant, OutputActivation};

#[test]
fn first_use_times_the_candidates_and_later_uses_read_the_cache() {
    let Some(device) = device_or_skip(BackendKind::OpenCl, "autotune") else { return };
    let d = device.as_ref();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("nested").join("autotune.json");
    // Set before any thread reads it; this test binary has this one test.
    std::env::set_var("YAMATA_AUTOTUNE_CACHE", &cache);
    autotune::reload();
    let config = MlpConfig::new(32, 16, 64, 1, OutputActivation::Exponential);

    // Off: the defaults, nothing written.
    autotune::set_enabled(false);
    let off = Mlp::new(d, &config, 1024).unwrap();
    assert_eq!(off.variant(), MlpVariant::for_device(d, &config));
    assert!(!cache.exists());

    // On, first use: every candidate timed, the fastest built and cached.
    autotune::set_enabled(true);
    let tuned = Mlp::new(d, &config, 1024).unwrap();
    let text = std::fs::read_to_string(&cache).unwrap();
    let choices = autotune::choices(d.info());
    let names: Vec<&str> = choices.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(names, [tune_key("backward", &config), tune_key("forward", &config)], "{text}");
    for (key, c) in &choices {
        // PoCL has the three shapes and (512 KiB of workgroup memory) both reductions.
        let want = if key.contains("forward") { 3 } else { 6 };
        assert_eq!(c.candidates.len(), want, "{key}: {c:?}");
        assert!(c.candidates.iter().all(|(_, ms)| ms.is_finite() && *ms > 0.0), "{key}: {c:?}");
        let best = c.candidates.iter().map(|(_, ms)| *ms).fold(f64::INFINITY, f64::min);
        let chosen = c.candidates.iter().find(|(n, _)| *n == c.chosen).map(|(_, ms)| *ms);
        assert_eq!(chosen, Some(best), "{key}: the chosen candidate is the fastest: {c:?}");
    }

    // Later uses, in this process and (read from disk) in a fresh one: the
    // same variant, and the cache is not rewritten (no timing).
    let before = std::fs::metadata(&cache).unwrap().modified().unwrap();
    assert_eq!(Mlp::new(d, &config, 1024).unwrap().variant(), tuned.variant());
    autotune::reload();
    assert_eq!(Mlp::new(d, &config, 1024).unwrap().variant(), tuned.variant());
    assert_eq!(std::fs::metadata(&cache).unwrap().modified().unwrap(), before);
    assert_eq!(std::fs::read_to_string(&cache).unwrap(), text);

    // The hash grid's backward mode: its three modes timed, the fastest kept.
    let grid_config = HashGridConfig { log2_hashmap_size: 15, ..HashGridConfig::default() };
    let grid = HashGrid::new(d, grid_config).unwrap();
    let choices = autotune::choices(d.info());
    let (_, hash) = choices.iter().find(|(k, _)| k.starts_with("hash_grid backward")).expect("a hash grid choice");
    assert_eq!(hash.candidates.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["merged", "atomic", "per-level"]);
    let want = match hash.chosen.as_str() {
        "merged" => BackwardMode::Merged,
        "atomic" => BackwardMode::Atomic,
        other => {
            assert_eq!(other, "per-level");
            BackwardMode::PerLevel
        }
    };
    assert_eq!(grid.backward_mode(), want);
    // ...and its forward's shape, from the same grid.
    let (_, shape) = choices.iter().find(|(k, _)| k.starts_with("hash_grid forward")).expect("a hash grid forward choice");
    assert_eq!(shape.candidates.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["points", "quads"]);
    assert!(shape.candidates.iter().all(|(_, ms)| ms.is_finite() && *ms > 0.0), "{shape:?}");
    assert_eq!(grid.forward_shape().name(), shape.chosen);

    // A corrupt cache: tuned afresh and rewritten, not an error.
    std::fs::write(&cache, "{ not json").unwrap();
    autotune::reload();
    Mlp::new(d, &config, 1024).unwrap();
    let again = std::fs::read_to_string(&cache).unwrap();
    assert!(again.contains(&tune_key("forward", &config)), "{again}");
    autotune::set_enabled(false);
}
