use std::path::Path;

use super::*;

// ---------------------------------------------------------------- metrics

/// Deterministic 24-bit values, reproducible exactly in Python (the skimage
/// reference values below were computed from the same formula).
fn h(i: usize, seed: u32) -> u32 {
    ((i as u32).wrapping_mul(2654435761) ^ seed).wrapping_mul(2246822519) >> 8
}

fn pair(w: usize, hgt: usize) -> (Vec<f32>, Vec<f32>) {
    let n = w * hgt * 3;
    let a = (0..n)
        .map(|i| h(i, 0x9e3779b9) as f32 / 16777216.0)
        .collect();
    let b = (0..n)
        .map(|i| ((3 * h(i, 0x9e3779b9) + h(i, 0x85ebca6b)) / 4) as f32 / 16777216.0)
        .collect();
    (a, b)
}

/// Brute-force SSIM: a 2-D Gaussian per window position (not separable),
/// clamped window as documented, straight from Wang et al. 2004 eq. 13-14.
fn ssim_brute(a: &[f32], b: &[f32], w: usize, hgt: usize) -> f64 {
    let (kx, ky) = (w.min(11), hgt.min(11));
    let (cx, cy) = ((kx as f64 - 1.0) / 2.0, (ky as f64 - 1.0) / 2.0);
    let mut win = vec![0.0; kx * ky];
    for j in 0..ky {
        for i in 0..kx {
            let (dx, dy) = (i as f64 - cx, j as f64 - cy);
            win[j * kx + i] = (-(dx * dx + dy * dy) / (2.0 * 1.5 * 1.5)).exp();
        }
    }
    let s: f64 = win.iter().sum();
    win.iter_mut().for_each(|v| *v /= s);
    let (c1, c2) = (1e-4, 9e-4);
    let (mut total, mut n) = (0.0, 0);
    for c in 0..3 {
        for y0 in 0..=hgt - ky {
            for x0 in 0..=w - kx {
                let (mut ux, mut uy, mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for j in 0..ky {
                    for i in 0..kx {
                        let k = win[j * kx + i];
                        let p = 3 * ((y0 + j) * w + x0 + i) + c;
                        let (u, v) = (f64::from(a[p]), f64::from(b[p]));
                        ux += k * u;
                        uy += k * v;
                        xx += k * u * u;
                        yy += k * v * v;
                        xy += k * u * v;
                    }
                }
                let (vx, vy, cxy) = (xx - ux * ux, yy - uy * uy, xy - ux * uy);
                total += (2.0 * ux * uy + c1) * (2.0 * cxy + c2)
                    / ((ux * ux + uy * uy + c1) * (vx + vy + c2));
                n += 1;
            }
        }
    }
    total / n as f64
}

#[test]
fn identical_images_are_perfect() {
    let (a, _) = pair(16, 12);
    assert_eq!(mse(&a, &a).unwrap(), 0.0);
    assert_eq!(psnr(&a, &a).unwrap(), f64::INFINITY);
    assert!((ssim(&a, &a, 16, 12).unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn constant_offset_of_a_tenth_is_20_db() {
    let a = vec![0.3_f32; 5 * 4 * 3];
    let b = vec![0.4_f32; 5 * 4 * 3];
    assert!((psnr(&a, &b).unwrap() - 20.0).abs() < 1e-5);
    assert!((mse(&a, &b).unwrap() - 0.01).abs() < 1e-8);
    assert!((psnr_from_mse(0.01) - 20.0).abs() < 1e-12);
    assert!((psnr_from_mse(1e-3) - 30.0).abs() < 1e-12);
    assert_eq!(psnr_from_mse(0.0), f64::INFINITY);
}

#[test]
fn psnr_clamps_but_mse_does_not() {
    let a = vec![1.5_f32, 0.5, -1.0];
    let b = vec![1.0_f32, 0.5, 0.0];
    assert_eq!(psnr(&a, &b).unwrap(), f64::INFINITY);
    assert!((mse(&a, &b).unwrap() - (0.25 + 1.0) / 3.0).abs() < 1e-12);
}

#[test]
fn ssim_matches_skimage() {
    // skimage 0.26 structural_similarity(a, b, gaussian_weights=True,
    // sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=2)
    // on float64 copies of these images.
    for (w, hgt, want) in [
        (23, 17, 0.9192030818487168),
        (11, 11, 0.9487158709193082),
        (40, 32, 0.9211444109626096),
    ] {
        let (a, b) = pair(w, hgt);
        let got = ssim(&a, &b, w, hgt).unwrap();
        assert!(
            (got - want).abs() < 1e-9,
            "{w}x{hgt}: {got} vs skimage {want}"
        );
    }
}

#[test]
fn ssim_matches_brute_force_including_small_images() {
    for (w, hgt) in [(23, 17), (8, 6), (15, 9), (1, 1)] {
        let (a, b) = pair(w, hgt);
        let got = ssim(&a, &b, w, hgt).unwrap();
        let want = ssim_brute(&a, &b, w, hgt);
        assert!((got - want).abs() < 1e-10, "{w}x{hgt}: {got} vs {want}");
    }
}

#[test]
fn ssim_of_constant_images_is_the_luminance_term() {
    // Zero variances leave (2 mx my + C1) / (mx^2 + my^2 + C1).
    let (x, y) = (0.5_f64, 0.6_f64);
    let a = vec![x as f32; 12 * 12 * 3];
    let b = vec![y as f32; 12 * 12 * 3];
    let want = (2.0 * x * y + 1e-4) / (x * x + y * y + 1e-4);
    let got = ssim(&a, &b, 12, 12).unwrap();
    assert!((got - want).abs() < 1e-6, "{got} vs {want}");
}

#[test]
fn ssim_is_symmetric_bounded_and_falls_with_noise() {
    let (w, hgt) = (32, 24);
    // A smooth image plus increasing amounts of deterministic noise.
    let clean: Vec<f32> = (0..w * hgt * 3)
        .map(|i| {
            let p = i / 3;
            0.5 + 0.4 * ((p % w) as f32 / 5.0).sin() * ((p / w) as f32 / 7.0).cos()
        })
        .collect();
    let noisy = |amp: f32| -> Vec<f32> {
        clean
            .iter()
            .enumerate()
            .map(|(i, v)| v + amp * (h(i, 7) as f32 / 16777216.0 - 0.5))
            .collect()
    };
    let mut last = 1.0 + 1e-12;
    for amp in [0.0, 0.05, 0.1, 0.2, 0.4, 0.8] {
        let n = noisy(amp);
        let s = ssim(&clean, &n, w, hgt).unwrap();
        let t = ssim(&n, &clean, w, hgt).unwrap();
        assert!((s - t).abs() < 1e-12, "not symmetric: {s} vs {t}");
        assert!((-1.0..=1.0).contains(&s), "out of bounds: {s}");
        assert!(s < last, "amp {amp}: {s} not below {last}");
        last = s;
    }
    // Anti-correlated structure gives a negative SSIM.
    let inverted: Vec<f32> = clean.iter().map(|v| 1.0 - v).collect();
    let s = ssim(&clean, &inverted, w, hgt).unwrap();
    assert!((-1.0..0.0).contains(&s), "{s}");
}

#[test]
fn metrics_reject_bad_shapes() {
    let a = vec![0.0_f32; 12];
    let b = vec![0.0_f32; 9];
    let mismatch = MetricsError::LengthMismatch { a: 12, b: 9 };
    assert_eq!(mse(&a, &b).unwrap_err(), mismatch);
    assert_eq!(psnr(&a, &b).unwrap_err(), mismatch);
    assert_eq!(ssim(&a, &b, 2, 2).unwrap_err(), mismatch);
    assert_eq!(
        ssim(&a, &a, 3, 2).unwrap_err(),
        MetricsError::Shape {
            len: 12,
            width: 3,
            height: 2,
            expected: 18
        }
    );
    assert_eq!(mse(&[], &[]).unwrap_err(), MetricsError::NotRgb { len: 0 });
    assert_eq!(
        psnr(&[0.0; 4], &[0.0; 4]).unwrap_err(),
        MetricsError::NotRgb { len: 4 }
    );
    assert!(!mismatch.to_string().contains('\n'));
}

// ---------------------------------------------------------------- images

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn to_rgb8_clamps_and_rounds() {
    assert_eq!(
        to_rgb8(&[-0.5, 0.0, 0.5, 1.0, 2.0, f32::NAN, 0.2, 0.998]),
        vec![0, 0, 128, 255, 255, 0, 51, 254]
    );
}

#[test]
fn save_png_round_trips_atomically() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.png");
    let (w, hgt) = (5_u32, 3_u32);
    let rgb: Vec<f32> = (0..w * hgt * 3).map(|i| i as f32 / 44.0).collect();
    save_png(&path, w, hgt, &rgb).unwrap();
    assert_eq!(files_in(dir.path()), vec!["frame.png".to_string()]);
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(back.dimensions(), (w, hgt));
    assert_eq!(back.into_raw(), to_rgb8(&rgb));
    // Overwriting an existing file works too.
    save_png(&path, w, hgt, &vec![1.0; rgb.len()]).unwrap();
    assert_eq!(
        image::open(&path).unwrap().to_rgb8().get_pixel(4, 2).0,
        [255; 3]
    );
}

#[test]
fn save_png_errors_name_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing").join("out.png");
    let err = save_png(&path, 1, 1, &[0.0; 3]).unwrap_err();
    assert!(matches!(err, OutputError::Io { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string()) && !msg.contains('\n'),
        "{msg}"
    );

    let ok_path = dir.path().join("short.png");
    let err = save_png(&ok_path, 2, 2, &[0.0; 9]).unwrap_err();
    assert!(matches!(err, OutputError::Input { .. }), "{err}");
    assert!(err.to_string().contains("short.png"), "{err}");
    assert!(save_png(&ok_path, 0, 2, &[]).is_err());
    assert!(files_in(dir.path()).is_empty());
}

#[test]
fn side_by_side_concatenates_with_a_grey_gap() {
    // 2x2 images: left all 0.1, right all 0.9.
    let (left, right) = (vec![0.1_f32; 12], vec![0.9_f32; 12]);
    let (out, w) = side_by_side(&left, &right, 2, 2).unwrap();
    assert_eq!(w, 2 * 2 + GAP_PX);
    assert_eq!(out.len(), w as usize * 2 * 3);
    for y in 0..2 {
        for x in 0..w as usize {
            let want = match x {
                0..2 => 0.1,
                _ if x < 2 + GAP_PX as usize => GAP_GREY,
                _ => 0.9,
            };
            let p = 3 * (y * w as usize + x);
            assert_eq!(&out[p..p + 3], &[want; 3], "pixel ({x}, {y})");
        }
    }
    assert!(side_by_side(&left, &right[..9], 2, 2).is_err());
}

#[test]
fn turbo_runs_blue_green_red() {
    assert!(
        turbo(0.0).iter().all(|&v| v < 0.2),
        "t=0 should be near black"
    );
    let [r1, g1, b1] = turbo(0.1);
    assert!(
        b1 > 0.8 && b1 > 2.0 * r1 && b1 > g1,
        "t=0.1 should be blue: {r1} {g1} {b1}"
    );
    let [r5, g5, b5] = turbo(0.5);
    assert!(
        g5 > 0.9 && g5 > r5 && g5 > b5,
        "t=0.5 should be green: {r5} {g5} {b5}"
    );
    let [r9, g9, b9] = turbo(1.0);
    assert!(
        r9 > 0.4 && r9 > 4.0 * g9 && r9 > 4.0 * b9,
        "t=1 should be red"
    );
    assert_eq!(turbo(-3.0), turbo(0.0));
    assert_eq!(turbo(7.0), turbo(1.0));
    for i in 0..=100 {
        assert!(turbo(i as f32 / 100.0)
            .iter()
            .all(|v| (0.0..=1.0).contains(v)));
    }
}

#[test]
fn depth_image_maps_range_and_fades_with_opacity() {
    let depth = [2.0, 6.0, 4.0, 4.0, f32::NAN];
    let opacity = [1.0, 1.0, 0.5, 0.0, 1.0];
    let out = depth_image(&depth, &opacity, 2.0, 6.0).unwrap();
    assert_eq!(out.len(), 15);
    assert_eq!(&out[0..3], &turbo(0.0));
    assert_eq!(&out[3..6], &turbo(1.0));
    let mid = turbo(0.5);
    for c in 0..3 {
        assert!((out[6 + c] - 0.5 * mid[c]).abs() < 1e-6);
    }
    assert_eq!(&out[9..15], &[0.0; 6]);
    assert!(matches!(
        depth_image(&depth, &opacity[..4], 2.0, 6.0),
        Err(MetricsError::LengthMismatch { a: 5, b: 4 })
    ));
    assert!(depth_image(&depth, &opacity, 6.0, 2.0).is_err());
    assert!(depth_image(&depth, &opacity, 0.0, f32::NAN).is_err());
}

#[test]
fn opacity_image_is_clamped_grey() {
    assert_eq!(
        opacity_image(&[0.0, 0.25, 1.5, -1.0, f32::NAN]),
        vec![0.0, 0.0, 0.0, 0.25, 0.25, 0.25, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    );
}

// ---------------------------------------------------------------- plot

fn pt(seconds: f64, psnr: f64) -> CurvePoint {
    CurvePoint {
        seconds,
        step: (seconds * 100.0) as u64,
        loss: 0.01,
        psnr,
    }
}

#[test]
fn crossing_interpolates_between_the_points_around_it() {
    let curve = [pt(0.0, 10.0), pt(10.0, 30.0), pt(20.0, 35.0)];
    assert!((crossing_seconds(&curve, 20.0).unwrap() - 5.0).abs() < 1e-12);
    assert!((crossing_seconds(&curve, 32.5).unwrap() - 15.0).abs() < 1e-12);
    assert_eq!(crossing_seconds(&curve, 30.0), Some(10.0));
    assert_eq!(crossing_seconds(&curve, 5.0), Some(0.0));
    assert_eq!(crossing_seconds(&curve, 36.0), None);
    assert_eq!(crossing_seconds(&[], 20.0), None);
    // The first crossing counts, even if the curve dips again later.
    let dip = [pt(0.0, 10.0), pt(2.0, 22.0), pt(4.0, 18.0), pt(6.0, 26.0)];
    assert!((crossing_seconds(&dip, 20.0).unwrap() - 2.0 * 10.0 / 12.0).abs() < 1e-12);
    // NaN points are skipped; an infinite PSNR crosses at its own time.
    let odd = [pt(0.0, 10.0), pt(5.0, f64::NAN), pt(10.0, 30.0)];
    assert!((crossing_seconds(&odd, 20.0).unwrap() - 5.0).abs() < 1e-12);
    assert_eq!(
        crossing_seconds(&[pt(1.0, 10.0), pt(3.0, f64::INFINITY)], 20.0),
        Some(3.0)
    );
}

#[test]
fn curve_point_json_field_names() {
    let p = CurvePoint {
        seconds: 1.5,
        step: 100,
        loss: 0.02,
        psnr: 21.0,
    };
    let json = serde_json::to_value(p).unwrap();
    assert_eq!(
        json,
        serde_json::json!({"seconds": 1.5, "step": 100, "loss": 0.02, "psnr": 21.0})
    );
    let back: CurvePoint = serde_json::from_value(json).unwrap();
    assert_eq!(back, p);
    // NaN (no loss before the first step) is written as null and read back.
    let first = CurvePoint { loss: f64::NAN, ..p };
    let json = serde_json::to_value(first).unwrap();
    assert_eq!(json["loss"], serde_json::Value::Null);
    let back: CurvePoint = serde_json::from_value(json).unwrap();
    assert!(back.loss.is_nan() && back.psnr == 21.0);
}

#[test]
fn plot_writes_an_svg_with_title_and_series() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("psnr.svg");
    let series = vec![
        (
            "vulkan".to_string(),
            vec![pt(0.0, 12.0), pt(5.0, 24.0), pt(9.0, 29.0)],
        ),
        (
            "cpu".to_string(),
            vec![
                pt(0.0, 11.0),
                pt(3.0, f64::NAN),
                pt(8.0, f64::INFINITY),
                pt(20.0, 21.0),
            ],
        ),
    ];
    plot_psnr_curve(&path, "lego PSNR", &series, &[20.0, 25.0, 28.0]).unwrap();
    assert_eq!(files_in(dir.path()), vec!["psnr.svg".to_string()]);
    let svg = std::fs::read_to_string(&path).unwrap();
    for needle in [
        "<svg",
        "</svg>",
        "lego PSNR",
        "vulkan",
        "cpu",
        "test PSNR (dB)",
        "training seconds",
    ] {
        assert!(svg.contains(needle), "missing {needle}");
    }
    assert!(!svg.contains("(no data)"));
}

#[test]
fn plot_without_data_still_writes_a_valid_svg() {
    let dir = tempfile::tempdir().unwrap();
    for (name, series) in [
        ("none.svg", vec![]),
        (
            "empty.svg",
            vec![
                ("a".to_string(), vec![]),
                ("b".to_string(), vec![pt(1.0, f64::NAN)]),
            ],
        ),
    ] {
        let path = dir.path().join(name);
        plot_psnr_curve(&path, "run", &series, &[]).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{name}"
        );
        assert!(svg.contains("run (no data)"), "{name}");
    }
}

#[test]
fn plot_error_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nope").join("psnr.svg");
    let err =
        plot_psnr_curve(&path, "t", &[("a".into(), vec![pt(1.0, 20.0)])], &[20.0]).unwrap_err();
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "{err}"
    );
}

// ---------------------------------------------------------------- gif

#[test]
fn gif_round_trips_frames_and_loops_forever() {
    use image::codecs::gif::GifDecoder;
    use image::AnimationDecoder;

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("orbit.gif");
    let (w, hgt) = (5_u32, 4_u32);
    let colours = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let frames: Vec<Vec<f32>> = colours
        .iter()
        .map(|c| c.repeat((w * hgt) as usize))
        .collect();
    save_gif(&path, w, hgt, &frames, 50).unwrap();
    assert_eq!(files_in(dir.path()), vec!["orbit.gif".to_string()]);

    let bytes = std::fs::read(&path).unwrap();
    // NETSCAPE2.0 application extension with loop count 0 = forever.
    let ext = b"NETSCAPE2.0\x03\x01\x00\x00";
    assert!(
        bytes.windows(ext.len()).any(|win| win == ext),
        "no infinite loop block"
    );

    let decoded = GifDecoder::new(std::io::Cursor::new(bytes))
        .unwrap()
        .into_frames();
    let decoded: Vec<_> = decoded.collect_frames().unwrap();
    assert_eq!(decoded.len(), 3);
    for (f, c) in decoded.iter().zip(colours) {
        assert_eq!(f.buffer().dimensions(), (w, hgt));
        assert_eq!(f.delay().numer_denom_ms(), (50, 1));
        let px = f.buffer().get_pixel(2, 1).0;
        for k in 0..3 {
            assert!(
                (f32::from(px[k]) - c[k] * 255.0).abs() <= 8.0,
                "{px:?} vs {c:?}"
            );
        }
    }
}

#[test]
fn gif_rejects_bad_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.gif");
    let err = save_gif(&path, 2, 2, &[], 40).unwrap_err();
    assert!(err.to_string().contains("no frames"), "{err}");
    let frames = vec![vec![0.0; 12], vec![0.0; 11], vec![0.0; 12]];
    let err = save_gif(&path, 2, 2, &frames, 40).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("frames[1]") && msg.contains("bad.gif"),
        "{msg}"
    );
    assert!(files_in(dir.path()).is_empty());
}

#[test]
fn a_masked_error_counts_only_kept_pixels() {
    let a = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5];
    let b = [0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.5, 0.5, 0.7];
    let (se, n) = masked_squared_error(&a, &b, &[true, false, true]).unwrap();
    assert_eq!(n, 6);
    assert!((se - (3.0 * 0.01 + 0.04)).abs() < 1e-6, "{se}");
    // All kept: the plain MSE's sum.
    let (all, n) = masked_squared_error(&a, &b, &[true; 3]).unwrap();
    assert!((all / n as f64 - mse(&a, &b).unwrap()).abs() < 1e-12);
    assert!(masked_squared_error(&a, &b, &[true; 2]).is_err());
}
