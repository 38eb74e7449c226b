//! `yamata scene` through the binary: every format of the unbounded
//! capture loads with the trainer's loaders (`run::load_split` picks the
//! loader from the folder, as `yamata train --data` does), the object scene
//! is NeRF-synthetic, `--passers-by` writes masks the loader reads, and
//! bad arguments are one-line errors.

use std::path::Path;
use std::process::{Command, Output};

use yamata_nerf::dataset::Split;
use yamata_nerf::run;

fn yamata(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_yamata"))
        .args(args)
        .env("NODEVICE_SELECT", "1")
        .env_remove("YAMATA_BACKEND")
        .output()
        .unwrap_or_else(|e| panic!("the yamata binary runs: {e}"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap_or_else(|| panic!("utf-8 temp path"))
}

#[test]
fn every_format_of_the_unbounded_capture_loads() {
    let dir = tempfile::tempdir().unwrap();
    let formats = [("ngp", None), ("nerfstudio", Some("--distorted")), ("colmap-text", Some("--fisheye")), ("colmap-binary", Some("--distorted")), ("ngp", Some("--fisheye"))];
    for (n, (format, lens)) in formats.into_iter().enumerate() {
        let out = dir.path().join(n.to_string());
        let mut args = vec!["scene", "--format", format, "--out", s(&out), "--size", "16", "12", "--views", "8"];
        args.extend(lens);
        let o = yamata(&args);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{format}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(stdout.contains(format) && stdout.contains("8 views"), "{stdout}");
        let train = run::load_split(&out, Split::Train, 1).unwrap();
        let test = run::load_split(&out, Split::Test, 1).unwrap();
        assert_eq!((train.images.len(), test.images.len(), train.width, train.height), (7, 1, 16, 12), "{format}");
        assert_eq!(train.cameras[0].distortion.coefficients()[0] != 0.0, lens.is_some(), "{format} {lens:?}");
        assert_eq!(train.cameras[0].distortion.is_fisheye(), lens == Some("--fisheye"), "{format} {lens:?}");
        assert!(stdout.contains(if lens == Some("--fisheye") { ", fisheye" } else { "" }), "{stdout}");
        assert_eq!(test.images[0].path.file_name().unwrap(), "view_000.png", "{format}");
    }
    let out = dir.path().join("object");
    let o = yamata(&["scene", "--kind", "object", "--out", s(&out), "--size", "16", "16", "--views", "4"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(run::load_split(&out, Split::Train, 1).unwrap().images.len(), 4);
}

#[test]
fn passers_by_come_with_masks_in_the_json_formats() {
    let dir = tempfile::tempdir().unwrap();
    for format in ["nerfstudio", "ngp"] {
        let out = dir.path().join(format);
        let o = yamata(&["scene", "--format", format, "--out", s(&out), "--size", "16", "12", "--views", "8", "--passers-by"]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && stdout.contains("passers-by masked"), "{format}: {stdout} {}", String::from_utf8_lossy(&o.stderr));
        // Every training view masked, a passer-by's block out of each; the
        // held-out view clean and unmasked.
        let train = run::load_split(&out, Split::Train, 1).unwrap();
        assert!(train.images.iter().all(|im| im.mask.as_ref().is_some_and(|m| m.kept() < m.keep.len())), "{format}");
        assert!(run::load_split(&out, Split::Test, 1).unwrap().images[0].mask.is_none(), "{format}");
    }
    let out = dir.path().join("colmap");
    let o = yamata(&["scene", "--format", "colmap-binary", "--out", s(&out), "--size", "16", "12", "--views", "8", "--passers-by"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("COLMAP has no masks"));
    assert!(!out.join("masks").exists() && run::load_split(&out, Split::Train, 1).unwrap().images.iter().all(|im| im.mask.is_none()));
}

#[test]
fn bad_arguments_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    for (args, needle) in [
        (vec!["--views", "12"], "multiple of 8"),
        (vec!["--size", "4", "12"], "--size"),
        (vec!["--format", "blender"], "blender"),
    ] {
        let out = dir.path().join("x");
        let mut all = vec!["scene", "--out", s(&out)];
        all.extend(args);
        let o = yamata(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{all:?} succeeded");
        assert!(stderr.contains(needle) && !stderr.contains("panicked"), "{all:?}: {stderr}");
    }
}
