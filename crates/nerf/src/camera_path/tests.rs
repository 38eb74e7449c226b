//! Camera path files: the two formats read from hand-written fixtures in
//! the tools' layouts (`fixtures/`, made by a script independent of this
//! code: look-at cameras, converted to instant-ngp's space with its
//! formulas), the conventions converted and back, instant-ngp's
//! interpolation, and one-line errors naming the file and the field.

use std::path::{Path, PathBuf};

use glam::{Mat3, Quat, Vec3, Vec4};

use super::nerfstudio::{self, DataparserTransform};
use super::ngp::{self, keyframe_matrix, nerf_to_ngp, ngp_to_nerf};
use super::spline::{Keyframe, Path as Spline};
use super::*;

const NS_FIXTURE: &str = include_str!("fixtures/camera_path.json");
const NGP_FIXTURE: &str = include_str!("fixtures/base_cam.json");

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn position(c2w: &[[f32; 4]; 3]) -> Vec3 {
    Vec3::new(c2w[0][3], c2w[1][3], c2w[2][3])
}

fn forward(c2w: &[[f32; 4]; 3]) -> Vec3 {
    -Vec3::new(c2w[0][2], c2w[1][2], c2w[2][2])
}

/// An OpenGL camera at `eye` looking at the origin, +z up.
fn look_at(eye: Vec3) -> [[f32; 4]; 3] {
    let z = eye.normalize();
    let x = Vec3::Z.cross(z).normalize();
    let y = z.cross(x);
    [[x.x, y.x, z.x, eye.x], [x.y, y.y, z.y, eye.y], [x.z, y.z, z.z, eye.z]]
}

fn close(a: &[[f32; 4]; 3], b: &[[f32; 4]; 3], tol: f32) -> bool {
    a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| (x - y).abs() <= tol)
}

/// The error of `f` on a file holding `text`, checked to be one line that
/// names the file and every one of `needles`.
fn error_names<T: std::fmt::Debug>(text: &str, f: fn(&Path) -> Result<T>, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "path.json", text);
    let e = f(&file).unwrap_err().to_string();
    assert!(!e.contains('\n') && e.contains(&file.display().to_string()), "{e}");
    for n in needles {
        assert!(e.contains(n), "`{n}` not in: {e}");
    }
}

// ---- nerfstudio ------------------------------------------------------------

#[test]
fn a_nerfstudio_camera_path_reads_as_row_major_opengl_poses_with_a_vertical_fov() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "camera_path.json", NS_FIXTURE);
    assert_eq!(detect(&file).unwrap(), PathKind::Nerfstudio);
    let p = nerfstudio::read(&file).unwrap();
    assert_eq!((p.width, p.height, p.fps, p.seconds, p.frames.len()), (32, 24, 3.0, 1.0, 3));
    let raw: serde_json::Value = serde_json::from_str(NS_FIXTURE).unwrap();
    for (i, f) in p.frames.iter().enumerate() {
        let m = raw["camera_path"][i]["camera_to_world"].as_array().unwrap();
        // Row-major: the translation is elements 3, 7 and 11.
        let t = Vec3::new(m[3].as_f64().unwrap() as f32, m[7].as_f64().unwrap() as f32, m[11].as_f64().unwrap() as f32);
        assert!((position(&f.c2w) - t).length() < 1e-6);
        // The fixture's cameras sit on a circle of radius 3 and look at the origin.
        assert!((position(&f.c2w).truncate().length() - 3.0).abs() < 1e-4);
        assert!(forward(&f.c2w).dot(-position(&f.c2w).normalize()) > 0.9999, "frame {i} looks at the origin");
        assert_eq!(f.fov, 50.0 + 5.0 * i as f32);
    }
    let cams = p.cameras(32, 24, None);
    // fy = 0.5 h / tan(fov / 2): 24 px over 50 degrees.
    let f = 12.0 / (25f32.to_radians()).tan();
    assert!((cams[0].fy - f).abs() < 1e-4 && cams[0].fx == cams[0].fy, "{:?}", cams[0]);
    assert_eq!((cams[0].cx, cams[0].cy), (16.0, 12.0));
    assert_eq!(cams[2].c2w, p.frames[2].c2w);
    // Another size keeps the vertical field of view.
    let big = p.cameras(64, 48, None);
    assert!((big[1].fy - 2.0 * cams[1].fy).abs() < 1e-3 && big[1].cx == 32.0);
}

#[test]
fn nerfstudio_paths_that_cannot_be_rendered_are_one_line_errors_naming_the_field() {
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(NS_FIXTURE).unwrap();
        edit(&mut v);
        v.to_string()
    };
    let read = nerfstudio::read;
    error_names(&with(&|v| v["camera_type"] = "fisheye".into()), read, &["camera_type", "fisheye", "perspective"]);
    error_names(&with(&|v| v["camera_type"] = "equirectangular".into()), read, &["camera_type"]);
    error_names(&with(&|v| drop(v.as_object_mut().unwrap().remove("render_width"))), read, &["render_width", "missing"]);
    error_names(&with(&|v| v["render_height"] = 0.into()), read, &["render_height"]);
    error_names(&with(&|v| v["render_height"] = 2.5.into()), read, &["render_height"]);
    error_names(&with(&|v| v["fps"] = (-1).into()), read, &["`fps`"]);
    error_names(&with(&|v| v["camera_path"] = serde_json::json!([])), read, &["camera_path", "zero frames"]);
    error_names(&with(&|v| drop(v["camera_path"][1]["camera_to_world"].as_array_mut().unwrap().pop())), read, &["camera_path[1].camera_to_world", "15 numbers"]);
    error_names(&with(&|v| v["camera_path"][2]["camera_to_world"][12] = 1.0.into()), read, &["camera_path[2].camera_to_world", "last row"]);
    error_names(&with(&|v| v["camera_path"][0]["camera_to_world"][0] = 2.0.into()), read, &["camera_path[0].camera_to_world", "orthonormal"]);
    error_names(&with(&|v| v["camera_path"][0]["camera_to_world"][5] = "x".into()), read, &["camera_path[0].camera_to_world[5]"]);
    error_names(&with(&|v| v["camera_path"][1]["fov"] = 180.into()), read, &["camera_path[1].fov", "(0, 180)"]);
    error_names(&with(&|v| drop(v["camera_path"][1].as_object_mut().unwrap().remove("fov"))), read, &["camera_path[1].fov", "missing"]);
    error_names(&with(&|v| v["camera_path"][0]["aspect"] = 0.into()), read, &["camera_path[0].aspect"]);
    // A frame's keys are fixed: a stray one is named.
    error_names(&with(&|v| v["camera_path"][0]["matrix"] = 1.into()), read, &["camera_path[0]", "matrix"]);
    error_names("{ not json", read, &["bad JSON"]);
    error_names(&with(&|v| v["camera_path"] = 3.into()), read, &["camera_path"]);
    // Extra top-level keys (a newer viewer's) are accepted.
    let extra = with(&|v| v["some_new_setting"] = true.into());
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(nerfstudio::read(&write(dir.path(), "p.json", &extra)).unwrap().frames.len(), 3);
    // nerfstudio reads a path without camera_type as perspective.
    let untyped = with(&|v| drop(v.as_object_mut().unwrap().remove("camera_type")));
    assert!(nerfstudio::read(&write(dir.path(), "q.json", &untyped)).is_ok());
}

#[test]
fn the_dataparser_transform_maps_nerfstudio_poses_back_to_the_dataset_world() {
    // 90 degrees about z, a shift, and nerfstudio's scale 0.25.
    let t = DataparserTransform { transform: [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, -3.0]], scale: 0.25 };
    let data = look_at(Vec3::new(3.0, 1.0, 2.0));
    let ns = t.to_nerfstudio(data);
    // By hand: R (3, 1, 2) + (1, 2, -3) = (0, 5, -1), times 0.25.
    assert!((position(&ns) - Vec3::new(0.0, 1.25, -0.25)).length() < 1e-5, "{:?}", position(&ns));
    assert!((forward(&ns) - Vec3::new(-forward(&data).y, forward(&data).x, forward(&data).z)).length() < 1e-5);
    assert!(close(&t.to_data(ns), &data, 1e-5));

    let dir = tempfile::tempdir().unwrap();
    let text = r#"{ "transform": [[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, -3.0]], "scale": 0.25 }"#;
    assert_eq!(DataparserTransform::read(&write(dir.path(), "dataparser_transforms.json", text)).unwrap(), t);
    error_names(r#"{ "transform": [[1, 0, 0, 0], [0, 1, 0, 0]], "scale": 1 }"#, DataparserTransform::read, &["transform"]);
    error_names(r#"{ "transform": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], "scale": 1 }"#, DataparserTransform::read, &["transform", "orthonormal"]);
    error_names(r#"{ "transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], "scale": 0 }"#, DataparserTransform::read, &["scale"]);
}

// ---- instant-ngp -------------------------------------------------------------

#[test]
fn instant_ngp_camera_matrices_convert_to_the_dataset_world_and_back() {
    let (scale, offset) = (0.4, [0.5, 0.2, 0.7]);
    let c2w = look_at(Vec3::new(1.5, -2.0, 0.7));
    let m = nerf_to_ngp(c2w, scale, offset);
    // instant-ngp's `nerf_position_to_ngp`: p * scale + offset, then
    // (x, y, z) -> (y, z, x).
    let p = position(&c2w) * scale + Vec3::from(offset);
    assert!((m[3] - Vec3::new(p.y, p.z, p.x)).length() < 1e-6);
    // Its camera looks down +z (column 2): the same direction in the world.
    let f = forward(&c2w);
    assert!((m[2] - Vec3::new(f.y, f.z, f.x)).length() < 1e-6);
    assert!(close(&ngp_to_nerf(m, scale, offset), &c2w, 1e-6));
    // And the other way round, from an arbitrary instant-ngp camera.
    let r = Mat3::from_quat(Quat::from_xyzw(0.3, -0.5, 0.2, 0.8).normalize());
    let ngp_cam = [r.x_axis, r.y_axis, r.z_axis, Vec3::new(0.1, 0.9, 0.4)];
    let back = nerf_to_ngp(ngp_to_nerf(ngp_cam, scale, offset), scale, offset);
    for (a, b) in back.iter().zip(&ngp_cam) {
        assert!((*a - *b).length() < 1e-6, "{a} {b}");
    }
}

#[test]
fn an_instant_ngp_base_cam_reads_quaternions_as_xyzw_in_its_camera_space() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "base_cam.json", NGP_FIXTURE);
    assert_eq!(detect(&file).unwrap(), PathKind::Ngp);
    let p = ngp::read(&file).unwrap();
    assert_eq!(p.duration_seconds, 2.0);
    let k = p.path.keyframes();
    assert_eq!(k.len(), 4);
    let raw: serde_json::Value = serde_json::from_str(NGP_FIXTURE).unwrap();
    let r0: Vec<f32> = raw["path"][0]["R"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
    assert_eq!(k[0].r, Vec4::new(r0[0], r0[1], r0[2], r0[3]));
    assert_eq!((k[0].fov, k[0].timestamp, k[3].timestamp), (45.0, 0.25, 1.0));
    // The fixture's keyframes were made from cameras 4 units from the
    // origin at height 1, looking at it (instant-ngp's default scale and
    // offset): back in the world, that is where each keyframe is.
    for kf in k {
        let c2w = ngp_to_nerf(keyframe_matrix(kf), 0.33, [0.5; 3]);
        let eye = position(&c2w);
        assert!((eye.truncate().length() - 4.0).abs() < 1e-4 && (eye.z - 1.0).abs() < 1e-4, "{eye}");
        assert!(forward(&c2w).dot(-eye.normalize()) > 0.9999, "{eye} looks at the origin");
        // Up (+y of an OpenGL camera) has a positive world z: not upside down.
        assert!(c2w[2][1] > 0.9);
    }
    // Sampled along the loop, the cameras stay near the circle and keep
    // looking near the origin (a B-spline of look-at cameras).
    let cams = p.cameras(8, 16, 12, 0.33, [0.5; 3]);
    assert_eq!(cams.len(), 8);
    for c in &cams {
        let eye = position(&c.c2w);
        assert!(eye.truncate().length() > 2.5 && eye.truncate().length() < 4.01 && (eye.z - 1.0).abs() < 1e-3, "{eye}");
        assert!(forward(&c.c2w).dot(-eye.normalize()) > 0.95);
        assert!((c.fy - focal_from_fov(45.0, 12)).abs() < 1e-4 && c.cx == 8.0 && c.cy == 6.0);
    }
}

#[test]
fn a_base_cam_written_from_dataset_poses_plays_back_through_them_linearly() {
    // Poses in the world -> instant-ngp keyframes (as its GUI would save
    // them) -> read -> sampled at the keyframes with linear splines: the poses.
    let (scale, offset) = (0.25, [0.5, 0.4, 0.6]);
    let poses: Vec<_> = [Vec3::new(3.0, 0.0, 1.0), Vec3::new(0.0, 3.0, 1.5), Vec3::new(-3.0, 0.5, 1.0)].map(look_at).into();
    let keys: Vec<serde_json::Value> = poses
        .iter()
        .map(|c2w| {
            let m = nerf_to_ngp(*c2w, scale, offset);
            let q = Quat::from_mat3(&Mat3::from_cols(m[0], m[1], m[2]));
            // Legacy fields of the 2022 builds ride along.
            serde_json::json!({ "R": [q.x, q.y, q.z, q.w], "T": m[3].to_array(), "fov": 40.0, "slice": 0.0, "scale": 1.0, "dof": 0.0, "glow_mode": 0, "glow_y_cutoff": 0.0 })
        })
        .collect();
    let text = serde_json::json!({ "time": 0.0, "path": keys, "spline_order": 1 }).to_string();
    let dir = tempfile::tempdir().unwrap();
    let p = ngp::read(&write(dir.path(), "base_cam.json", &text)).unwrap();
    let cams = p.cameras(3, 8, 8, scale, offset);
    for (c, pose) in cams.iter().zip(&poses) {
        assert!(close(&c.c2w, pose, 1e-5), "{:?} vs {pose:?}", c.c2w);
    }
}

#[test]
fn a_transforms_json_is_told_apart_from_camera_paths() {
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "transforms.json", r#"{"camera_angle_x": 0.7, "frames": []}"#);
    assert_eq!(detect(&file).unwrap(), PathKind::Transforms);
}

#[test]
fn instant_ngp_paths_that_cannot_be_played_are_one_line_errors_naming_the_field() {
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(NGP_FIXTURE).unwrap();
        edit(&mut v);
        v.to_string()
    };
    let read = ngp::read;
    error_names(&with(&|v| drop(v["path"][1]["R"].as_array_mut().unwrap().pop())), read, &["path[1].R"]);
    error_names(&with(&|v| v["path"][2]["R"] = serde_json::json!([0, 0, 0, 0])), read, &["path[2].R", "zero quaternion"]);
    error_names(&with(&|v| v["path"][0]["T"][1] = "up".into()), read, &["path[0].T"]);
    error_names(&with(&|v| v["path"][3]["fov"] = 200.into()), read, &["path[3].fov"]);
    error_names(&with(&|v| drop(v["path"][0].as_object_mut().unwrap().remove("fov"))), read, &["path[0].fov", "missing"]);
    error_names(&with(&|v| v["path"][1] = 5.into()), read, &["path[1]"]);
    error_names(&with(&|v| v["spline_order"] = 4.into()), read, &["spline_order"]);
    error_names(&with(&|v| v["loop"] = "yes".into()), read, &["loop"]);
    error_names(&with(&|v| v["duration_seconds"] = (-2).into()), read, &["duration_seconds"]);
    error_names(&with(&|v| v["path"] = serde_json::json!([])), read, &["path", "zero keyframes"]);
    error_names(r#"{"neither": 1}"#, detect, &["camera_path", "path", "frames"]);
    error_names("[1, 2]", detect, &["not a JSON object"]);
}

// ---- interpolation -------------------------------------------------------------

fn key(t: Vec3, q: Quat, fov: f32, timestamp: f32) -> Keyframe {
    Keyframe { r: Vec4::new(q.x, q.y, q.z, q.w), t, fov, slice: 0.0, scale: 1.0, aperture_size: 0.0, timestamp }
}

/// Four keyframes with timestamps that instant-ngp replaces (all 0), and
/// rotations whose quaternions sit on opposite hemispheres.
fn keys() -> Vec<Keyframe> {
    let q = |deg: f32| Quat::from_axis_angle(Vec3::new(0.3, 1.0, 0.2).normalize(), deg.to_radians());
    vec![
        key(Vec3::new(0.0, 0.0, 0.0), q(0.0), 40.0, 0.0),
        key(Vec3::new(1.0, 2.0, 0.0), -q(60.0), 50.0, 0.0),
        key(Vec3::new(3.0, 2.0, 1.0), q(150.0), 60.0, 0.0),
        key(Vec3::new(4.0, 0.0, 1.0), -q(200.0), 45.0, 0.0),
    ]
}

fn same_rotation(a: Quat, b: Quat) -> bool {
    a.dot(b).abs() > 1.0 - 1e-5
}

#[test]
fn linear_paths_pass_through_every_keyframe_and_end_at_the_last() {
    let k = keys();
    let path = Spline::new(k.clone(), false, 1).unwrap();
    // Invalid timestamps become (i + 1) / n, as instant-ngp's sanitize.
    let stamps: Vec<f32> = path.keyframes().iter().map(|k| k.timestamp).collect();
    assert_eq!(stamps, vec![0.25, 0.5, 0.75, 1.0]);
    let frames = path.sample(4);
    for (f, k) in frames.iter().zip(&k) {
        assert!((f.t - k.t).length() < 1e-5 && (f.fov - k.fov).abs() < 1e-4, "{f:?} vs {k:?}");
        assert!(same_rotation(f.rotation(), k.rotation()));
    }
    // Halfway between two keyframes: the midpoint, and the shorter slerp-like blend.
    let mid = path.eval(0.5);
    assert!((mid.t - (k[1].t + k[2].t) / 2.0).length() < 1e-5);
    let expect = k[1].rotation().slerp(k[2].rotation(), 0.5);
    assert!(same_rotation(mid.rotation(), expect), "{:?} vs {expect:?}", mid.rotation());
}

#[test]
fn timestamps_place_the_keyframes_in_time() {
    let mut k = keys();
    for (kf, t) in k.iter_mut().zip([0.1, 0.2, 0.9, 1.0]) {
        kf.timestamp = t;
    }
    let path = Spline::new(k.clone(), false, 1).unwrap();
    // Open path: the duration is the second-to-last stamp (0.9); keyframe
    // j is reached at the stamp before it.
    assert!((path.eval(0.0).t - k[0].t).length() < 1e-5);
    assert!((path.eval(0.1 / 0.9).t - k[1].t).length() < 1e-5);
    assert!((path.eval(0.2 / 0.9).t - k[2].t).length() < 1e-5);
    assert!((path.eval(1.0).t - k[3].t).length() < 1e-5);
    // Half way through the long segment from keyframe 2 to 3 in time.
    assert!((path.eval(0.55 / 0.9).t - (k[2].t + k[3].t) / 2.0).length() < 1e-5);
}

#[test]
fn cubic_b_splines_blend_neighbouring_keyframes_and_clamp_the_ends() {
    let k = keys();
    let path = Spline::new(k.clone(), false, 3).unwrap();
    let f = path.sample(4);
    // At a segment end the uniform cubic B-spline is (k[j-1] + 4 k[j] + k[j+1]) / 6,
    // with the keyframes past the ends clamped to the end ones.
    let at = |a: usize, b: usize, c: usize| (k[a].t + 4.0 * k[b].t + k[c].t) / 6.0;
    assert!((f[0].t - at(0, 0, 1)).length() < 1e-5, "{}", f[0].t);
    assert!((f[1].t - at(0, 1, 2)).length() < 1e-5);
    assert!((f[2].t - at(1, 2, 3)).length() < 1e-5);
    assert!((f[3].t - at(2, 3, 3)).length() < 1e-5, "the end: {}", f[3].t);
    assert!((f[1].fov - (k[0].fov + 4.0 * k[1].fov + k[2].fov) / 6.0).abs() < 1e-4);
    // Continuous across a segment boundary.
    let (a, b) = (path.eval(1.0 / 3.0 - 1e-4), path.eval(1.0 / 3.0 + 1e-4));
    assert!((a.t - b.t).length() < 1e-2 && a.rotation().dot(b.rotation()).abs() > 0.999);
    // Quadratic: (k[j-1] + k[j]) / 2 at a segment start.
    let quad = Spline::new(k.clone(), false, 2).unwrap();
    assert!((quad.eval(1.0 / 3.0).t - (k[0].t + k[1].t) / 2.0).length() < 1e-5);
    // Order 0 holds the nearest keyframe.
    let step = Spline::new(k.clone(), false, 0).unwrap();
    assert_eq!(step.eval(0.2).t, k[1].t);
    assert_eq!(step.eval(0.1).t, k[0].t);
}

#[test]
fn quaternions_stay_unit_along_every_spline_order() {
    for looped in [false, true] {
        for order in 0..=3 {
            let path = Spline::new(keys(), looped, order).unwrap();
            for f in path.sample(37) {
                assert!((f.r.length() - 1.0).abs() < 1e-5, "order {order} loop {looped}: |q| = {}", f.r.length());
                assert!(f.t.is_finite() && f.fov.is_finite());
            }
        }
    }
}

#[test]
fn a_loop_closes_and_samples_no_frame_twice() {
    let k = keys();
    for order in 1..=3 {
        let path = Spline::new(k.clone(), true, order).unwrap();
        let (start, end) = (path.eval(0.0), path.eval(1.0));
        assert!((start.t - end.t).length() < 1e-5, "order {order}: {} vs {}", start.t, end.t);
        assert!(same_rotation(start.rotation(), end.rotation()));
        let f = path.sample(8);
        assert!((f[7].t - f[0].t).length() > 1e-3, "the last frame is not the first again");
        assert!((f[0].t - start.t).length() < 1e-6);
    }
    // Linear: a loop returns from the last keyframe to the first.
    let lin = Spline::new(k.clone(), true, 1).unwrap();
    assert!((lin.eval(0.875).t - (k[3].t + k[0].t) / 2.0).length() < 1e-5);
    // An open cubic path does not close.
    let open = Spline::new(k, false, 3).unwrap();
    assert!((open.eval(0.0).t - open.eval(1.0).t).length() > 1.0);
}

#[test]
fn one_keyframe_is_a_still_camera_and_no_keyframes_no_path() {
    let k = vec![keys()[1]];
    let path = Spline::new(k.clone(), false, 3).unwrap();
    for f in path.sample(3) {
        assert!((f.t - k[0].t).length() < 1e-6 && same_rotation(f.rotation(), k[0].rotation()));
    }
    assert!(Spline::new(Vec::new(), false, 3).is_none());
    assert!(Spline::new(keys(), false, 4).is_none());
}

#[test]
fn sizes_follow_the_override_and_keep_the_aspect_when_one_side_is_given() {
    assert_eq!(resolve_size((1920, 1080), None, None), (1920, 1080));
    assert_eq!(resolve_size((1920, 1080), Some(640), None), (640, 360));
    assert_eq!(resolve_size((1920, 1080), None, Some(540)), (960, 540));
    assert_eq!(resolve_size((1920, 1080), Some(10), Some(10)), (10, 10));
    assert_eq!(resolve_size((100, 1), Some(1), None), (1, 1));
    assert!((focal_from_fov(90.0, 100) - 50.0).abs() < 1e-4);
}
