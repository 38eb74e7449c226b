//! `yamata export mesh` and `yamata export points` through the binary on
//! the cpu backend, from a tiny `demo` run: the files parse as what their
//! headers say (binary PLY, OBJ), the preview PNG has its size, and bad
//! arguments are one-line errors. Accuracy against the true surfaces is
//! `tests/tests/export_mesh.rs`; closedness is beside the marching cubes.

mod common;

use std::path::Path;

use common::{ok, one_line_error, s, tiny_demo, yamata, SMALL};

/// The element counts of a binary PLY header, and the bytes after it.
fn ply_counts(p: &Path) -> (usize, usize, usize) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let end = b"end_header\n";
    let at = b.windows(end.len()).position(|w| w == end).unwrap_or_else(|| panic!("{}: no PLY header", p.display())) + end.len();
    let head = String::from_utf8_lossy(&b[..at]).to_string();
    assert!(head.starts_with("ply\nformat binary_little_endian 1.0\n"), "{head}");
    let count = |name: &str| head.lines().find_map(|l| l.strip_prefix(&format!("element {name} "))).map_or(0, |n| n.parse().unwrap_or(0));
    (count("vertex"), count("face"), b.len() - at)
}

#[test]
fn a_run_exports_a_mesh_a_point_cloud_and_a_preview() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    // The demo's scene, then a run of a fixed number of steps (a time
    // budget makes a loaded machine's field fainter).
    let demo = dir.path().join("demo");
    tiny_demo(&demo);
    let (scene, run) = (demo.join("scene"), dir.path().join("run"));
    let mut args = vec!["train", "--data", s(&scene), "--out", s(&run), "--steps", "60", "--eval-views", "1"];
    args.extend(["--curve-points", "2", "--curve-rays", "64"]);
    args.extend(SMALL);
    ok(&yamata(&args));

    // A low threshold: 60 small steps leave a faint field.
    let mesh = dir.path().join("out/mesh.ply");
    let png = dir.path().join("mesh.png");
    let stdout = ok(&yamata(&["export", "mesh", "--checkpoint", s(&run), "--res", "24", "--threshold", "0.5", "--out", s(&mesh), "--preview", s(&png), "--preview-width", "40"]));
    assert!(stdout.contains("vertices") && stdout.contains("24^3 lattice"), "{stdout}");
    let (v, f, body) = ply_counts(&mesh);
    assert!(v > 0 && f > 0, "an empty mesh: {stdout}");
    // Position and normal (6 floats) + 3 colour bytes a vertex, a count
    // byte + 3 ints a face.
    assert_eq!(body, 27 * v + 13 * f);
    let b = std::fs::read(&png).unwrap_or_default();
    assert!(b.len() > 24 && &b[1..4] == b"PNG");
    assert_eq!(u32::from_be_bytes([b[16], b[17], b[18], b[19]]), 40);

    let obj = dir.path().join("mesh.obj");
    ok(&yamata(&["export", "mesh", "--checkpoint", s(&run), "--res", "24", "--threshold", "0.5", "--out", s(&obj)]));
    let text = std::fs::read_to_string(&obj).unwrap_or_default();
    assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), v, "the OBJ has the PLY's vertices");
    assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), f);

    let points = dir.path().join("points.ply");
    let stdout = ok(&yamata(&["export", "points", "--checkpoint", s(&run), "--downscale", "1", "--min-opacity", "0.1", "--out", s(&points)]));
    let (n, faces, body) = ply_counts(&points);
    assert!(n > 0 && faces == 0 && body == 15 * n, "{stdout}");
    assert!(stdout.contains("from 4 train views"), "{stdout}");

    one_line_error(&yamata(&["export", "mesh", "--checkpoint", s(&run), "--res", "4"]), &["--res 4", "8 to 1024"]);
    one_line_error(&yamata(&["export", "mesh", "--checkpoint", s(&run), "--threshold", "0"]), &["--threshold 0"]);
    one_line_error(&yamata(&["export", "mesh", "--checkpoint", s(&run), "--out", s(dir.path())]), &["--out is a folder"]);
    one_line_error(&yamata(&["export", "points", "--checkpoint", s(&dir.path().join("nothing")), "--out", s(&points)]), &["nothing"]);
}
