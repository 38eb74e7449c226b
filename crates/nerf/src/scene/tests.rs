use super::tracer::*;
use super::*;

fn sphere(c: V3, r: f64) -> Shape {
    Shape::Sphere {
        center: c,
        radius: r,
    }
}

#[test]
fn ray_through_sphere_centre_hits_at_distance_minus_radius() {
    // From 5 units away along +x towards the centre: hit at t = 5 - r.
    let s = sphere([1.0, 2.0, 3.0], 0.75);
    let ray = Ray {
        origin: [6.0, 2.0, 3.0],
        dir: [-1.0, 0.0, 0.0],
    };
    let (t, n) = s.intersect(&ray).expect("hit");
    assert!((t - 4.25).abs() < 1e-12, "t = {t}");
    assert!((n[0] - 1.0).abs() < 1e-12 && n[1].abs() < 1e-12 && n[2].abs() < 1e-12);
    // From the centre itself the hit is at exactly r (exit point).
    let inside = Ray {
        origin: [1.0, 2.0, 3.0],
        dir: normalize([1.0, 1.0, 1.0]),
    };
    let (t, _) = s.intersect(&inside).expect("hit from inside");
    assert!((t - 0.75).abs() < 1e-12, "t = {t}");
}

#[test]
fn sphere_and_box_misses_miss() {
    let s = sphere([0.0, 0.0, 0.0], 1.0);
    // Passes at distance 1.0001 from the centre.
    assert!(s
        .intersect(&Ray {
            origin: [-5.0, 1.0001, 0.0],
            dir: [1.0, 0.0, 0.0]
        })
        .is_none());
    // Sphere behind the ray.
    assert!(s
        .intersect(&Ray {
            origin: [5.0, 0.0, 0.0],
            dir: [1.0, 0.0, 0.0]
        })
        .is_none());
    let b = Shape::Box {
        min: [-1.0; 3],
        max: [1.0; 3],
    };
    assert!(b
        .intersect(&Ray {
            origin: [-5.0, 1.5, 0.0],
            dir: [1.0, 0.0, 0.0]
        })
        .is_none());
    assert!(b
        .intersect(&Ray {
            origin: [5.0, 0.0, 0.0],
            dir: [1.0, 0.0, 0.0]
        })
        .is_none());
}

#[test]
fn box_hit_distance_and_normal() {
    let b = Shape::Box {
        min: [-1.0, -2.0, -3.0],
        max: [1.0, 2.0, 3.0],
    };
    let (t, n) = b
        .intersect(&Ray {
            origin: [0.5, 0.0, 10.0],
            dir: [0.0, 0.0, -2.0],
        })
        .unwrap();
    assert!((t - 3.5).abs() < 1e-12, "t = {t}"); // |dir| = 2: 7 units in 3.5
    assert_eq!(n, [0.0, 0.0, 1.0]);
    // Oblique: enters the x = -1 face first.
    let (t, n) = b
        .intersect(&Ray {
            origin: [-3.0, 0.0, 0.0],
            dir: normalize([1.0, 0.5, 0.0]),
        })
        .unwrap();
    assert!((t - 2.0 * 1.25f64.sqrt()).abs() < 1e-12, "t = {t}");
    assert_eq!(n, [-1.0, 0.0, 0.0]);
}

#[test]
fn scene_nearest_hit_and_textures() {
    let scene = Scene {
        objects: vec![
            Object {
                shape: sphere([0.0, 0.0, 0.0], 1.0),
                texture: Texture::Solid([1.0, 0.0, 0.0]),
            },
            Object {
                shape: sphere([0.0, 0.0, -3.0], 1.0),
                texture: Texture::Solid([0.0, 1.0, 0.0]),
            },
        ],
        light_dir: [0.0, 0.0, 1.0],
        ambient: 0.2,
        diffuse: 0.8,
        shadows: true,
    };
    let ray = Ray {
        origin: [0.0, 0.0, 5.0],
        dir: [0.0, 0.0, -1.0],
    };
    let h = scene.hit(&ray).unwrap();
    assert_eq!(h.object, 0);
    assert!((h.t - 4.0).abs() < 1e-12);
    // Facing the light head-on: ambient + diffuse = 1.
    let c = scene.shade(&ray).unwrap();
    assert!((c[0] - 1.0).abs() < 1e-12 && c[1] == 0.0);
    // Escaping ray: background.
    assert!(scene
        .shade(&Ray {
            origin: [0.0, 5.0, 5.0],
            dir: [0.0, 0.0, -1.0]
        })
        .is_none());
    let ch = Texture::Checker {
        size: 1.0,
        a: [1.0; 3],
        b: [0.0; 3],
    };
    assert_eq!(ch.albedo([0.5, 0.5, 0.5]), [1.0; 3]);
    assert_eq!(ch.albedo([1.5, 0.5, 0.5]), [0.0; 3]);
    assert_eq!(ch.albedo([-0.5, 0.5, 0.5]), [0.0; 3]);
    let g = Texture::Gradient {
        axis: 1,
        from: 0.0,
        to: 2.0,
        a: [0.0; 3],
        b: [1.0; 3],
    };
    assert_eq!(g.albedo([9.0, 1.0, 9.0]), [0.5; 3]);
}

#[test]
fn builtin_scene_fits_the_box() {
    for o in Scene::builtin().objects {
        let (lo, hi) = match o.shape {
            Shape::Sphere { center, radius } => {
                (center.map(|c| c - radius), center.map(|c| c + radius))
            }
            Shape::Box { min, max } => (min, max),
            other => panic!("the built-in scene is bounded, not {other:?}"),
        };
        assert!(lo.iter().chain(hi.iter()).all(|v| v.abs() <= 1.5), "{o:?}");
    }
}

fn tiny() -> SceneOptions {
    SceneOptions {
        width: 24,
        height: 20,
        n_train: 3,
        n_val: 1,
        n_test: 2,
        seed: 7,
    }
}

fn check_pose(m: &[[f64; 4]; 4]) {
    let col = |j: usize| [m[0][j], m[1][j], m[2][j]];
    let (x, y, z, t) = (col(0), col(1), col(2), col(3));
    for (a, b, want) in [
        (x, x, 1.0),
        (y, y, 1.0),
        (z, z, 1.0),
        (x, y, 0.0),
        (x, z, 0.0),
        (y, z, 0.0),
    ] {
        assert!((dot(a, b) - want).abs() < 1e-9, "not orthonormal: {m:?}");
    }
    assert!(
        (dot(cross(x, y), z) - 1.0).abs() < 1e-9,
        "not a rotation: {m:?}"
    );
    assert_eq!(m[3], [0.0, 0.0, 0.0, 1.0]);
    assert!((dot(t, t).sqrt() - CAMERA_RADIUS).abs() < 1e-9);
    assert!(t[2] > 0.0, "upper hemisphere");
    // Looks at the origin: -Z (view direction) is parallel to -t.
    let fwd = scale(z, -1.0);
    assert!(
        (dot(fwd, normalize(t)) + 1.0).abs() < 1e-9,
        "does not look at the origin"
    );
    // The central ray of the camera passes through the origin.
    let r = camera_ray(m, 10, 10, 5.0, 5.0);
    let closest = r.at(-dot(r.origin, r.dir) / dot(r.dir, r.dir));
    assert!(dot(closest, closest).sqrt() < 1e-9);
}

#[test]
fn written_dataset_has_the_blender_layout() {
    let dir = tempfile::tempdir().unwrap();
    let opts = tiny();
    write_nerf_synthetic(dir.path(), opts).unwrap();
    for (split, n) in [
        ("train", opts.n_train),
        ("val", opts.n_val),
        ("test", opts.n_test),
    ] {
        let text =
            std::fs::read_to_string(dir.path().join(format!("transforms_{split}.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!((v["camera_angle_x"].as_f64().unwrap() - CAMERA_ANGLE_X).abs() < 1e-12);
        let t: Transforms = serde_json::from_value(v).unwrap();
        assert_eq!(t.frames.len(), n);
        for (i, f) in t.frames.iter().enumerate() {
            assert_eq!(f.file_path, format!("./{split}/r_{i}"));
            check_pose(&f.transform_matrix);
            let img = image::open(dir.path().join(format!("{}.png", &f.file_path[2..]))).unwrap();
            assert_eq!(img.color(), image::ColorType::Rgba8);
            let img = img.to_rgba8();
            assert_eq!(img.dimensions(), (opts.width, opts.height));
            let alphas: Vec<u8> = img.pixels().map(|p| p[3]).collect();
            assert!(alphas.contains(&0), "{split} {i}: no background");
            assert!(alphas.contains(&255), "{split} {i}: no opaque pixel");
        }
    }
}

#[test]
fn edges_are_antialiased() {
    let scene = Scene::builtin();
    let pose = look_at_origin(spherical(0.3, 0.4, CAMERA_RADIUS));
    let img = render_view(&scene, &pose, 48, 48, 1);
    assert!(
        img.pixels().any(|p| p[3] > 0 && p[3] < 255),
        "no fractional alpha at edges"
    );
}

#[test]
fn same_seed_same_bytes_other_seed_other_cameras() {
    let read_all = |d: &Path| {
        let mut out = Vec::new();
        for name in [
            "transforms_train.json",
            "transforms_val.json",
            "transforms_test.json",
            "train/r_0.png",
            "train/r_2.png",
            "val/r_0.png",
            "test/r_1.png",
        ] {
            out.push(std::fs::read(d.join(name)).unwrap());
        }
        out
    };
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    write_nerf_synthetic(a.path(), tiny()).unwrap();
    write_nerf_synthetic(b.path(), tiny()).unwrap();
    write_nerf_synthetic(c.path(), SceneOptions { seed: 8, ..tiny() }).unwrap();
    let (ra, rb, rc) = (read_all(a.path()), read_all(b.path()), read_all(c.path()));
    assert_eq!(ra, rb);
    assert_ne!(ra[0], rc[0], "train cameras should depend on the seed");
}

#[test]
fn io_errors_name_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not_a_dir");
    std::fs::write(&file, b"x").unwrap();
    let err = write_nerf_synthetic(&file, tiny()).unwrap_err();
    assert!(matches!(err, SceneError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("not_a_dir"), "{err}");
    let err = write_nerf_synthetic(dir.path(), SceneOptions { width: 0, ..tiny() }).unwrap_err();
    assert!(matches!(err, SceneError::Options(_)));
}

#[test]
fn default_options_are_the_demo_size() {
    assert_eq!(
        SceneOptions::default(),
        SceneOptions {
            width: 200,
            height: 200,
            n_train: 60,
            n_val: 10,
            n_test: 20,
            seed: 0
        }
    );
}

#[test]
fn planes_are_hit_from_either_side_with_the_normal_facing_the_ray() {
    let p = Shape::Plane { point: [0.0, 0.0, -1.0], normal: [0.0, 0.0, 1.0] };
    let down = Ray { origin: [0.3, 0.2, 1.0], dir: [0.0, 0.0, -2.0] };
    let (t, n) = p.intersect(&down).unwrap();
    assert!((t - 1.0).abs() < 1e-12 && n == [0.0, 0.0, 1.0], "{t} {n:?}");
    let up = Ray { origin: [0.0, 0.0, -3.0], dir: [0.0, 0.0, 1.0] };
    assert_eq!(p.intersect(&up).unwrap().1, [0.0, 0.0, -1.0]);
    assert!(p.intersect(&Ray { origin: [0.0; 3], dir: [1.0, 0.0, 0.0] }).is_none(), "parallel");
    assert!(p.intersect(&Ray { origin: [0.0; 3], dir: [0.0, 0.0, 1.0] }).is_none(), "away");
    assert!((p.surface_distance([5.0, -2.0, 0.5]) - 1.5).abs() < 1e-12);
}

#[test]
fn the_dome_is_seen_from_inside_only_unlit_and_casts_no_shadow() {
    let d = Shape::Dome { center: [0.0; 3], radius: UNBOUNDED_DOME_RADIUS };
    let (t, n) = d.intersect(&Ray { origin: [1.0, 0.0, 0.0], dir: [1.0, 0.0, 0.0] }).unwrap();
    assert!((t - 9.0).abs() < 1e-12 && n == [-1.0, 0.0, 0.0], "{t} {n:?}");
    let (t, _) = d.intersect(&Ray { origin: [1.0, 0.0, 0.0], dir: [-1.0, 0.0, 0.0] }).unwrap();
    assert!((t - 11.0).abs() < 1e-12, "the far side, {t}");
    assert!(d.intersect(&Ray { origin: [20.0, 0.0, 0.0], dir: [-1.0, 0.0, 0.0] }).is_none(), "from outside");
    let scene = Scene::unbounded();
    // Straight up from above the objects: the sky, its own colour.
    let sky = Ray { origin: [0.0, 0.0, 1.5], dir: [0.0, 0.0, 1.0] };
    let top = [0.0, 0.0, UNBOUNDED_DOME_RADIUS];
    let dome = scene.objects.iter().find(|o| matches!(o.shape, Shape::Dome { .. })).unwrap();
    assert_eq!(scene.shade(&sky).unwrap(), dome.texture.albedo(top));
    // The open ground far from the objects is lit (the dome shadows nothing).
    let ground = Ray { origin: [6.0, 6.0, 1.0], dir: [0.0, 0.0, -1.0] };
    let plane = scene.objects.iter().find(|o| matches!(o.shape, Shape::Plane { .. })).unwrap();
    let albedo = plane.texture.albedo([6.0, 6.0, -1.0]);
    let k = scene.ambient + scene.diffuse * scene.light_dir[2];
    let got = scene.shade(&ground).unwrap();
    assert!((0..3).all(|c| (got[c] - (albedo[c] * k).min(1.0)).abs() < 1e-12), "{got:?}");
}
