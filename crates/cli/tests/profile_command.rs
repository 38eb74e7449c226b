//! `yamata profile`: a training step kernel by kernel, on the cpu backend
//! (always built in) so the test runs everywhere.

mod common;

use common::{ok, one_line_error, s, yamata};

#[test]
fn profile_prints_every_kernel_of_a_step_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("prof");
    let stdout = ok(&yamata(&["profile", "--warmup-seconds", "0", "--steps", "2", "--out", s(&out)]));
    // The step's kernels, each named family::entry, with launches and time
    // (the cpu device is a CPU device: the hash grid's forward in quads).
    for kernel in ["mlp::forward", "mlp::backward", "hash_grid::forward_quads", "adam::update", "loss::loss", "volume_render::backward"] {
        assert!(stdout.contains(&format!("| {kernel} |")), "{kernel} missing:\n{stdout}");
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("profile.json")).unwrap()).unwrap();
    let p = &json[0];
    assert_eq!(p["backend"], "cpu");
    assert_eq!(p["steps"], 2);
    // One step: at least the march count and the training submission, and
    // the device time (the cpu backend times every command) within the wall.
    assert!(p["submissions_per_step"].as_f64().unwrap() >= 2.0, "{p}");
    assert!(p["reads_per_step"].as_f64().unwrap() >= 2.0, "{p}");
    let wall = p["wall_ms_per_step"].as_f64().unwrap();
    let device = p["device_ms_per_step"].as_f64().unwrap();
    assert!(device > 0.0 && device <= wall, "device {device} ms, wall {wall} ms");
    assert!(p["samples_per_step"].as_f64().unwrap() > 0.0, "{p}");
}

#[test]
fn profile_rejects_zero_steps_and_missing_data() {
    one_line_error(&yamata(&["profile", "--steps", "0"]), &["--steps 0"]);
    one_line_error(&yamata(&["profile", "--data", "/no/such/dir"]), &["--data", "/no/such/dir"]);
}
