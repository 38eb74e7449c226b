//! What the binary's end-to-end tests share: running `yamata` on the cpu
//! backend (always there) and checking its output.
// Each test file uses its own subset.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// `yamata --backend cpu ARGS`, with Mesa's device-select layer quiet and no
/// backend from the environment.
pub fn yamata(args: &[&str]) -> Output {
    command(args).output().unwrap_or_else(|e| panic!("the yamata binary runs: {e}"))
}

/// [`yamata`] with `PATH` set to `path_env` (to hide or fake ffmpeg).
pub fn yamata_with_path(args: &[&str], path_env: &Path) -> Output {
    command(args).env("PATH", path_env).output().unwrap_or_else(|e| panic!("the yamata binary runs: {e}"))
}

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_yamata"));
    c.args(["--backend", "cpu"]).args(args).env("NODEVICE_SELECT", "1").env_remove("YAMATA_BACKEND");
    c
}

/// A successful run's stdout and stderr (no panic in either).
pub fn ok_both(out: &Output) -> (String, String) {
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "exit {:?}\n{stdout}\n{stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
    (stdout, stderr)
}

/// A successful run's stdout.
pub fn ok(out: &Output) -> String {
    ok_both(out).0
}

/// A failed run whose whole stderr is one line holding every needle.
pub fn one_line_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "succeeded:\n{stderr}");
    let line = stderr.trim();
    assert!(!line.contains('\n') && !line.contains("panicked"), "{stderr}");
    for n in needles {
        assert!(line.contains(n), "`{n}` not in: {line}");
    }
}

/// A temp path as the `&str` an argument list needs.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_else(|| panic!("utf-8 temp path"))
}

/// The small model and batch every tiny CLI run uses.
pub const SMALL: [&str; 8] = ["--batch-samples", "2048", "--max-rays", "1024", "--occupancy-res", "16", "--log2-hashmap-size", "14"];

/// `yamata demo` on a 16-pixel, 4-view built-in scene for 2 s into `out`.
pub fn tiny_demo(out: &Path) {
    let mut args = vec!["demo", "--out", s(out), "--size", "16", "--views", "4", "--max-seconds", "2", "--orbit", "1"];
    args.extend(["--eval-views", "1", "--curve-points", "2", "--curve-rays", "64"]);
    args.extend(SMALL);
    ok(&yamata(&args));
}
