//! `YAMATA_AUTOTUNE`: `off` keeps the per-device defaults (and `yamata
//! devices` says so), a bad value is a one-line error naming the variable.

use std::process::Command;

fn yamata_devices(autotune: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_yamata"))
        .args(["--backend", "cpu", "devices"])
        .env("NODEVICE_SELECT", "1")
        .env("YAMATA_AUTOTUNE", autotune)
        .env_remove("YAMATA_BACKEND")
        .output()
        .unwrap_or_else(|e| panic!("the yamata binary runs: {e}"))
}

#[test]
fn off_is_reported_and_a_bad_value_is_one_line() {
    let off = yamata_devices("off");
    let stdout = String::from_utf8_lossy(&off.stdout);
    assert!(off.status.success(), "{stdout}");
    assert!(stdout.contains("autotune: off (YAMATA_AUTOTUNE=off)"), "{stdout}");
    assert!(stdout.contains("autotune cache: "), "{stdout}");

    let bad = yamata_devices("sometimes");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("YAMATA_AUTOTUNE=sometimes") && stderr.contains("`on` or `off`"), "{stderr}");
}
