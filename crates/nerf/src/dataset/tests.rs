//! Loader tests over tiny fixture datasets written into temp dirs.

use std::path::Path;

use serde_json::json;

use super::*;

fn write_rgba8(path: &Path, w: u32, h: u32, px: impl Fn(u32, u32) -> [u8; 4]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::RgbaImage::from_fn(w, h, |x, y| image::Rgba(px(x, y)))
        .save(path)
        .unwrap();
}

fn write_rgb16(path: &Path, w: u32, h: u32, px: impl Fn(u32, u32) -> [u16; 3]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(w, h, |x, y| image::Rgb(px(x, y)))
        .save(path)
        .unwrap();
}

fn pose(angle: f32, t: [f32; 3]) -> serde_json::Value {
    let (s, c) = angle.sin_cos();
    json!([
        [c, 0.0, s, t[0]],
        [0.0, 1.0, 0.0, t[1]],
        [-s, 0.0, c, t[2]],
        [0.0, 0.0, 0.0, 1.0]
    ])
}

fn write_json(path: &Path, v: &serde_json::Value) {
    std::fs::write(path, serde_json::to_string_pretty(v).unwrap()).unwrap();
}

/// A 2-frame 4x2 Blender scene; returns the JSON so tests can break it.
fn blender_fixture(dir: &Path) -> serde_json::Value {
    write_rgba8(&dir.join("train/r_0.png"), 4, 2, |x, y| {
        [(x * 60) as u8, (y * 100) as u8, 7, 255 - (x * 50) as u8]
    });
    write_rgba8(&dir.join("train/r_1.png"), 4, 2, |_, _| [10, 20, 30, 0]);
    let v = json!({
        "camera_angle_x": 0.69,
        "frames": [
            {"file_path": "./train/r_0", "rotation": 0.01, "transform_matrix": pose(0.3, [0.0, 1.0, 4.0])},
            {"file_path": "./train/r_1", "rotation": 0.01, "transform_matrix": pose(0.6, [2.0, 0.0, 3.0])},
        ]
    });
    write_json(&dir.join("transforms_train.json"), &v);
    v
}

fn assert_err(err: DatasetError, file: &str, field: &str) {
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "not one line: {msg}");
    assert!(msg.contains(file), "`{msg}` does not name file {file}");
    assert!(msg.contains(field), "`{msg}` does not name field {field}");
}

fn blender_err(edit: impl FnOnce(&Path, &mut serde_json::Value)) -> DatasetError {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = blender_fixture(tmp.path());
    edit(tmp.path(), &mut v);
    write_json(&tmp.path().join("transforms_train.json"), &v);
    load_blender(tmp.path(), Split::Train, LoadOptions::default()).unwrap_err()
}

#[test]
fn blender_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    blender_fixture(tmp.path());
    let d = load_blender(tmp.path(), Split::Train, LoadOptions::default()).unwrap();
    assert_eq!(
        (d.width, d.height, d.images.len(), d.cameras.len()),
        (4, 2, 2, 2)
    );
    let px = |x: usize, y: usize| d.images[0].rgba(y * 4 + x);
    let want = [120.0 / 255.0, 100.0 / 255.0, 7.0 / 255.0, 155.0 / 255.0];
    for (a, b) in px(2, 1).iter().zip(want) {
        assert!((a - b).abs() < 1e-6);
    }
    let f = 0.5 * 4.0 / (0.5f32 * 0.69).tan();
    let cam = d.cameras[1];
    assert!((cam.fx - f).abs() < 1e-4 && (cam.fy - f).abs() < 1e-4);
    assert_eq!((cam.cx, cam.cy), (2.0, 1.0));
    assert_eq!(cam.c2w[0][3], 2.0);
    assert!((cam.c2w[0][0] - 0.6f32.cos()).abs() < 1e-6);
    assert_eq!(cam.distortion, Distortion::default());
    assert_eq!(d.images[1].rgba(0)[3], 0.0);
    // 8-bit files stay 8 bits on the host.
    assert!(matches!(d.images[0].pixels, Pixels::Rgba8(_)));
    // The first views alone: their images and cameras, the rest unchanged.
    let first = d.first_views(1);
    assert_eq!((first.images.len(), first.cameras.len(), first.width, first.height), (1, 1, 4, 2));
    assert_eq!(first.cameras[0], d.cameras[0]);
    assert_eq!(first.images[0].rgba(5), d.images[0].rgba(5));
    assert_eq!((first.aabb_scale, first.scale, first.offset), (d.aabb_scale, d.scale, d.offset));
    assert_eq!(d.first_views(9).images.len(), 2);
}

#[test]
fn blender_downscale_box_filter() {
    let tmp = tempfile::tempdir().unwrap();
    blender_fixture(tmp.path());
    let d = load_blender(tmp.path(), Split::Train, LoadOptions { downscale: 2, ..LoadOptions::default() }).unwrap();
    assert_eq!((d.width, d.height), (2, 1));
    // Block x in {0,1}, y in {0,1} of image 0: alpha mean of 255, 205 (twice).
    let a = d.images[0].rgba(0)[3];
    assert!((a - (255.0 + 205.0) / 2.0 / 255.0).abs() < 1e-5);
    // Red, premultiplied mean: (0 * 255 + 60 * 205) / (255 + 205).
    let r = d.images[0].rgba(0)[0];
    assert!((r - 60.0 * 205.0 / 460.0 / 255.0).abs() < 1e-5);
    // Fully transparent image: color 0, alpha 0.
    assert_eq!(d.images[1].rgba(0), [0.0; 4]);
    let f = 0.5 * 4.0 / (0.5f32 * 0.69).tan() / 2.0;
    assert!((d.cameras[0].fx - f).abs() < 1e-4);
    assert_eq!((d.cameras[0].cx, d.cameras[0].cy), (1.0, 0.5));
}

#[test]
fn sixteen_bit_rgb_decodes_with_opaque_alpha() {
    let tmp = tempfile::tempdir().unwrap();
    blender_fixture(tmp.path());
    write_rgb16(&tmp.path().join("train/r_1.png"), 4, 2, |x, _| {
        [x as u16 * 1000, 65535, 0]
    });
    let d = load_blender(tmp.path(), Split::Train, LoadOptions::default()).unwrap();
    let px = d.images[1].rgba(3);
    assert_eq!(d.images[1].file_bits, 16);
    assert!((px[0] - 3000.0 / 65535.0).abs() < 1e-6);
    assert_eq!((px[1], px[2], px[3]), (1.0, 0.0, 1.0));
}

#[test]
fn background_composite() {
    // 16-bit channels: 0.5, 0.25, 1.0, 0.75 and 0.25 are exact in them
    // up to 1/65535, and so are the composites below.
    let q = |v: f32| (v * 65535.0).round() as u16;
    let img = Image {
        width: 2,
        height: 1,
        pixels: Pixels::Rgba16([0.5, 0.25, 1.0, 0.5, 0.25, 0.25, 0.25, 1.0].map(q).to_vec()),
        file_bits: 16,
        path: "x".into(),
        mask: None,
    };
    let close = |got: Vec<f32>, want: [f32; 6]| {
        assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 2e-5), "{got:?} != {want:?}");
    };
    close(Background::White.composite(&img, 0), [0.75, 0.625, 1.0, 0.25, 0.25, 0.25]);
    close(Background::Black.composite(&img, 0), [0.25, 0.125, 0.5, 0.25, 0.25, 0.25]);
    let r1 = Background::Random.composite(&img, 7);
    assert_eq!(r1, Background::Random.composite(&img, 7));
    close(r1.clone(), [r1[0], r1[1], r1[2], 0.25, 0.25, 0.25]);
    assert!(r1[..3].iter().all(|&c| (0.0..=1.0).contains(&c)));
    assert_eq!("black".parse::<Background>(), Ok(Background::Black));
    assert!("grey".parse::<Background>().is_err());
}

fn ngp_fixture(dir: &Path) -> serde_json::Value {
    let mut frames = Vec::new();
    for i in 0..4u32 {
        let name = format!("images/{i:03}.png");
        write_rgba8(&dir.join(&name), 6, 4, |x, _| {
            [(i * 50) as u8, x as u8, 0, 255]
        });
        frames.push(
            json!({"file_path": name, "transform_matrix": pose(i as f32, [i as f32, 0.0, 0.0])}),
        );
    }
    let v = json!({
        "fl_x": 5.0, "fl_y": 5.5, "cx": 3.1, "cy": 1.9, "w": 6, "h": 4,
        "k1": 0.01, "k2": -0.02, "p1": 0.001, "p2": -0.002,
        "aabb_scale": 4, "scale": 0.5, "offset": [0.5, 0.4, 0.3],
        "frames": frames,
    });
    write_json(&dir.join("transforms.json"), &v);
    v
}

fn ngp_err(edit: impl FnOnce(&mut serde_json::Value)) -> DatasetError {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = ngp_fixture(tmp.path());
    edit(&mut v);
    let file = tmp.path().join("transforms.json");
    write_json(&file, &v);
    load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap_err()
}

#[test]
fn ngp_round_trip_and_splits() {
    let tmp = tempfile::tempdir().unwrap();
    ngp_fixture(tmp.path());
    let file = tmp.path().join("transforms.json");
    let o = LoadOptions::default();
    let all = load_ngp(&file, Split::Train, NgpSplit::All, o).unwrap();
    assert_eq!((all.width, all.height, all.images.len()), (6, 4, 4));
    let c = all.cameras[2];
    assert_eq!((c.fx, c.fy, c.cx, c.cy), (5.0, 5.5, 3.1, 1.9));
    assert_eq!(
        c.distortion,
        Distortion::RadialTangential { k1: 0.01, k2: -0.02, p1: 0.001, p2: -0.002 }
    );
    assert_eq!(c.c2w[0][3], 2.0);
    assert_eq!(
        (all.aabb_scale, all.scale, all.offset),
        (4.0, 0.5, [0.5, 0.4, 0.3])
    );
    assert!((all.images[2].rgba(0)[0] - 100.0 / 255.0).abs() < 1e-6);

    let train = load_ngp(&file, Split::Train, NgpSplit::EveryNth(2), o).unwrap();
    let test = load_ngp(&file, Split::Test, NgpSplit::EveryNth(2), o).unwrap();
    let xs = |d: &Dataset| d.cameras.iter().map(|c| c.c2w[0][3]).collect::<Vec<_>>();
    assert_eq!((xs(&train), xs(&test)), (vec![0.0, 2.0], vec![1.0, 3.0]));
    let test = load_ngp(&file, Split::Val, NgpSplit::HeldOutFraction(0.25), o).unwrap();
    assert_eq!(xs(&test), vec![3.0]);

    let half = load_ngp(
        &file,
        Split::Train,
        NgpSplit::All,
        LoadOptions { downscale: 2, ..LoadOptions::default() },
    )
    .unwrap();
    assert_eq!((half.width, half.height), (3, 2));
    assert_eq!((half.cameras[0].fx, half.cameras[0].cx), (2.5, 1.55));
}

#[test]
fn ngp_defaults_from_camera_angle() {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = ngp_fixture(tmp.path());
    let o = v.as_object_mut().unwrap();
    for k in [
        "fl_x",
        "fl_y",
        "cx",
        "cy",
        "w",
        "h",
        "k1",
        "k2",
        "p1",
        "p2",
        "aabb_scale",
        "scale",
        "offset",
    ] {
        o.remove(k);
    }
    o.insert("camera_angle_x".into(), json!(1.0));
    // The default box is [-1.515, 1.515]^3: cameras that look at it (every
    // camera must see the scene box).
    for (i, f) in v["frames"].as_array_mut().unwrap().iter_mut().enumerate() {
        f["transform_matrix"] = pose(0.0, [i as f32 * 0.2, 0.0, 4.0]);
    }
    let file = tmp.path().join("transforms.json");
    write_json(&file, &v);
    let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    let c = d.cameras[0];
    let f = 3.0 / 0.5f32.tan();
    assert!((c.fx - f).abs() < 1e-5 && c.fy == c.fx);
    assert_eq!(
        (c.cx, c.cy, d.aabb_scale, d.scale, d.offset),
        (3.0, 2.0, 1.0, 0.33, [0.5; 3])
    );
}

// ---- malformed inputs: one line, names the file and the field -------------

#[test]
fn err_missing_file() {
    let tmp = tempfile::tempdir().unwrap();
    let e = load_blender(tmp.path(), Split::Val, LoadOptions::default()).unwrap_err();
    assert_err(e, "transforms_val.json", "cannot read file");
}

#[test]
fn err_bad_json() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("transforms_train.json"),
        "{\"frames\": [,]}",
    )
    .unwrap();
    let e = load_blender(tmp.path(), Split::Train, LoadOptions::default()).unwrap_err();
    assert_err(e, "transforms_train.json", "bad JSON");
}

#[test]
fn err_missing_field() {
    let e = blender_err(|_, v| {
        v.as_object_mut().unwrap().remove("camera_angle_x");
    });
    assert_err(e, "transforms_train.json", "`camera_angle_x`: missing");
    let e = blender_err(|_, v| {
        v["frames"][1]
            .as_object_mut()
            .unwrap()
            .remove("transform_matrix");
    });
    assert_err(
        e,
        "transforms_train.json",
        "`frames[1].transform_matrix`: missing",
    );
    let e = blender_err(|_, v| {
        v["frames"][0].as_object_mut().unwrap().remove("file_path");
    });
    assert_err(e, "transforms_train.json", "`frames[0].file_path`: missing");
    let e = ngp_err(|v| {
        v.as_object_mut().unwrap().remove("fl_x");
    });
    assert_err(e, "transforms.json", "`fl_x`: missing");
}

#[test]
fn err_non_finite() {
    let e = blender_err(|_, v| v["camera_angle_x"] = json!(1e300));
    assert_err(e, "transforms_train.json", "`camera_angle_x`: not finite");
    let e = blender_err(|_, v| v["frames"][0]["transform_matrix"][1][3] = json!(-1e300));
    assert_err(
        e,
        "transforms_train.json",
        "`frames[0].transform_matrix[1][3]`: not finite",
    );
    let e = ngp_err(|v| v["k1"] = json!(1e39));
    assert_err(e, "transforms.json", "`k1`: not finite");
    let e = ngp_err(|v| v["fl_y"] = json!("five"));
    assert_err(e, "transforms.json", "`fl_y`: not a number");
}

#[test]
fn err_matrix_not_4x4() {
    let e = blender_err(|_, v| {
        v["frames"][1]["transform_matrix"]
            .as_array_mut()
            .unwrap()
            .pop();
    });
    assert_err(
        e,
        "transforms_train.json",
        "`frames[1].transform_matrix`: not a 4x4 matrix",
    );
    let e = blender_err(|_, v| {
        v["frames"][0]["transform_matrix"][2]
            .as_array_mut()
            .unwrap()
            .pop();
    });
    assert_err(
        e,
        "transforms_train.json",
        "`frames[0].transform_matrix`: not a 4x4 matrix",
    );
}

#[test]
fn err_last_row() {
    let e = blender_err(|_, v| v["frames"][1]["transform_matrix"][3] = json!([0, 0, 0.1, 1]));
    assert_err(
        e,
        "transforms_train.json",
        "`frames[1].transform_matrix`: last row",
    );
}

#[test]
fn err_not_orthonormal() {
    let e = blender_err(|_, v| v["frames"][0]["transform_matrix"][0][0] = json!(2.0));
    assert_err(
        e,
        "transforms_train.json",
        "`frames[0].transform_matrix`: rotation not orthonormal",
    );
    let e = ngp_err(|v| v["frames"][3]["transform_matrix"][1][0] = json!(0.1));
    assert_err(
        e,
        "transforms.json",
        "`frames[3].transform_matrix`: rotation not orthonormal",
    );
}

#[test]
fn err_not_invertible() {
    let e = blender_err(|_, v| {
        v["frames"][1]["transform_matrix"] =
            json!([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    });
    assert_err(
        e,
        "transforms_train.json",
        "`frames[1].transform_matrix`: not invertible",
    );
}

#[test]
fn err_image_size_mismatch() {
    let e = blender_err(|dir, _| write_rgba8(&dir.join("train/r_1.png"), 3, 2, |_, _| [0; 4]));
    assert_err(e, "transforms_train.json", "`frames[1].file_path`: image");
    let msg = blender_err(|dir, _| write_rgba8(&dir.join("train/r_1.png"), 3, 2, |_, _| [0; 4]))
        .to_string();
    assert!(
        msg.contains("r_1.png") && msg.contains("3x2 differs from 4x2"),
        "{msg}"
    );
    let e = ngp_err(|v| v["w"] = json!(7));
    assert_err(e, "transforms.json", "`w`: 7 does not match image size 6x4");
}

#[test]
fn err_zero_frames() {
    let e = blender_err(|_, v| v["frames"] = json!([]));
    assert_err(e, "transforms_train.json", "`frames`: zero frames");
    let e = ngp_err(|v| v["frames"] = json!([]));
    assert_err(e, "transforms.json", "`frames`: zero frames");
}

#[test]
fn err_unreadable_image() {
    let e = blender_err(|dir, _| std::fs::remove_file(dir.join("train/r_0.png")).unwrap());
    assert_err(e, "transforms_train.json", "`frames[0].file_path`: image");
    let msg =
        blender_err(|dir, _| std::fs::remove_file(dir.join("train/r_0.png")).unwrap()).to_string();
    assert!(
        msg.contains("r_0.png") && msg.contains("cannot read"),
        "{msg}"
    );
    let e = blender_err(|dir, _| std::fs::write(dir.join("train/r_1.png"), b"not a png").unwrap());
    assert_err(e, "transforms_train.json", "`frames[1].file_path`: image");
    let e = ngp_err(|v| v["frames"][2]["file_path"] = json!("images/missing.png"));
    assert_err(e, "transforms.json", "`frames[2].file_path`: image");
}

#[test]
fn nerfstudio_per_frame_intrinsics_override_the_files() {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = ngp_fixture(tmp.path());
    v["frames"][1]["fl_x"] = json!(7.5);
    v["frames"][1]["k1"] = json!(0.03);
    v["camera_model"] = json!("OPENCV");
    v["applied_transform"] = json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]);
    let file = tmp.path().join("transforms.json");
    write_json(&file, &v);
    let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    assert_eq!((d.cameras[1].fx, d.cameras[1].distortion.coefficients()[0]), (7.5, 0.03));
    assert_eq!((d.cameras[0].fx, d.cameras[0].distortion.coefficients()[0]), (5.0, 0.01));
    // PINHOLE ignores the distortion fields.
    v["camera_model"] = json!("PINHOLE");
    write_json(&file, &v);
    let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    assert_eq!(d.cameras[1].distortion, Distortion::default());
}

#[test]
fn fisheye_frames_read_k1_to_k4_from_camera_model_or_is_fisheye() {
    let tmp = tempfile::tempdir().unwrap();
    ngp_fixture(tmp.path());
    let file = tmp.path().join("transforms.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let fisheye = Distortion::Fisheye { k1: 0.01, k2: -0.02, k3: 0.003, k4: -0.0004 };
    // nerfstudio's OPENCV_FISHEYE (p1 p2 absent) and instant-ngp's
    // colmap2nerf `is_fisheye` (p1 p2 written as zeros).
    for (model, is_fisheye, p) in [(Some("OPENCV_FISHEYE"), None, None), (None, Some(true), Some(0.0))] {
        let o = v.as_object_mut().unwrap();
        o.remove("camera_model");
        o.remove("is_fisheye");
        if let Some(m) = model {
            v["camera_model"] = json!(m);
        }
        if let Some(f) = is_fisheye {
            v["is_fisheye"] = json!(f);
        }
        (v["k3"], v["k4"], v["p1"], v["p2"]) = (json!(0.003), json!(-0.0004), json!(p), json!(p));
        write_json(&file, &v);
        let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
        assert_eq!(d.cameras[2].distortion, fisheye, "{model:?} {is_fisheye:?}");
    }
    // A fisheye and a radial-tangential lens with the same numbers are not the same data.
    let seen_as_fisheye = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    v["is_fisheye"] = json!(false);
    v["p1"] = json!(0.003);
    v["p2"] = json!(-0.0004);
    v["k3"] = json!(0.0);
    v["k4"] = json!(0.0);
    write_json(&file, &v);
    let opencv = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    assert_eq!(opencv.cameras[2].distortion.coefficients(), fisheye.coefficients());
    assert_ne!(opencv.fingerprint(), seen_as_fisheye.fingerprint());
}

#[test]
fn camera_models_the_kernel_cannot_undistort_name_their_field() {
    assert_err(ngp_err(|v| v["camera_model"] = json!("FOV")), "transforms.json", "camera_model");
    assert_err(ngp_err(|v| v["frames"][2]["camera_model"] = json!("EQUIRECTANGULAR")), "transforms.json", "frames[2].camera_model");
    assert_err(ngp_err(|v| {
        v["camera_model"] = json!("OPENCV_FISHEYE");
        v["p1"] = json!(0.01);
    }), "transforms.json", "p1");
    assert_err(ngp_err(|v| {
        v["camera_model"] = json!("PINHOLE");
        v["frames"][1]["is_fisheye"] = json!(true);
    }), "transforms.json", "frames[1].is_fisheye");
    assert_err(ngp_err(|v| v["k3"] = json!(0.1)), "transforms.json", "k3");
    assert_err(ngp_err(|v| v["frames"][0]["k4"] = json!(-0.1)), "transforms.json", "frames[0].k4");
    assert_err(ngp_err(|v| v["frames"][3]["w"] = json!(7)), "transforms.json", "frames[3].w");
}

#[test]
fn datasets_outside_physical_ranges_name_their_field() {
    assert_err(ngp_err(|v| v["fl_x"] = json!(1e9)), "transforms.json", "fl_x");
    assert_err(ngp_err(|v| v["cx"] = json!(60.0)), "transforms.json", "cx");
    assert_err(ngp_err(|v| v["k1"] = json!(-9.0)), "transforms.json", "k1");
    assert_err(ngp_err(|v| v["scale"] = json!(0.0)), "transforms.json", "scale");
    assert_err(ngp_err(|v| v["scale"] = json!(1e-7)), "transforms.json", "scale");
    assert_err(ngp_err(|v| v["aabb_scale"] = json!(1000)), "transforms.json", "aabb_scale");
    // The camera far from the box, and a camera looking away from it.
    assert_err(ngp_err(|v| v["frames"][1]["transform_matrix"] = pose(0.0, [1e6, 0.0, 0.0])), "transforms.json", "frames[1].transform_matrix");
    assert_err(
        ngp_err(|v| {
            v["aabb_scale"] = json!(1);
            v["frames"][2]["transform_matrix"] = pose(0.0, [0.0, 0.0, -6.0]);
        }),
        "transforms.json",
        "frames[2].transform_matrix",
    );
    assert_err(ngp_err(|v| v["frames"][0]["file_path"] = json!("../images/000.png")), "transforms.json", "frames[0].file_path");
}

#[test]
fn the_fingerprint_changes_with_any_pixel_or_camera() {
    let tmp = tempfile::tempdir().unwrap();
    ngp_fixture(tmp.path());
    let file = tmp.path().join("transforms.json");
    let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    let mut moved = d.clone();
    moved.cameras[3].c2w[1][3] += 1e-3;
    let mut repainted = d.clone();
    if let Pixels::Rgba8(p) = &mut repainted.images[0].pixels {
        p[5] ^= 1;
    }
    assert_eq!(d.fingerprint(), d.clone().fingerprint());
    assert_ne!(d.fingerprint(), moved.fingerprint());
    assert_ne!(d.fingerprint(), repainted.fingerprint());
}

#[test]
fn opaque_images_train_on_their_backdrop_and_transparent_ones_on_random() {
    let tmp = tempfile::tempdir().unwrap();
    ngp_fixture(tmp.path());
    let file = tmp.path().join("transforms.json");
    let d = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    // The fixture's images are opaque: red i*50, green x, blue 0 (x < 6).
    match Background::default_for(&d) {
        Background::Color([r, g, b]) => assert!(r <= 150 && g < 6 && b == 0, "{r} {g} {b}"),
        other => panic!("{other:?}"),
    }
    let blender = tempfile::tempdir().unwrap();
    blender_fixture(blender.path());
    let b = load_blender(blender.path(), Split::Train, LoadOptions::default()).unwrap();
    assert_eq!(Background::default_for(&b), Background::Random);
    assert_eq!("#0a141e".parse::<Background>(), Ok(Background::Color([10, 20, 30])));
    assert_eq!(Background::Color([10, 20, 30]).name(), "#0a141e");
}
