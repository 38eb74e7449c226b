//! nerfstudio masks (`frames[i].mask_path`, issue 12 item 2) end to end on
//! the built-in unbounded capture (`yamata_nerf::scene::capture`, as in
//! tests/tests/unbounded_capture.rs): every training view gets a
//! passer-by, a block of garbage a quarter to a third of the image on
//! each side that no other view sees ([`add_passers_by`]), and a mask
//! excluding it. The same corrupted views are written twice as nerfstudio,
//! with and without the masks, and trained with the same settings on
//! OpenCL (PoCL here); the held-out views (0, 8, 16) are clean and
//! unmasked in both, so both runs are scored on the same pixels. With the
//! masks the training rays never see the garbage (the kernel's masked
//! draw, mode 2 of `generate_rays`), so the test PSNR must beat the run
//! without by [`MASK_GAIN_DB`]. The clean capture is trained too and
//! printed, as the ceiling.
//!
//! Measured on PoCL (2 cores, 800 steps of 2048 samples, ~8 s a run):
//! see [`MASK_GAIN_DB`].
//!
//! Without an OpenCL driver the training test prints why and passes,
//! except in CI (`CI=true`), where every backend must run. The ray check
//! and the loader checks run on the cpu device and need no driver.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use yamata::BackendKind;
use yamata_compute::Device;
use yamata_conformance::captures::{self, CAPTURE};
use yamata_nerf::dataset::{Background, Mask, Split};
use yamata_nerf::march::rays::Views;
use yamata_nerf::march::RayGenParams;
use yamata_nerf::run::{self, Metrics};
use yamata_nerf::scene::capture::{add_passers_by, mask_name, render_capture, write_capture, Capture, CaptureFormat, CaptureOptions};

/// Training steps of each run, 2048 samples each: twice unbounded_capture's
/// 400, where the runs were too unsettled to compare (see [`MASK_GAIN_DB`]).
const STEPS: u64 = 800;
/// What the masks must win by on the clean held-out views. Measured on
/// PoCL (2 cores; training there is deterministic, the same bits every
/// run: tests/tests/train_deterministic.rs), this capture and seeds, 800
/// steps: clean 15.74 dB, masked 16.68 dB, no masks 13.55 dB (SSIM 0.647,
/// 0.508, 0.361), a gain of 3.13 dB. The same runs with the training seed
/// and the passers-by moved (+1, +2, +3): gains of 4.30, 0.06 and 2.34 dB
/// (one of four runs, masked or not, learns little in 800 steps at this
/// size: 13.1 dB); at 400 steps the gains were 1.03, 2.65, -1.21 and 2.82
/// dB, too unsettled to assert on. The assertion is on the pinned,
/// reproducible run (3.13 dB measured; the bound leaves 2.1 dB for
/// another OpenCL driver, whose rounding changes the trajectory); it is
/// not a claim about every seed: three of the
/// four gave at least 2.3 dB, the fourth is the run that learnt little.
const MASK_GAIN_DB: f64 = 1.0;

fn opencl() -> Option<Arc<dyn Device>> {
    captures::opencl("the masked capture")
}

fn cpu() -> Arc<dyn Device> {
    yamata::probe(BackendKind::Cpu).unwrap().remove(0)
}

fn corrupted() -> Capture {
    let mut c = render_capture(&CAPTURE).unwrap();
    add_passers_by(&mut c, 5);
    c
}

/// The shared capture run (`captures::train`): one occupancy grid, the
/// images' border colour as background, `steps` steps, evaluated on the
/// test split.
fn train(device: &Arc<dyn Device>, data: &Path, out: &Path, steps: u64) -> Metrics {
    captures::train(device, data, out, steps, 1)
}

#[test]
fn the_loader_reads_each_frames_mask_and_names_a_bad_one() {
    let root = tempfile::tempdir().unwrap();
    let capture = corrupted();
    let dir = root.path().join("ns");
    write_capture(&dir, &capture, CaptureFormat::Nerfstudio).unwrap();
    let train = run::load_split(&dir, Split::Train, 1).unwrap();
    assert_eq!(train.images.len(), 21);
    for im in &train.images {
        let k = capture.names.iter().position(|n| im.path.ends_with(n)).unwrap();
        let want = capture.masks[k].as_ref().unwrap();
        let m = im.mask.as_ref().unwrap();
        assert!(m.keep.iter().zip(want.pixels()).all(|(&k, p)| k == (p.0[0] == 255)), "{}", im.path.display());
        assert!(m.kept() < m.keep.len() && m.kept() > m.keep.len() / 2);
    }
    // The held-out views are clean and have no mask.
    assert!(run::load_split(&dir, Split::Test, 1).unwrap().images.iter().all(|im| im.mask.is_none()));
    // --downscale 2: a block is kept only if its four pixels are.
    let half = run::load_split(&dir, Split::Train, 2).unwrap();
    let (full, small) = (train.images[0].mask.as_ref().unwrap(), half.images[0].mask.as_ref().unwrap());
    assert_eq!((small.width, small.height), (24, 18));
    assert_eq!(*small, full.downscale(2));

    // A missing mask and one of the wrong size: one line naming the field.
    let name = mask_name(&capture.names[1]);
    std::fs::rename(dir.join(&name), dir.join("moved.png")).unwrap();
    let e = run::load_split(&dir, Split::Train, 1).unwrap_err().to_string();
    assert!(e.contains("frames[0].mask_path") && e.contains("view_001.png") && !e.contains('\n'), "{e}");
    let mut small = render_capture(&CaptureOptions { width: 10, height: 10, n_views: 8, n_points: 10, ..CAPTURE }).unwrap();
    add_passers_by(&mut small, 1);
    write_capture(&root.path().join("small"), &small, CaptureFormat::Ngp).unwrap();
    std::fs::copy(root.path().join("small").join(&name), dir.join(&name)).unwrap();
    let e = run::load_split(&dir, Split::Train, 1).unwrap_err().to_string();
    assert!(e.contains("frames[0].mask_path") && e.contains("10x10") && !e.contains('\n'), "{e}");
}

/// Training rays of the masked capture, from the kept list `Views::upload`
/// builds (read back from the cpu device) through the kernel's oracle in
/// mode 2, as the trainer draws them: 600 000 rays, none through a pixel
/// the passer-by covers, and every kept pixel of the list reachable.
#[test]
fn training_rays_never_come_from_masked_pixels() {
    use yamata_nerf::march::rays::device_camera;
    let root = tempfile::tempdir().unwrap();
    let capture = corrupted();
    write_capture(root.path(), &capture, CaptureFormat::Nerfstudio).unwrap();
    let ds = run::load_split(root.path(), Split::Train, 1).unwrap();
    let device = cpu();
    let views = Views::upload(device.as_ref(), &ds).unwrap();
    let kept = views.kept.read(device.as_ref()).unwrap();
    let area = ds.width * ds.height;
    let n_kept: usize = ds.images.iter().map(|im| im.mask.as_ref().map_or(0, Mask::kept)).sum();
    assert_eq!((views.n_kept, kept.len()), (Some(n_kept as u32), n_kept));
    let cameras: Vec<_> = ds.cameras.iter().map(device_camera).collect();
    let pixels: Vec<u32> = ds.images.iter().flat_map(|im| (0..im.pixel_count()).map(|i| im.rgba8_word(i)).collect::<Vec<_>>()).collect();
    let mut drawn = vec![false; pixels.len()];
    for chunk in 0..10u32 {
        let p = RayGenParams {
            n_rays: 60_000,
            mode: 2,
            first_pixel: 60_000 * chunk,
            n_images: ds.images.len() as u32,
            width: ds.width,
            height: ds.height,
            seed: 0x7261 + chunk,
            bg_mode: 1,
            far: 1e4,
            n_kept: n_kept as u32,
            ..Default::default()
        };
        let g = yamata_reference::ray_march::generate_rays_kept(&cameras, &pixels, &kept, &p).unwrap();
        for &(image, pixel) in &g.sources {
            let im = &ds.images[image as usize];
            // The capture's own mask, not the loaded one: the block painted.
            let k = capture.names.iter().position(|n| im.path.ends_with(n)).unwrap();
            let painted = capture.masks[k].as_ref().unwrap().as_raw()[pixel as usize] == 0;
            assert!(!painted, "a ray through pixel {pixel} of {}, under the passer-by", im.path.display());
            drawn[(image * area + pixel) as usize] = true;
        }
    }
    // ~20 draws per kept pixel (600 000 rays): a uniform draw misses a
    // given one with probability e^-20, so every one of them is drawn.
    let reached = kept.iter().filter(|&&id| drawn[id as usize]).count();
    assert_eq!(reached, n_kept, "kept pixels never drawn in 600 000 rays");
}

#[test]
fn masks_beat_the_same_corrupted_capture_without_them() {
    let Some(device) = opencl() else { return };
    let t0 = Instant::now();
    let root = tempfile::tempdir().unwrap();
    let clean = render_capture(&CAPTURE).unwrap();
    let masked = corrupted();
    let mut unmasked = masked.clone();
    unmasked.masks.clear();
    let mut psnr = Vec::new();
    for (name, capture) in [("clean", &clean), ("passers-by, masked", &masked), ("passers-by, no masks", &unmasked)] {
        let dir = root.path().join(name.replace([' ', ','], "_"));
        write_capture(&dir, capture, CaptureFormat::Nerfstudio).unwrap();
        let t = Instant::now();
        let m = train(&device, &dir, &dir.join("run"), STEPS);
        println!(
            "{name:<21} test PSNR {:.2} dB, SSIM {:.3}, {} steps, {:.1} samples/ray, {:.1} s",
            m.psnr,
            m.ssim,
            m.steps,
            m.samples_per_ray,
            t.elapsed().as_secs_f64()
        );
        assert_eq!((m.steps, m.eval_views, m.masked_views), (STEPS, 3, 0), "{name}: clean, unmasked held-out views");
        psnr.push(m.psnr);
    }
    println!("{:.1} s in all", t0.elapsed().as_secs_f64());
    let (with, without) = (psnr[1], psnr[2]);
    assert!(
        with >= without + MASK_GAIN_DB,
        "with masks {with:.2} dB, without {without:.2} dB: the masks should win by {MASK_GAIN_DB} dB"
    );
}

/// Evaluation through masks: a mask keeping every pixel scores as no mask,
/// one keeping half scores only that half (and says so).
#[test]
fn evaluation_scores_only_the_kept_pixels() {
    let Some(device) = opencl() else { return };
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("clean");
    write_capture(&dir, &render_capture(&CaptureOptions { n_views: 8, ..CAPTURE }).unwrap(), CaptureFormat::Ngp).unwrap();
    // A few steps: an untrained field's errors differ across the image.
    let out = root.path().join("run");
    let _ = train(&device, &dir, &out, 20);
    let (field, _) = run::load_field(device.clone(), &out).unwrap();
    let mut test = run::load_split(&dir, Split::Test, 1).unwrap();
    let bg = Background::default_for(&run::load_split(&dir, Split::Train, 1).unwrap()).color().unwrap();
    let plain = run::evaluate(&field, &test, None, bg, &root.path().join("e0")).unwrap();
    let (w, h) = (test.width, test.height);
    let all = Mask { width: w, height: h, keep: vec![true; (w * h) as usize] };
    for im in &mut test.images {
        im.mask = Some(all.clone());
    }
    let full = run::evaluate(&field, &test, None, bg, &root.path().join("e1")).unwrap();
    assert_eq!((plain.masked_views, full.masked_views), (0, 1));
    assert!((full.psnr - plain.psnr).abs() < 1e-9, "{} vs {}", full.psnr, plain.psnr);
    let left = Mask { width: w, height: h, keep: (0..w * h).map(|i| i % w < w / 2).collect() };
    for im in &mut test.images {
        im.mask = Some(left.clone());
    }
    let half = run::evaluate(&field, &test, None, bg, &root.path().join("e2")).unwrap();
    println!("all pixels {:.3} dB, left half {:.3} dB", plain.psnr, half.psnr);
    assert!((half.psnr - plain.psnr).abs() > 1e-3, "the left half scores as the whole image");
}

