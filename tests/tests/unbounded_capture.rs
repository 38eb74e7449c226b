//! Every capture loader on the built-in unbounded capture (issue 12):
//! the scene of `yamata_nerf::scene::capture` (the built-in objects on a
//! checkered ground under a sky dome, every pixel opaque) written as
//! instant-ngp with the exact poses, as a COLMAP model in text and in
//! binary (in a world moved by a similarity, so the loader's normalisation
//! works), as nerfstudio, rendered through OpenCV radial-tangential
//! distortion as COLMAP (OPENCV camera) and nerfstudio (k1 k2 p1 p2), and
//! through a 120-degree fisheye (OpenCV's fisheye model) as COLMAP
//! (OPENCV_FISHEYE), nerfstudio (OPENCV_FISHEYE) and instant-ngp
//! (`is_fisheye`, the exact poses). Each
//! is trained with the same small settings on OpenCL (PoCL here) through
//! `run::train` and evaluated on its own held-out views, which are the
//! same views in every format (views 0, 8 and 16); each loader's test PSNR
//! must be within [`WITHIN_DB`] of the exact-pose run's on the same images
//! (the distorted views are also written as instant-ngp with the exact
//! poses and the distortion, as their reference). The COLMAP text
//! model is checked to load to the binary model's data bit for bit (the
//! dataset fingerprints of both splits) rather than trained again.
//!
//! Measured on PoCL (2 cores, 400 steps of 2048 samples, 3-13 s a run,
//! 33 s in all): mean colour 10.62 dB; exact poses, COLMAP binary and
//! nerfstudio 15.49 dB each (one occupancy grid, the cone stepping's
//! default of four pixel footprints; 13.96 dB before it, with instant-ngp's
//! 1/256), the distorted views 15.30 dB for all three loaders, the fisheye
//! views 22.12 dB with the exact poses and 21.59 dB through COLMAP and
//! nerfstudio (the fisheye's rays march more sky and ground per pixel,
//! which a small run learns sooner). The COLMAP loader's poses differ from
//! the exact ones by rounding (3e-16 in one entry): that changes no ray of
//! the pinhole and distorted runs, but shifts the fisheye run's trajectory,
//! by 0.53 dB. Training on
//! PoCL is deterministic (tests/tests/train_deterministic.rs), so loaders
//! that read the same data to the bit land on the same PSNR. The nested
//! cascades on the exact poses: 16.10 dB, SSIM 0.403, 31.0 samples per ray,
//! against one grid's 15.49 dB, SSIM 0.554, 10.9 samples per ray. What the
//! 1 dB bound catches at this size: a wrong
//! normalisation, split, image or intrinsics order; not a subtle error:
//! with the distortion dropped from the files (distorted images read as
//! pinhole) the run scored 13.18 dB, and with every pose turned by 1
//! degree 14.57 dB, both inside the bound (measured before the cone
//! default). The exact checks (poses within
//! 1e-5 of the exact ones, intrinsics, distortion, held-out views) are the
//! unit tests beside the writers (`nerf::scene::capture`), and here the
//! kernel oracle's rays through the distorted and fisheye views, which
//! must be the rendered rays within 1e-3 px (4.9e-6 and 1.7e-6 measured;
//! 1.66 and 6.46 px off when read as a plain pinhole).
//!
//! Without an OpenCL driver the test prints why and passes, except in CI
//! (`CI=true`), where every backend must run.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use yamata_compute::Device;
use yamata_conformance::captures::{self, CAPTURE};
use yamata_nerf::dataset::{Background, Split};
use yamata_nerf::eval;
use yamata_nerf::run::{self, Metrics};
use yamata_nerf::scene::capture::{render_capture, write_capture, CaptureFormat, CaptureLens, CaptureOptions};

/// Training steps of every run, 2048 samples each.
const STEPS: u64 = 400;
/// A loader's test PSNR against the exact poses' (issue 12).
const WITHIN_DB: f64 = 1.0;
/// The exact-pose run must beat the mean colour by this much, or the
/// comparison says nothing. Measured: mean colour 10.62 dB, the exact
/// poses 13.78-14.22 dB over six runs while PoCL's float-atomic sums still
/// varied the trajectory, i.e. +3.2 to +3.6 dB. Since training on PoCL sums
/// every gradient in a fixed order (tests/tests/train_deterministic.rs), a
/// run is the same bits every time, and the loaders of the same images
/// land on the same PSNR to 0.01 dB (13.96 plain, 13.82 distorted).
const LEARNT_DB: f64 = 2.0;

fn device() -> Option<Arc<dyn Device>> {
    captures::opencl("the unbounded capture")
}

/// Trains on `data` (opaque: the images' border colour as background) with
/// one occupancy grid over the box (the CPU drivers' default).
fn train(device: &Arc<dyn Device>, data: &Path, out: &Path) -> Metrics {
    train_with(device, data, out, 1)
}

/// [`train`] with `cascades` nested occupancy grids (0: one per doubling
/// of `aabb_scale`).
fn train_with(device: &Arc<dyn Device>, data: &Path, out: &Path, cascades: u32) -> Metrics {
    let background = Background::default_for(&run::load_split(data, Split::Train, 1).unwrap());
    assert!(matches!(background, Background::Color(_)), "{}: the capture is opaque", data.display());
    captures::train(device, data, out, STEPS, cascades)
}

/// PSNR of predicting every test pixel as the training images' mean
/// colour: what a run that learnt nothing but the average scores.
fn mean_colour_psnr(data: &Path) -> f64 {
    let rgb = |split| -> Vec<f32> {
        let ds = run::load_split(data, split, 1).unwrap();
        ds.images.iter().flat_map(|im| (0..im.pixel_count()).flat_map(|i| im.rgba(i)[..3].to_vec()).collect::<Vec<_>>()).collect()
    };
    let (train, test) = (rgb(Split::Train), rgb(Split::Test));
    let n = (train.len() / 3) as f64;
    let mean: Vec<f32> = (0..3).map(|c| (train.iter().skip(c).step_by(3).map(|&v| f64::from(v)).sum::<f64>() / n) as f32).collect();
    let prediction: Vec<f32> = (0..test.len()).map(|i| mean[i % 3]).collect();
    eval::psnr(&prediction, &test).unwrap()
}

/// The held-out views' file names, sorted.
fn held_out(data: &Path) -> Vec<String> {
    let test = run::load_split(data, Split::Test, 1).unwrap();
    let mut names: Vec<String> = test.images.iter().map(|im| im.path.file_name().unwrap().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

#[test]
fn every_loader_lands_within_a_decibel_of_the_exact_poses() {
    let Some(device) = device() else { return };
    let t0 = Instant::now();
    let root = tempfile::tempdir().unwrap();
    let plain = render_capture(&CAPTURE).unwrap();
    let distorted = render_capture(&CaptureOptions { lens: CaptureLens::Distorted, ..CAPTURE }).unwrap();
    let fisheye = render_capture(&CaptureOptions { lens: CaptureLens::Fisheye, ..CAPTURE }).unwrap();
    let mut runs: Vec<(&str, PathBuf)> = Vec::new();
    for (name, capture, format) in [
        ("exact poses (instant-ngp)", &plain, CaptureFormat::Ngp),
        ("COLMAP text", &plain, CaptureFormat::ColmapText),
        ("COLMAP binary", &plain, CaptureFormat::ColmapBinary),
        ("nerfstudio", &plain, CaptureFormat::Nerfstudio),
        ("exact poses, distorted (instant-ngp)", &distorted, CaptureFormat::Ngp),
        ("COLMAP binary, distorted (OPENCV)", &distorted, CaptureFormat::ColmapBinary),
        ("nerfstudio, distorted", &distorted, CaptureFormat::Nerfstudio),
        ("exact poses, fisheye (instant-ngp)", &fisheye, CaptureFormat::Ngp),
        ("COLMAP binary, fisheye (OPENCV_FISHEYE)", &fisheye, CaptureFormat::ColmapBinary),
        ("nerfstudio, fisheye (OPENCV_FISHEYE)", &fisheye, CaptureFormat::Nerfstudio),
    ] {
        let dir = root.path().join(runs.len().to_string());
        write_capture(&dir, capture, format).unwrap();
        runs.push((name, dir));
    }
    let written = t0.elapsed().as_secs_f64();
    let want = ["view_000.png", "view_008.png", "view_016.png"];
    for (name, dir) in &runs {
        assert_eq!(held_out(dir), want, "{name}: the held-out views");
    }
    let floor = mean_colour_psnr(&runs[0].1) + LEARNT_DB;
    // Text and binary are the same model: the same data to the bit, for
    // both splits, so the text model is not trained again (a second run
    // would differ only by PoCL's float-atomic summation order).
    for split in [Split::Train, Split::Test] {
        let fingerprint = |d: &Path| run::load_split(d, split, 1).unwrap().fingerprint();
        assert_eq!(fingerprint(&runs[1].1), fingerprint(&runs[2].1), "COLMAP text and binary, {split:?}");
    }
    runs.remove(1);

    let mut psnr = Vec::new();
    for (name, dir) in &runs {
        let t = Instant::now();
        let m = train(&device, dir, &dir.join("run"));
        println!(
            "{name:<37} test PSNR {:.2} dB, SSIM {:.3}, {} steps, {:.1} samples/ray, {:.1} s",
            m.psnr,
            m.ssim,
            m.steps,
            m.samples_per_ray,
            t.elapsed().as_secs_f64()
        );
        assert_eq!((m.steps, m.eval_views), (STEPS, 3), "{name}");
        psnr.push(m.psnr);
    }
    println!("written in {written:.1} s; {:.1} s in all", t0.elapsed().as_secs_f64());
    // Each loader against the exact poses of the same images: the
    // distorted views (a barrel squeezes more of the scene into each
    // pixel) and the fisheye's (120 degrees in as many pixels as the
    // pinhole's 40) score lower than the plain ones whatever the loader.
    let exact = psnr[0];
    assert!(exact >= floor, "the exact poses' test PSNR {exact:.2} dB is below {floor:.2} dB: the run learnt too little to compare loaders");
    for (i, ((name, _), p)) in runs.iter().zip(&psnr).enumerate() {
        // Runs 0, 3 and 6 are the exact poses of the plain, distorted and
        // fisheye images; each is followed by its loaders.
        if i % 3 == 0 {
            continue;
        }
        let reference = psnr[i - i % 3];
        assert!(
            (p - reference).abs() <= WITHIN_DB,
            "{name}: test PSNR {p:.2} dB is not within {WITHIN_DB} dB of the exact poses' {reference:.2} dB (same images)"
        );
    }
}

/// instant-ngp's nested cascades (4 for this capture's `aabb_scale` 8)
/// against the single grid on the same exact-pose capture: both learn, the
/// cascaded run saves, reloads (4 x 32^3 cells) and evaluates, and the
/// numbers are printed for the note. Which one is better is a measurement
/// (docs/design.md), not an assertion: on this 48x36 capture the march's
/// coarse steps (16 per diagonal) mostly ask the outer cascades.
#[test]
fn nested_cascades_train_beside_the_single_grid() {
    let Some(device) = device() else { return };
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("exact");
    write_capture(&dir, &render_capture(&CAPTURE).unwrap(), CaptureFormat::Ngp).unwrap();
    let floor = mean_colour_psnr(&dir) + LEARNT_DB;
    for (name, cascades) in [("one grid", 1), ("cascades", 0)] {
        let t = Instant::now();
        let m = train_with(&device, &dir, &root.path().join(name), cascades);
        println!(
            "{name:<9} test PSNR {:.2} dB, SSIM {:.3}, {:.1} samples/ray, {:.2} of cells occupied, {:.1} s",
            m.psnr,
            m.ssim,
            m.samples_per_ray,
            m.occupied_fraction.unwrap_or(f64::NAN),
            t.elapsed().as_secs_f64()
        );
        assert_eq!((m.steps, m.eval_views), (STEPS, 3), "{name}");
        assert!(m.psnr >= floor, "{name}: test PSNR {:.2} dB is below {floor:.2} dB: it learnt too little", m.psnr);
    }
    let saved = yamata_nerf::checkpoint::Checkpoint::load(&root.path().join("cascades")).unwrap();
    let (field, meta) = yamata_nerf::field::Field::from_checkpoint(device.clone(), &saved).unwrap();
    assert_eq!(meta.occupancy.map(|o| o.cascades), Some(4), "aabb_scale 8: cascades of 1, 2, 4 and 8 unit scenes");
    assert_eq!(field.grid.as_ref().map(|g| g.n_cells()), Some(4 * 32 * 32 * 32));
}

/// The rays the trainer marches through the distorted and fisheye views, from each
/// loader's cameras through the ray kernel's oracle (`yamata_reference`,
/// which the conformance suite holds every backend to), are the rays the
/// images were rendered along: the loaders read the distortion the
/// writers wrote, and the kernel undistorts in the direction the renderer
/// distorts. Dropping the distortion moves them by pixels: the 1 dB bound
/// alone cannot see that at this size (see the module docs).
#[test]
fn the_kernels_rays_through_the_distorted_views_are_the_rendered_ones() {
    use yamata_nerf::march::{rays::device_camera, RayGenParams};
    let root = tempfile::tempdir().unwrap();
    let (w, h) = (CAPTURE.width, CAPTURE.height);
    for lens in [CaptureLens::Distorted, CaptureLens::Fisheye] {
        let capture = render_capture(&CaptureOptions { lens, ..CAPTURE }).unwrap();
        for format in [CaptureFormat::ColmapBinary, CaptureFormat::Nerfstudio, CaptureFormat::Ngp] {
            let dir = root.path().join(format!("{lens:?} {}", format.name()));
            write_capture(&dir, &capture, format).unwrap();
            let ds = run::load_split(&dir, Split::Train, 1).unwrap();
            let mut worst = 0f64;
            let mut worst_pinhole = 0f64;
            for (i, (cam, im)) in ds.cameras.iter().zip(&ds.images).enumerate() {
                let k = capture.names.iter().position(|n| im.path.ends_with(n)).unwrap();
                // The same camera read as an undistorted pinhole.
                let mut pinhole = device_camera(cam);
                pinhole.distortion = [0.0; 4];
                pinhole.lens = [0; 4];
                let params = RayGenParams {
                    n_rays: w * h,
                    mode: 1,
                    image: 0,
                    first_pixel: 0,
                    n_images: 1,
                    width: w,
                    height: h,
                    seed: 0,
                    bg_mode: 0,
                    bg_r: 1.0,
                    bg_g: 1.0,
                    bg_b: 1.0,
                    ndc: 0,
                    near: 0.0,
                    far: 1e4,
                    n_kept: 0,
                    pixel_centers: 0,
                };
                let pixels = vec![0u32; (w * h) as usize];
                let rays = yamata_reference::ray_march::generate_rays(&[device_camera(cam)], &pixels, &params).unwrap();
                let plain = yamata_reference::ray_march::generate_rays(&[pinhole], &pixels, &params).unwrap();
                for (p, (r, q)) in rays.rays.iter().zip(&plain.rays).enumerate() {
                    let (px, py) = (f64::from(p as u32 % w) + 0.5, f64::from(p as u32 / w) + 0.5);
                    let want = capture.lens.ray(&capture.poses[k], px, py).unwrap();
                    let n = want.dir.iter().map(|v| v * v).sum::<f64>().sqrt();
                    // atan2(|a x b|, a . b): acos of the dot product would
                    // turn f32 rounding (1e-7) into 3e-4 rad near 1.
                    let angle = |d: [f32; 4]| {
                        let a = [0, 1, 2].map(|i| f64::from(d[i]));
                        let b = want.dir.map(|v| v / n);
                        let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
                        c.iter().map(|v| v * v).sum::<f64>().sqrt().atan2((0..3).map(|i| a[i] * b[i]).sum::<f64>())
                    };
                    worst = worst.max(angle(r.direction));
                    worst_pinhole = worst_pinhole.max(angle(q.direction));
                    let o = [0, 1, 2].map(|a| (f64::from(r.origin[a]) - want.origin[a]).abs());
                    assert!(o.iter().all(|&e| e < 1e-5), "{format:?} view {i}: origin off by {o:?}");
                }
            }
            let f = capture.lens.fx;
            println!("{lens:?} {format:?}: the kernel's rays within {:.2e} px of the rendered ones ({:.2} px as a pinhole)", worst * f, worst_pinhole * f);
            // Measured 4.9e-6 px (f32 rounding); 1.66 px without the distortion.
            assert!(worst * f < 1e-3, "{lens:?} {format:?}: the kernel's rays are {:.3} px off the rendered ones", worst * f);
            assert!(worst_pinhole * f > 1.0, "{lens:?} {format:?}: the lens should move rays by pixels, {:.3} px", worst_pinhole * f);
        }
    }
}
