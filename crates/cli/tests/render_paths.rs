//! `yamata render --path` end to end through the binary on the cpu
//! backend: a tiny `demo` run, then a 3-frame nerfstudio camera path and a
//! 2-keyframe instant-ngp path rendered from it, with no ffmpeg on the
//! `PATH` (the GIF fallback) and with one that fails (a warning, the PNGs
//! kept), and the one-line errors for paths that cannot be rendered.

mod common;

use std::path::Path;

use common::{ok_both, one_line_error, s, tiny_demo, yamata_with_path};

/// A PNG's size, from its IHDR chunk (bytes 16..24, big-endian).
fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(b.len() > 24 && &b[1..4] == b"PNG", "{} is not a PNG", p.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// A nerfstudio camera path through the first three training cameras of
/// the demo scene (their transform_matrix flattened row-major, as the
/// viewer writes camera_to_world), `w x h`.
fn nerfstudio_path(scene: &Path, w: u32, h: u32, camera_type: &str) -> String {
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(scene.join("transforms_train.json")).unwrap_or_default())
        .unwrap_or_else(|e| panic!("transforms_train.json: {e}"));
    let fov = t["camera_angle_x"].as_f64().unwrap_or(0.7).to_degrees();
    let frames: Vec<serde_json::Value> = (0..3)
        .map(|i| {
            let m: Vec<f64> = t["frames"][i]["transform_matrix"]
                .as_array()
                .into_iter()
                .flatten()
                .flat_map(|row| row.as_array().into_iter().flatten().filter_map(|x| x.as_f64()))
                .collect();
            assert_eq!(m.len(), 16);
            serde_json::json!({ "camera_to_world": m, "fov": fov, "aspect": f64::from(w) / f64::from(h) })
        })
        .collect();
    serde_json::json!({
        "default_fov": fov, "default_transition_sec": 1.0, "keyframes": [],
        "camera_type": camera_type, "render_height": h, "render_width": w, "fps": 24, "seconds": 0.125,
        "is_cycle": false, "smoothness_value": 0.5, "camera_path": frames, "crop": null,
    })
    .to_string()
}

#[test]
fn camera_paths_render_to_png_frames_and_a_gif_without_ffmpeg() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let run = dir.path().join("run");
    tiny_demo(&run);
    // No ffmpeg anywhere on this PATH.
    let empty = dir.path().join("empty-bin");
    std::fs::create_dir_all(&empty).unwrap_or_else(|e| panic!("{e}"));

    let path = dir.path().join("camera_path.json");
    std::fs::write(&path, nerfstudio_path(&run.join("scene"), 20, 14, "perspective")).unwrap_or_else(|e| panic!("{e}"));
    let out = dir.path().join("frames");
    let (stdout, _) = ok_both(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&path), "--out", s(&out)], &empty));
    assert!(stdout.contains("rendered 3 frames (20x14") && stdout.contains("GIF") && stdout.contains("ffmpeg is not on the PATH"), "{stdout}");
    for i in 0..3 {
        assert_eq!(png_size(&out.join(format!("frame_{i:04}.png"))), (20, 14));
    }
    assert!(!out.join("frame_0003.png").exists());
    let gif = std::fs::read(out.join("camera_path.gif")).unwrap_or_default();
    assert!(gif.starts_with(b"GIF89a") && u16::from_le_bytes([gif[6], gif[7]]) == 20, "a 20 px wide GIF");

    // A failing ffmpeg: one warning line, the GIF instead, every PNG kept;
    // --width alone keeps the path's aspect ratio.
    let bin = dir.path().join("bad-bin");
    std::fs::create_dir_all(&bin).unwrap_or_else(|e| panic!("{e}"));
    let ffmpeg = bin.join("ffmpeg");
    std::fs::write(&ffmpeg, "#!/bin/sh\necho 'libx264: encoder not found' >&2\nexit 1\n").unwrap_or_else(|e| panic!("{e}"));
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&ffmpeg, std::fs::Permissions::from_mode(0o755)).unwrap_or_else(|e| panic!("{e}"));
    }
    let out2 = dir.path().join("frames2");
    let (stdout, stderr) = ok_both(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&path), "--width", "10", "--out", s(&out2)], &bin));
    assert!(stdout.contains("rendered 3 frames (10x7") && stdout.contains("ffmpeg failed"), "{stdout}");
    let warning: Vec<&str> = stderr.lines().filter(|l| l.contains("ffmpeg")).collect();
    assert!(warning.len() == 1 && warning[0].contains("encoder not found") && warning[0].contains("PNG frames are kept"), "{stderr}");
    assert!(out2.join("camera_path.gif").is_file() && !out2.join("camera_path.mp4").exists());
    assert_eq!(png_size(&out2.join("frame_0002.png")), (10, 7));

    // An instant-ngp path of two keyframes, sampled into 2 frames at the
    // run's dataset's size: instant-ngp cameras at ngp z = -0.8 (world
    // x = -3.9 with the default scale and offset) looking along ngp +z
    // (world +x, at the scene), turned 180 degrees about their view axis
    // so that world +z is up.
    let ngp = dir.path().join("base_cam.json");
    let key = |x: f64| serde_json::json!({ "R": [0.0, 0.0, 1.0, 0.0], "T": [0.5 + x, 0.5, -0.8], "fov": 45.0, "slice": 0.0, "scale": 1.0, "aperture_size": 0.0 });
    let text = serde_json::json!({ "loop": false, "time": 0.0, "path": [key(0.0), key(0.1)], "spline_order": 1 }).to_string();
    std::fs::write(&ngp, text).unwrap_or_else(|e| panic!("{e}"));
    let out3 = dir.path().join("frames3");
    let (stdout, _) = ok_both(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&ngp), "--frames", "2", "--out", s(&out3)], &empty));
    assert!(stdout.contains("rendered 2 frames (16x16") && stdout.contains("base_cam.gif"), "{stdout}");
    assert_eq!(png_size(&out3.join("frame_0001.png")), (16, 16));

    // Paths that cannot be rendered: one line naming the file and the field.
    let fisheye = dir.path().join("fisheye.json");
    std::fs::write(&fisheye, nerfstudio_path(&run.join("scene"), 20, 14, "fisheye")).unwrap_or_else(|e| panic!("{e}"));
    one_line_error(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&fisheye)], &empty), &["fisheye.json", "camera_type", "perspective"]);
    one_line_error(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&path), "--frames", "5"], &empty), &["--frames"]);
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, r#"{"camera_path": [{"camera_to_world": [1, 0, 0], "fov": 50}], "render_width": 8, "render_height": 8, "fps": 1, "seconds": 1}"#)
        .unwrap_or_else(|e| panic!("{e}"));
    one_line_error(&yamata_with_path(&["render", "--checkpoint", s(&run), "--path", s(&broken)], &empty), &["broken.json", "camera_path[0].camera_to_world", "16"]);
}
