use super::*;
use crate::dataset::colmap::{load_colmap, read_model};
use crate::dataset::{load_ngp, Dataset, LoadOptions, NgpSplit, Split};

fn tiny(lens: CaptureLens) -> CaptureOptions {
    CaptureOptions { width: 20, height: 15, n_views: 16, n_points: 300, seed: 3, lens }
}

const LENSES: [CaptureLens; 3] = [CaptureLens::Pinhole, CaptureLens::Distorted, CaptureLens::Fisheye];

#[test]
fn the_lens_inverts_its_distortion_and_projects_its_rays_back() {
    let lens = Lens::for_image(48, 36, CaptureLens::Distorted);
    for i in 0..=8 {
        for j in 0..=8 {
            let u = [-0.4 + 0.1 * f64::from(i), -0.3 + 0.075 * f64::from(j)];
            let back = lens.undistort(lens.distort(u)).unwrap();
            assert!((back[0] - u[0]).abs() < 1e-12 && (back[1] - u[1]).abs() < 1e-12, "{u:?} -> {back:?}");
        }
    }
    let c2w = capture_poses(8)[3];
    for (px, py) in [(0.0, 0.0), (48.0, 36.0), (10.3, 30.1), (24.4, 17.7)] {
        let ray = lens.ray(&c2w, px, py).unwrap();
        let xy = lens.project(&c2w, ray.at(2.5)).unwrap();
        assert!((xy[0] - px).abs() < 1e-9 && (xy[1] - py).abs() < 1e-9, "({px}, {py}) -> {xy:?}");
    }
    // The distortion is strong enough to matter: a corner moves by pixels.
    let d = lens.distort([(0.0 - lens.cx) / lens.fx, (0.0 - lens.cy) / lens.fy]);
    assert!(((d[0] * lens.fx + lens.cx).powi(2) + (d[1] * lens.fy + lens.cy).powi(2)).sqrt() > 1.5);
}

#[test]
fn the_fisheye_sees_120_degrees_and_projects_its_rays_back() {
    let lens = Lens::for_image(48, 36, CaptureLens::Fisheye);
    assert!(lens.fisheye && lens.distortion == FISHEYE_DISTORTION);
    // The image's right edge is 60 degrees off the axis (through the
    // principal point's row, 0.4 px right of the centre).
    let edge = lens.camera_direction(48.0 + 0.4, lens.cy).unwrap();
    let n = edge.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(((edge[0] / n).asin() - FISHEYE_HALF_FOV).abs() < 1e-12, "{edge:?}");
    let c2w = capture_poses(8)[5];
    for (px, py) in [(0.0, 0.0), (48.0, 36.0), (10.3, 30.1), (24.4, 17.7), (lens.cx, lens.cy)] {
        let ray = lens.ray(&c2w, px, py).unwrap();
        let xy = lens.project(&c2w, ray.at(2.5)).unwrap();
        assert!((xy[0] - px).abs() < 1e-9 && (xy[1] - py).abs() < 1e-9, "({px}, {py}) -> {xy:?}");
    }
    // The polynomial matters: the equidistant lens puts the corner pixels
    // elsewhere by more than a pixel.
    let plain = Lens { distortion: [0.0; 4], ..lens };
    let d = lens.camera_direction(0.0, 0.0).unwrap();
    let world = [0, 1, 2].map(|i| c2w[i][3] + (0..3).map(|j| c2w[i][j] * d[j]).sum::<f64>());
    let xy = plain.project(&c2w, world).unwrap();
    assert!(xy[0].hypot(xy[1]) > 1.0, "{xy:?}");
    // A fisheye sees past 90 degrees; only straight back is not imaged.
    let side = [0.0, 1.0, 0.05];
    assert!(lens.project(&[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]], side).is_some());
    assert!(lens.project(&[[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]], [0.0, 0.0, 1.0]).is_none());
}

#[test]
fn the_cameras_are_already_in_the_normalised_frame() {
    // colmap2nerf's normalisation of the exact poses is the identity, so
    // the COLMAP loader gives the exact poses back.
    let poses: Vec<[[f64; 4]; 3]> = capture_poses(24).iter().map(|m| [m[0], m[1], m[2]]).collect();
    let n = crate::dataset::colmap::Normalisation::of_poses(&poses);
    assert!((n.scale - 1.0).abs() < 1e-12, "{n:?}");
    assert!(n.centre.iter().all(|c| c.abs() < 1e-12), "{n:?}");
    for i in 0..3 {
        for j in 0..3 {
            assert!((n.rotation[i][j] - f64::from(u8::from(i == j))).abs() < 1e-12, "{n:?}");
        }
    }
}

#[test]
fn the_capture_is_opaque_deterministic_and_checked() {
    let a = render_capture(&tiny(CaptureLens::Pinhole)).unwrap();
    let b = render_capture(&tiny(CaptureLens::Pinhole)).unwrap();
    assert_eq!(a.images, b.images);
    assert_eq!(a.points, b.points);
    assert_eq!(a.names.len(), 16);
    assert_eq!(a.names[3], "view_003.png");
    // Sky, ground and objects: the views are not one colour.
    let first = a.images[0].get_pixel(0, 0);
    assert!(a.images[0].pixels().any(|p| p != first));
    // Points on the ground, the dome and the objects; each seen twice.
    assert!(a.points.len() > 100, "{}", a.points.len());
    assert!(a.points.iter().all(|p| p.track.len() >= 2));
    let scene = Scene::unbounded();
    assert!(a.points.iter().all(|p| scene.surface_distance(p.position) < 1e-9));
    assert!(a.points.iter().any(|p| p.position.iter().map(|v| v * v).sum::<f64>().sqrt() > 9.0), "points on the dome");
    assert!(a.points.iter().any(|p| (p.position[2] + 1.0).abs() < 1e-9), "points on the ground");
    assert_eq!(a.aabb_scale, 8.0, "the dome (radius 10) needs the 8x box (half side 12.1)");
    let e = render_capture(&CaptureOptions { n_views: 12, ..tiny(CaptureLens::Pinhole) }).unwrap_err().to_string();
    assert!(e.contains("12 views") && e.contains("multiple of 8"), "{e}");
}

#[test]
fn written_colmap_models_read_back_as_written() {
    for lens in LENSES {
        let c = render_capture(&tiny(lens)).unwrap();
        let want = colmap_model(&c, &colmap_world());
        let mut read = Vec::new();
        for format in [CaptureFormat::ColmapText, CaptureFormat::ColmapBinary] {
            let dir = tempfile::tempdir().unwrap();
            write_capture(dir.path(), &c, format).unwrap();
            let m = read_model(&dir.path().join("sparse/0")).unwrap();
            let cam = &m.cameras[&1];
            let model = match lens {
                CaptureLens::Pinhole => "PINHOLE",
                CaptureLens::Distorted => "OPENCV",
                CaptureLens::Fisheye => "OPENCV_FISHEYE",
            };
            assert_eq!((cam.model.as_str(), cam.width, cam.height), (model, 20, 15));
            assert_eq!(cam.params, want.params, "{format:?}");
            assert_eq!(m.images.len(), 16);
            for (im, w) in m.images.iter().zip(&want.images) {
                assert_eq!((im.id, im.camera_id, &im.name), (w.0, 1, &w.3));
                assert!((0..4).all(|i| (im.qvec[i] - w.1[i]).abs() < 1e-9), "{format:?} {}", im.name);
                assert!((0..3).all(|i| (im.tvec[i] - w.2[i]).abs() < 1e-9), "{format:?} {}", im.name);
                // The pose read back is the exact camera, moved into COLMAP's world.
                let k = c.names.iter().position(|n| *n == im.name).unwrap();
                let back = crate::dataset::colmap::camera_to_world(im.qvec, im.tvec);
                let sim = colmap_world();
                let centre = sim.point([c.poses[k][0][3], c.poses[k][1][3], c.poses[k][2][3]]);
                assert!((0..3).all(|i| (back[i][3] - centre[i]).abs() < 1e-9), "{}", im.name);
            }
            assert_eq!(m.points.len(), c.points.len());
            for (p, w) in m.points.iter().zip(&want.points) {
                assert!((0..3).all(|i| (p[i] - w.1[i]).abs() < 1e-9));
            }
            read.push((dir, m));
        }
        assert_eq!(read[0].1, read[1].1, "text and binary read the same");
        // ...and load to the same dataset (the image paths aside).
        for split in [Split::Train, Split::Test] {
            let [t, b] = [&read[0].0, &read[1].0].map(|d| load_colmap(d.path(), split, LoadOptions::default()).unwrap());
            assert_eq!(t.fingerprint(), b.fingerprint(), "{split:?}");
            assert_eq!(t.cameras, b.cameras);
        }
    }
}

/// The file names of a split, in its order.
fn names(ds: &Dataset) -> Vec<String> {
    ds.images.iter().map(|im| im.path.file_name().unwrap().to_string_lossy().into_owned()).collect()
}

#[test]
fn every_format_loads_to_the_exact_cameras_with_the_same_held_out_views() {
    for lens in LENSES {
        let c = render_capture(&tiny(lens)).unwrap();
        let held_out = ["view_000.png", "view_008.png"];
        for format in CaptureFormat::ALL {
            let dir = tempfile::tempdir().unwrap();
            write_capture(dir.path(), &c, format).unwrap();
            let load = |split| match format {
                CaptureFormat::Ngp | CaptureFormat::Nerfstudio => {
                    load_ngp(&dir.path().join("transforms.json"), split, NgpSplit::EveryNth(8), LoadOptions::default()).unwrap()
                }
                _ => load_colmap(dir.path(), split, LoadOptions::default()).unwrap(),
            };
            let (train, test) = (load(Split::Train), load(Split::Test));
            let mut test_names = names(&test);
            test_names.sort();
            assert_eq!(test_names, held_out, "{format:?}");
            assert_eq!(train.images.len(), 14, "{format:?}");
            assert!(names(&train).iter().all(|n| !held_out.contains(&n.as_str())));
            for ds in [&train, &test] {
                assert_eq!(ds.aabb_scale as f64, c.aabb_scale, "{format:?}");
                assert_eq!((ds.scale, ds.offset), (0.33, [0.5; 3]), "{format:?}");
                for (cam, name) in ds.cameras.iter().zip(names(ds)) {
                    let k = c.names.iter().position(|n| *n == name).unwrap();
                    for i in 0..3 {
                        for j in 0..4 {
                            let (got, want) = (f64::from(cam.c2w[i][j]), c.poses[k][i][j]);
                            assert!((got - want).abs() < 1e-5, "{format:?} {name} [{i}][{j}]: {got} vs {want}");
                        }
                    }
                    let l = &c.lens;
                    assert_eq!([cam.fx, cam.fy, cam.cx, cam.cy], [l.fx, l.fy, l.cx, l.cy].map(|v| v as f32), "{format:?}");
                    assert_eq!(cam.distortion.coefficients(), l.distortion.map(|v| v as f32), "{format:?}");
                    assert_eq!(cam.distortion.is_fisheye(), l.fisheye, "{format:?}");
                }
                // The pixels are the rendered ones, opaque.
                let k = c.names.iter().position(|n| *n == names(ds)[0]).unwrap();
                let px = c.images[k].get_pixel(7, 5).0;
                let got = ds.images[0].rgba(5 * 20 + 7);
                assert_eq!(got, [px[0], px[1], px[2], 255].map(|v| f32::from(v) / 255.0), "{format:?}");
            }
        }
    }
}

/// The nerfstudio variant is what ns-process-data writes (the poses in a
/// moved world, a non-identity `applied_transform`, `sparse_pc.ply`, no
/// box), and the loader's normalisation lands it on the COLMAP variant's
/// trainer cameras with the box the COLMAP loader picks.
#[test]
fn the_nerfstudio_variant_loads_to_the_colmap_variants_cameras_and_box() {
    use crate::dataset::nerfstudio;
    for lens in LENSES {
        let c = render_capture(&tiny(lens)).unwrap();
        let (ns, colmap) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        write_capture(ns.path(), &c, CaptureFormat::Nerfstudio).unwrap();
        write_capture(colmap.path(), &c, CaptureFormat::ColmapBinary).unwrap();
        let file = ns.path().join("transforms.json");
        let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
        assert!(json.get("aabb_scale").is_none() && json.get("scale").is_none(), "no instant-ngp box");
        assert_eq!(json["applied_transform"], serde_json::json!(NERFSTUDIO_APPLIED_TRANSFORM));
        assert_eq!(json["ply_file_path"], "sparse_pc.ply");
        assert!(ns.path().join("sparse_pc.ply").is_file());
        // The written poses are not the exact ones: the loader has work.
        let written = json["frames"][0]["transform_matrix"][0][3].as_f64().unwrap();
        assert!((written - c.poses[1][0][3]).abs() > 0.5, "{written} vs {}", c.poses[1][0][3]);
        for split in [Split::Train, Split::Test] {
            let a = load_ngp(&file, split, NgpSplit::EveryNth(8), LoadOptions::default()).unwrap();
            let b = load_colmap(colmap.path(), split, LoadOptions::default()).unwrap();
            assert_eq!((a.aabb_scale, a.scale, a.offset), (b.aabb_scale, b.scale, b.offset), "{split:?}");
            assert_eq!(f64::from(a.aabb_scale), c.aabb_scale);
            let by_name = |ds: &Dataset| {
                let mut v: Vec<(String, crate::dataset::Camera)> = names(ds).into_iter().zip(ds.cameras.iter().copied()).collect();
                v.sort_by(|x, y| x.0.cmp(&y.0));
                v
            };
            let (a, b) = (by_name(&a), by_name(&b));
            assert_eq!(a.len(), b.len());
            for ((na, ca), (nb, cb)) in a.iter().zip(&b) {
                assert_eq!(na, nb);
                for i in 0..3 {
                    for j in 0..4 {
                        assert!((ca.c2w[i][j] - cb.c2w[i][j]).abs() < 1e-5, "{lens:?} {na} [{i}][{j}]: {} vs {}", ca.c2w[i][j], cb.c2w[i][j]);
                    }
                }
                assert_eq!((ca.fx, ca.cx, ca.distortion), (cb.fx, cb.cx, cb.distortion));
            }
        }
        // Exports go back to the file's world (where its poses and points
        // are), and one applied_transform further to COLMAP's.
        let frame = nerfstudio::normalisation(&file).unwrap().unwrap();
        let colmap_n = crate::dataset::colmap::normalisation(colmap.path()).unwrap();
        let applied = frame.applied.unwrap();
        for p in c.points.iter().take(20).map(|p| p.position) {
            // The trainer's world is the exact one (to rounding).
            let (file_world, colmap_world_p) = (frame.normalisation.unpoint(p), colmap_n.unpoint(p));
            let (want_file, want_colmap) = (nerfstudio_world().point(p), colmap_world().point(p));
            let close = |x: [f64; 3], y: [f64; 3]| (0..3).all(|i| (x[i] - y[i]).abs() < 1e-5);
            assert!(close(file_world, want_file), "{file_world:?} vs {want_file:?}");
            assert!(close(colmap_world_p, want_colmap), "{colmap_world_p:?} vs {want_colmap:?}");
            assert!(close(applied.unpoint(file_world), want_colmap));
            let back = frame.normalisation.point(file_world);
            assert!(close(back, p));
        }
        let line = frame.describe();
        assert!(line.contains("applied_transform undone") && line.contains("scale"), "{line}");
    }
}

/// What a damaged nerfstudio file says: one line naming it and the field.
#[test]
fn bad_nerfstudio_fields_name_the_file_and_the_field() {
    let c = render_capture(&CaptureOptions { n_views: 8, n_points: 100, ..tiny(CaptureLens::Pinhole) }).unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_capture(dir.path(), &c, CaptureFormat::Nerfstudio).unwrap();
    let file = dir.path().join("transforms.json");
    let good: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    let ply = std::fs::read(dir.path().join("sparse_pc.ply")).unwrap();
    let load = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        edit(&mut v);
        std::fs::write(&file, serde_json::to_vec(&v).unwrap()).unwrap();
        load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).map(|_| ()).map_err(|e| e.to_string())
    };
    assert_eq!(load(&|_| {}), Ok(()));
    use serde_json::json;
    for (edit, field, want) in [
        (Box::new(|v: &mut serde_json::Value| v["applied_transform"] = json!([[1, 0, 0, 0], [0, 1, 0, 0]])) as Box<dyn Fn(&mut serde_json::Value)>, "applied_transform", "not a 3x4 or 4x4"),
        (Box::new(|v: &mut serde_json::Value| v["applied_transform"][1][2] = json!("x")), "applied_transform[1][2]", "not a finite number"),
        (Box::new(|v: &mut serde_json::Value| v["applied_transform"] = json!([[0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0]])), "applied_transform", "singular"),
        (Box::new(|v: &mut serde_json::Value| v["applied_transform"] = json!([[1, 0.3, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0]])), "applied_transform", "not a rotation times a scale"),
        (Box::new(|v: &mut serde_json::Value| v["applied_transform"] = json!([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 1, 1]])), "applied_transform", "last row"),
        (Box::new(|v: &mut serde_json::Value| v["ply_file_path"] = json!("missing.ply")), "ply_file_path", "is not a file"),
        (Box::new(|v: &mut serde_json::Value| v["ply_file_path"] = json!("../sparse_pc.ply")), "ply_file_path", "leaves the dataset folder"),
    ] {
        let e = load(&*edit).unwrap_err();
        assert!(e.contains("transforms.json") && e.contains(&format!("`{field}`")) && e.contains(want) && !e.contains('\n'), "{field}: {e}");
        // The exports' normalisation reads the same fields.
        if field.starts_with("applied_transform") {
            let n = crate::dataset::nerfstudio::normalisation(&file).unwrap_err().to_string();
            assert!(n.contains(want), "{n}");
        }
    }
    // A damaged point file names itself.
    std::fs::write(dir.path().join("sparse_pc.ply"), &ply[..ply.len() / 2]).unwrap();
    let e = load(&|_| {}).unwrap_err();
    assert!(e.contains("sparse_pc.ply") && e.contains("vertex"), "{e}");
    std::fs::write(dir.path().join("sparse_pc.ply"), &ply).unwrap();
    // The detection rule: the same file with instant-ngp's box is read as
    // instant-ngp's, its poses as written (applied_transform ignored).
    let mut v = good.clone();
    v["aabb_scale"] = json!(16);
    std::fs::write(&file, serde_json::to_vec(&v).unwrap()).unwrap();
    assert!(crate::dataset::nerfstudio::normalisation(&file).unwrap().is_none());
    let ds = load_ngp(&file, Split::Train, NgpSplit::All, LoadOptions::default()).unwrap();
    let written = v["frames"][0]["transform_matrix"][0][3].as_f64().unwrap() as f32;
    assert_eq!((ds.aabb_scale, ds.cameras[0].c2w[0][3]), (16.0, written));
}
