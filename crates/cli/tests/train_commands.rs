//! The NeRF commands end to end through the binary, on the cpu backend
//! (always there): `demo` on a tiny built-in scene, then `eval` (normal and
//! `--uniform`), `render --orbit`, `train --resume`, and the one-line
//! errors for a missing dataset and a missing checkpoint.

mod common;

use common::{ok, one_line_error, yamata, SMALL};

#[test]
fn demo_then_eval_render_and_resume() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let out = dir.path().join("run");
    let out_s = out.to_str().unwrap_or_else(|| panic!("utf-8 temp path"));
    let small = ["--batch-samples", "2048", "--max-rays", "1024", "--occupancy-res", "16", "--log2-hashmap-size", "14"];
    let mut args = vec!["demo", "--out", out_s, "--size", "24", "--views", "6", "--max-seconds", "4", "--orbit", "2"];
    args.extend(["--eval-views", "1", "--curve-points", "4", "--curve-rays", "256"]);
    args.extend(small);
    let stdout = ok(&yamata(&args));
    assert!(stdout.contains("PSNR") && stdout.contains("orbit.gif"), "{stdout}");
    let metrics: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("metrics.json")).unwrap_or_else(|e| panic!("metrics.json: {e}")),
    )
    .unwrap_or_else(|e| panic!("metrics.json: {e}"));
    for key in ["backend", "device", "steps", "train_seconds", "psnr", "ssim", "background", "samples_per_ray", "rays_per_second", "curve"] {
        assert!(metrics.get(key).is_some(), "metrics.json lacks {key}: {metrics}");
    }
    assert_eq!(metrics["backend"], "cpu");
    assert_eq!(metrics["background"], "white");
    assert!(metrics["curve"].as_array().is_some_and(|c| c.len() >= 2), "{}", metrics["curve"]);
    for f in ["psnr.svg", "test/000.png", "test/000_depth.png", "test/000_opacity.png", "orbit/orbit.gif", "checkpoint.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The weights are one generation's file, `checkpoint.NNNNNN.safetensors`.
    let weights = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("checkpoint.") && n.ends_with(".safetensors"))
        .count();
    assert_eq!(weights, 1, "one generation of weights in {}", out.display());

    let eval = ok(&yamata(&["eval", "--checkpoint", out_s, "--eval-views", "1"]));
    assert!(eval.contains("occupancy grid + early stop"), "{eval}");
    let uniform = ok(&yamata(&["eval", "--checkpoint", out_s, "--eval-views", "1", "--uniform"]));
    assert!(uniform.contains("uniform marching"), "{uniform}");
    assert!(out.join("eval_test/eval.json").is_file() && out.join("eval_test_uniform/eval.json").is_file());

    let frames = dir.path().join("frames");
    let render = ok(&yamata(&["render", "--checkpoint", out_s, "--orbit", "3", "--out", frames.to_str().unwrap_or_default()]));
    assert!(render.contains("rendered 3 frames"), "{render}");
    assert!(frames.join("orbit.gif").is_file() && frames.join("frame_0002.png").is_file());

    // Resume: the step count continues from the checkpoint.
    let steps = metrics["steps"].as_u64().unwrap_or(0);
    let scene = out.join("scene");
    let more = steps + 3;
    let resumed = ok(&yamata(&[
        "train", "--data", scene.to_str().unwrap_or_default(), "--out", out_s, "--steps", &more.to_string(), "--resume",
        "--eval-views", "1",
    ]));
    assert!(resumed.contains(&format!("trained   {more} steps")), "{resumed}");
}

#[test]
fn missing_inputs_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let p = dir.path().to_str().unwrap_or_default();
    one_line_error(&yamata(&["train", "--data", p, "--steps", "1"]), &["transforms_train.json", "transforms.json"]);
    one_line_error(&yamata(&["eval", "--checkpoint", p]), &["checkpoint.json", "not found"]);
    // clap's own message (its first line names the flag and the choices).
    let bad = yamata(&["train", "--data", p, "--steps", "1", "--table-precision", "bf16"]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && !stderr.contains("panicked"), "{stderr}");
    assert!(stderr.lines().next().is_some_and(|l| l.contains("--table-precision") && l.contains("expected f32 or f16")), "{stderr}");
}

#[test]
fn a_conformance_run_that_checks_nothing_fails() {
    let out = yamata(&["conformance", "--filter", "no_such_case"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "zero rows passed:\n{stdout}");
    assert!(stdout.contains("nothing was checked") && stdout.contains("0 passed, 1 failed"), "{stdout}");
}

#[test]
fn budgets_and_sizes_that_cannot_run_are_one_line_errors_before_any_work() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let p = dir.path().to_str().unwrap_or_default();
    // The budget is checked before the (missing) dataset is read.
    for (flag, value) in [("--steps", "0"), ("--max-seconds", "0"), ("--max-seconds", "-5"), ("--max-seconds", "NaN"), ("--max-seconds", "inf")] {
        one_line_error(&yamata(&["train", "--data", p, &format!("{flag}={value}")]), &[flag]);
    }
    let out = dir.path().join("demo");
    let out_s = out.to_str().unwrap_or_default();
    for (flag, value) in [("--orbit", "0"), ("--eval-views", "0"), ("--curve-rays", "4000000000"), ("--curve-points", "0"), ("--checkpoint-seconds", "-1"), ("--checkpoint-every", "0")] {
        one_line_error(&yamata(&["demo", "--out", out_s, "--max-seconds", "1", &format!("{flag}={value}")]), &[flag]);
        assert!(!out.join("scene").exists(), "{flag} {value}: the scene was rendered before the check");
    }
}

/// The PSNR curve's evaluations stay under `CURVE_MAX_SHARE` (25%) of the
/// training seconds: asked for a point every few milliseconds of a 6 s run
/// (each costs ~0.25 s here, twice that on a machine busy with other
/// tests: a 3 s run then had room for the first and the last point only),
/// the run leaves points out and says so.
#[test]
fn the_curve_costs_at_most_a_quarter_of_the_training_time() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let out = dir.path().join("run");
    let out_s = out.to_str().unwrap_or_else(|| panic!("utf-8 temp path"));
    let mut args = vec!["demo", "--out", out_s, "--size", "16", "--views", "4", "--max-seconds", "6", "--orbit", "1"];
    args.extend(["--eval-views", "1", "--curve-points", "500", "--curve-rays", "64"]);
    args.extend(SMALL);
    let stdout = ok(&yamata(&args));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap_or_default())
        .unwrap_or_else(|e| panic!("metrics.json: {e}"));
    let (train, curve) = (m["train_seconds"].as_f64().unwrap_or(0.0), m["curve_seconds"].as_f64().unwrap_or(-1.0));
    let (points, skipped) = (m["curve"].as_array().map_or(0, Vec::len), m["curve_skipped"].as_u64().unwrap_or(0));
    assert!(skipped > 0, "{points} points, none left out: {stdout}");
    assert!(stdout.contains("left out to stay under 25%"), "{stdout}");
    // Each intermediate point starts under the share, and the last is
    // always taken: about two points' cost over at most.
    assert!(points >= 3, "the share leaves room for points between the first and the last: {points}");
    let per_point = curve / points as f64;
    assert!(curve > 0.0 && curve <= 0.25 * train + 2.5 * per_point, "curve {curve:.2} s of {train:.2} s training, {points} points");
}
