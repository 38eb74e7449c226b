//! Autotune (issue 10, item 2; CubeCL's autotune is the model): where a
//! component has several kernel variants with one contract (the MLP's tile
//! shape and weight-gradient reduction), the first use on a device + driver
//! times every candidate at the real size and keeps the fastest in an
//! on-disk cache; later runs read the choice back. `yamata devices` lists
//! what was chosen.
//!
//! - Off in the library (tests and embedders get the per-device defaults,
//!   so results do not depend on a timing); the binary turns it on with
//!   [`enable_from_env`], and `YAMATA_AUTOTUNE=off` keeps it off.
//! - The cache: `YAMATA_AUTOTUNE_CACHE`, else `$XDG_CACHE_HOME/yamata/
//!   autotune.json`, else `$HOME/.cache/yamata/autotune.json`. A cache that
//!   cannot be read or parsed is reported once and tuned afresh (never an
//!   error: it only holds timings); one that cannot be written, too.
//! - Keyed by device (`backend | name | driver`, so a driver update tunes
//!   again) and by choice (`mlp I=32 W=64 H=1 O=16 exp`: the shape).
//! - Every candidate is a conformance row on every backend within the same
//!   bounds (`tests/src/cases/mlp.rs`, `hash_grid.rs`), so any choice is a
//!   correct one.
//! - Tuned now: the MLP's forward shape, its backward shape and reduction
//!   (`model::mlp`), the hash grid's backward mode (`model::hash_grid`).
//! - Timing ([`tune`]): one untimed warm-up run per candidate, then
//!   [`ROUNDS`] rounds that run every candidate once, in an order rotated
//!   each round, keeping each candidate's fastest run. Interleaved, a burst
//!   of load from another process slows every candidate alike instead of
//!   the one being timed (timed one after another, best of 3 each, one
//!   PoCL tuning run put a candidate at half its real time and chose it).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};

use serde::{Deserialize, Serialize};
use yamata_compute::DeviceInfo;

/// The cache format's version (another version is tuned afresh). 2: the
/// MLP backward's candidates gained the split shape (`lanes/split`,
/// `blocked/split`, on GPUs), and the lanes kernels changed (two chains of
/// multiply-adds), so a version-1 cache's timings are stale. 3: timed
/// interleaved ([`ROUNDS`] rounds), so version-2 choices may be a noisy
/// machine's. 4: the MLP forward's candidates gained the wide shape. 5: the
/// OpenCL writer's lane structs made the wide kernels' arithmetic 16 wide
/// (512-bit on PoCL), so version-4 choices between the shapes are stale.
pub const FORMAT: u32 = 5;

/// Timed runs per candidate, one per round (after a warm-up).
pub const ROUNDS: usize = 5;

static ENABLED: AtomicBool = AtomicBool::new(false);

/// What `YAMATA_AUTOTUNE` holds, for a one-line error.
#[derive(Debug, thiserror::Error)]
#[error("YAMATA_AUTOTUNE={0}: expected `on` or `off`")]
pub struct BadPolicy(pub String);

/// Turn autotune on unless `YAMATA_AUTOTUNE=off` (the binary calls this).
pub fn enable_from_env() -> Result<bool, BadPolicy> {
    let on = match std::env::var("YAMATA_AUTOTUNE") {
        Err(_) => true,
        Ok(v) if v.eq_ignore_ascii_case("on") || v == "1" => true,
        Ok(v) if v.eq_ignore_ascii_case("off") || v == "0" => false,
        Ok(v) => return Err(BadPolicy(v)),
    };
    ENABLED.store(on, Ordering::Relaxed);
    Ok(on)
}

/// Turn autotune on or off in this process (tests of the autotune itself).
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// One tuned choice: the winner and every candidate's time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Choice {
    pub chosen: String,
    /// (candidate, milliseconds: its fastest of the interleaved runs).
    pub candidates: Vec<(String, f64)>,
    /// What was timed (e.g. "4096 rows, forward + backward").
    pub workload: String,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CacheFile {
    format: u32,
    /// Device key -> choice key -> choice.
    devices: BTreeMap<String, BTreeMap<String, Choice>>,
}

/// The cache's path (see the module docs); `None` without any home.
pub fn cache_path() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("YAMATA_AUTOTUNE_CACHE") {
        return Some(PathBuf::from(p));
    }
    let base = match std::env::var_os("XDG_CACHE_HOME") {
        Some(x) if !x.is_empty() => PathBuf::from(x),
        _ => PathBuf::from(std::env::var_os("HOME")?).join(".cache"),
    };
    Some(base.join("yamata").join("autotune.json"))
}

/// A device's key in the cache: a driver update is another device.
pub fn device_key(info: &DeviceInfo) -> String {
    format!("{} | {} | {}", info.backend, info.name, info.driver)
}

/// The process's copy of the cache (read once).
static CACHE: Mutex<Option<CacheFile>> = Mutex::new(None);

fn lock() -> MutexGuard<'static, Option<CacheFile>> {
    CACHE.lock().unwrap_or_else(PoisonError::into_inner)
}

fn read_cache() -> CacheFile {
    let Some(path) = cache_path() else { return CacheFile { format: FORMAT, ..Default::default() } };
    let fresh = CacheFile { format: FORMAT, ..Default::default() };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return fresh,
        Err(e) => {
            tracing::warn!("autotune cache {}: {e}; tuning afresh", path.display());
            return fresh;
        }
    };
    let de = &mut serde_json::Deserializer::from_str(&text);
    match serde_path_to_error::deserialize::<_, CacheFile>(de) {
        Ok(c) if c.format == FORMAT => c,
        Ok(c) => {
            tracing::warn!("autotune cache {}: format {} (this build reads {FORMAT}); tuning afresh", path.display(), c.format);
            fresh
        }
        Err(e) => {
            tracing::warn!("autotune cache {}: field `{}`: {}; tuning afresh", path.display(), e.path(), e.inner());
            fresh
        }
    }
}

fn with_cache<R>(f: impl FnOnce(&mut CacheFile) -> R) -> R {
    let mut guard = lock();
    let cache = guard.get_or_insert_with(read_cache);
    f(cache)
}

/// Every tuned choice of the device (for `yamata devices`), from the cache.
pub fn choices(info: &DeviceInfo) -> Vec<(String, Choice)> {
    with_cache(|c| c.devices.get(&device_key(info)).map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect()).unwrap_or_default())
}

/// Forget the process's copy (tests that point the cache elsewhere).
pub fn reload() {
    *lock() = None;
}

/// The cached choice `key` of the device, if one of `names`.
pub fn cached(info: &DeviceInfo, key: &str, names: &[&str]) -> Option<String> {
    with_cache(|c| {
        c.devices.get(&device_key(info)).and_then(|m| m.get(key)).map(|ch| ch.chosen.clone()).filter(|n| names.contains(&n.as_str()))
    })
}

/// Record a tuned choice and write the cache (a write error is reported,
/// not returned: the choice stands for this process).
pub fn store(info: &DeviceInfo, key: &str, choice: Choice) {
    let snapshot = with_cache(|c| {
        c.format = FORMAT;
        c.devices.entry(device_key(info)).or_default().insert(key.to_string(), choice);
        c.clone()
    });
    let Some(path) = cache_path() else { return };
    if let Some(dir) = path.parent() {
        if let Err(e) = std::fs::create_dir_all(dir) {
            tracing::warn!("autotune cache {}: {e}; the choice is not kept", dir.display());
            return;
        }
    }
    if let Err(e) = crate::io::write_json(&path, &snapshot) {
        tracing::warn!("autotune cache: {e}; the choice is not kept");
    }
}

/// The cached choice `key` of the device among `candidates`, or the fastest
/// of them as [`interleaved_times`] measures them with `run`, stored with
/// every candidate's time. `None` when none could be timed. The caller
/// checks [`enabled`].
pub fn tune<T: Copy, E>(
    info: &DeviceInfo,
    key: &str,
    candidates: &[(&str, T)],
    workload: &str,
    run: impl FnMut(usize, &T) -> Result<f64, E>,
) -> Option<T> {
    let names: Vec<&str> = candidates.iter().map(|c| c.0).collect();
    let pick = |name: &str| candidates.iter().find(|c| c.0 == name).map(|c| c.1);
    if let Some(hit) = cached(info, key, &names).and_then(|n| pick(&n)) {
        return Some(hit);
    }
    let values: Vec<T> = candidates.iter().map(|c| c.1).collect();
    let times: Vec<(String, f64)> =
        names.iter().zip(interleaved_times(&values, ROUNDS, run)).map(|(n, ms)| (n.to_string(), ms)).collect();
    let best = fastest(&times)?.to_string();
    tracing::info!("autotune {key} on {}: {best} ({times:?})", info.name);
    let chosen = pick(&best);
    store(info, key, Choice { chosen: best, candidates: times, workload: workload.to_string() });
    chosen
}

/// Each candidate's fastest of `rounds` runs (milliseconds), after one
/// untimed warm-up run each. `run(i, &candidates[i])` runs candidate i
/// once and returns its milliseconds (it prepares the candidate on its
/// first call and keeps it). Each round runs every candidate once, the
/// order rotated by one per round; a candidate whose run fails is left out
/// of the later rounds and timed as infinite.
pub fn interleaved_times<T, E>(candidates: &[T], rounds: usize, mut run: impl FnMut(usize, &T) -> Result<f64, E>) -> Vec<f64> {
    let n = candidates.len();
    // None: the candidate failed (its warm-up or a timed run).
    let mut best: Vec<Option<f64>> = candidates.iter().enumerate().map(|(i, c)| run(i, c).ok().map(|_| f64::INFINITY)).collect();
    for round in 0..rounds {
        for k in 0..n {
            let i = (round + k) % n;
            if let Some(fastest) = best[i] {
                best[i] = run(i, &candidates[i]).ok().map(|ms| fastest.min(ms));
            }
        }
    }
    best.into_iter().map(|ms| ms.unwrap_or(f64::INFINITY)).collect()
}

/// The fastest of `times` (name, best milliseconds); ties go to the first.
pub fn fastest(times: &[(String, f64)]) -> Option<&str> {
    times
        .iter()
        .filter(|(_, ms)| ms.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(n, _)| n.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fastest_ignores_failed_candidates_and_keeps_the_first_of_a_tie() {
        let t = |v: &[(&str, f64)]| v.iter().map(|(n, m)| (n.to_string(), *m)).collect::<Vec<_>>();
        assert_eq!(fastest(&t(&[("a", 3.0), ("b", 1.0), ("c", f64::INFINITY)])), Some("b"));
        assert_eq!(fastest(&t(&[("a", 2.0), ("b", 2.0)])), Some("a"));
        assert_eq!(fastest(&t(&[("a", f64::NAN)])), None);
    }

    #[test]
    fn interleaved_rounds_rotate_the_order_and_drop_a_failing_candidate() {
        let mut order = Vec::new();
        // Candidate 2 fails on its third call (its second timed run).
        let mut calls = [0; 3];
        let times = interleaved_times(&[10.0, 20.0, 30.0], 3, |i, &ms| {
            calls[i] += 1;
            order.push(i);
            if i == 2 && calls[i] == 3 {
                return Err(());
            }
            // Later runs are faster: the best is the last one timed.
            Ok(ms - calls[i] as f64)
        });
        // Warm-ups 0, 1, 2; then rounds starting at 0, 1 and 2; 2 left out after failing.
        assert_eq!(order, [0, 1, 2, 0, 1, 2, 1, 2, 0, 0, 1]);
        assert_eq!(times[0], 10.0 - 4.0);
        assert_eq!(times[1], 20.0 - 4.0);
        assert_eq!(times[2], f64::INFINITY);
        // A candidate failing its warm-up is never timed.
        let times = interleaved_times(&[1.0, 2.0], 2, |i, &ms| if i == 0 { Err(()) } else { Ok(ms) });
        assert_eq!(times, [f64::INFINITY, 2.0]);
    }
}
