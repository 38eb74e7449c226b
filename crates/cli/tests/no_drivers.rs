//! `yamata devices` on a machine without GPU drivers: one clear line per
//! backend naming what is missing and the package to install, exit 0, and the
//! CPU reference still runs. The drivers are hidden from this process only:
//! libvulkan is pointed at a path that does not exist, the Vulkan loader
//! (used by wgpu) at no driver manifest, and the OpenCL ICD loader at no
//! vendor directory.

use std::process::Command;

/// A developer machine without drivers (not CI, whatever the test runner's
/// environment says).
fn without_drivers(args: &[&str]) -> std::process::Output {
    without_drivers_in(args, None)
}

/// `ci`: the value of `CI`, or `None` for a machine outside CI.
fn without_drivers_in(args: &[&str], ci: Option<&str>) -> std::process::Output {
    let empty = std::env::temp_dir().join("yamata-no-drivers");
    let _ = std::fs::create_dir_all(&empty);
    let mut c = Command::new(env!("CARGO_BIN_EXE_yamata"));
    match ci {
        Some(v) => c.env("CI", v),
        None => c.env_remove("CI"),
    };
    c.args(args)
        .env("YAMATA_VULKAN_LIBRARY", "/nonexistent/libvulkan.so.1")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("OCL_ICD_VENDORS", &empty)
        .env("NODEVICE_SELECT", "1")
        .env_remove("YAMATA_BACKEND")
        .output()
        .expect("the yamata binary runs")
}

#[test]
fn devices_explains_every_missing_backend_and_keeps_the_cpu() {
    let out = without_drivers(&["devices"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}\n{stdout}\n{stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let line = |backend: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(backend))
            .unwrap_or_else(|| panic!("no line for {backend}:\n{stdout}"))
            .to_string()
    };
    let vulkan = line("vulkan");
    assert!(vulkan.contains("unavailable") && vulkan.contains("libvulkan.so.1") && vulkan.contains("apt-get install"), "{vulkan}");
    let wgpu = line("wgpu");
    assert!(wgpu.contains("unavailable") && wgpu.contains("mesa-vulkan-drivers"), "{wgpu}");
    let opencl = line("opencl");
    assert!(opencl.contains("unavailable") && opencl.contains("pocl-opencl-icd"), "{opencl}");
    assert!(line("cpu").contains("yamata reference"), "{stdout}");
    // auto fell through every missing backend to the reference.
    assert!(line("selected").contains("selected (auto): cpu"), "{stdout}");
}

#[test]
fn devices_json_marks_missing_backends_unavailable() {
    let out = without_drivers(&["devices", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("valid JSON");
    let list = v["backends"].as_array().expect("an array of backends");
    let by = |name: &str| list.iter().find(|b| b["backend"] == name).cloned().unwrap_or_default();
    for b in ["vulkan", "wgpu", "opencl"] {
        assert_eq!(by(b)["available"], false, "{b}: {}", by(b));
        assert!(by(b)["reason"].as_str().is_some_and(|r| !r.is_empty()));
    }
    assert_eq!(by("cpu")["available"], true);
    assert_eq!(v["selected"]["backend"], "cpu");
}

#[test]
fn in_ci_a_missing_backend_fails_the_suite_even_with_a_backend_chosen() {
    let out = without_drivers_in(&["conformance", "--backend", "cpu", "--filter", "primitives"], Some("true"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(stdout.contains("CI requires every backend") && stdout.contains("vulkan"), "{stdout}");
}

#[test]
fn auto_falls_through_to_the_cpu_reference() {
    // Nothing but the reference is left: `auto` runs the suite on it.
    let out = without_drivers(&["conformance", "--backend", "auto", "--filter", "primitives"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("primitives.axpy") && stdout.contains(" cpu "), "{stdout}");
}

#[test]
fn an_explicit_backend_without_its_driver_is_a_clear_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_yamata"))
        .args(["conformance", "--filter", "primitives"])
        .env("YAMATA_BACKEND", "vulkan")
        .env("YAMATA_VULKAN_LIBRARY", "/nonexistent/libvulkan.so.1")
        .output()
        .expect("the yamata binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("libvulkan.so.1") && stderr.contains("apt-get install") && !stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
}

#[test]
fn an_unknown_backend_name_is_rejected() {
    let out = Command::new(env!("CARGO_BIN_EXE_yamata"))
        .args(["devices", "--backend", "metal"])
        .output()
        .expect("the yamata binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("unknown backend `metal`"), "{stderr}");
}
