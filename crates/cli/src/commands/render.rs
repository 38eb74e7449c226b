//! `yamata eval` and `yamata render`: a saved run, re-evaluated or rendered
//! along an orbit or a camera path (nerfstudio, instant-ngp or a dataset's
//! test views) into PNG frames and an MP4 (ffmpeg) or GIF.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use yamata_nerf::camera_path::nerfstudio::{self, DataparserTransform};
use yamata_nerf::camera_path::{self, ngp, PathKind};
use yamata_nerf::dataset::{Background, Camera, Split};
use yamata_nerf::run;
use yamata_nerf::run::video::{self, Video};

use crate::shared::{device, parse_split, view_progress, HoldoutArgs};

#[derive(clap::Args, Clone, Debug)]
pub struct EvalArgs {
    /// The run's output folder (holding checkpoint.json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Dataset folder (default: the one the run trained on).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, default_value = "test", value_parser = parse_split)]
    pub split: Split,
    #[arg(long, default_value = "white")]
    pub background: Background,
    /// Evaluate only the first N views.
    #[arg(long)]
    pub eval_views: Option<usize>,
    #[arg(long, default_value_t = 1)]
    pub downscale: u32,
    #[command(flatten)]
    pub holdout: HoldoutArgs,
    /// The ablation: march every step in the box (no occupancy grid) and
    /// composite every sample (no early termination, no occlusion skipping).
    #[arg(long)]
    pub uniform: bool,
    /// Where the renders and eval.json go (default: CHECKPOINT/eval_SPLIT).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn eval(args: EvalArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    if args.eval_views == Some(0) {
        anyhow::bail!("--eval-views 0: evaluate at least one view (or leave it out for all)");
    }
    if args.downscale == 0 {
        anyhow::bail!("--downscale 0: expected a factor of at least 1");
    }
    let device = device(backend)?;
    let (mut field, meta) = run::load_field(device.clone(), &args.checkpoint)?;
    if args.uniform {
        field.grid = None;
    }
    let data = args.data.clone().unwrap_or_else(|| PathBuf::from(&meta.run.data));
    let split = run::load_split_opts(&data, args.split, args.holdout.load_options(args.downscale), args.holdout.split()?)?;
    let bg = args
        .background
        .color()
        .context("--background: evaluation needs white or black")?;
    let suffix = if args.uniform { "_uniform" } else { "" };
    let out = args.out.clone().unwrap_or_else(|| args.checkpoint.join(format!("eval_{}{suffix}", args.split.name())));
    let e = run::evaluate_with(&field, &split, args.eval_views, bg, &out, !args.uniform, &mut view_progress("evaluating views"))?;
    let report = serde_json::json!({
        "backend": device.info().backend.to_string(),
        "device": device.info().name,
        "trained_on": meta.run.backend,
        "steps": meta.step,
        "split": args.split.name(),
        "background": args.background.name(),
        "psnr": e.psnr,
        "ssim": e.ssim,
        "per_view_psnr": e.per_view,
        "masked_views": e.masked_views,
        "marching": if args.uniform { "uniform (no occupancy grid, no early stop)" } else { "occupancy grid + early stop" },
        "samples_per_ray": e.samples_per_ray,
        "eval_seconds": e.seconds,
    });
    yamata_nerf::io::write_json(&out.join("eval.json"), &report)?;
    let mut s = String::new();
    outln!(
        s,
        "{} PSNR {:.2} dB, SSIM {:.4} on {} views{} ({} background), {:.1} samples/ray ({}) in {:.1} s; wrote {}",
        args.split.name(),
        e.psnr,
        e.ssim,
        e.per_view.len(),
        if e.masked_views > 0 { format!(", {} of them masked (PSNR over kept pixels)", e.masked_views) } else { String::new() },
        args.background.name(),
        e.samples_per_ray,
        if args.uniform { "uniform marching" } else { "occupancy grid + early stop" },
        e.seconds,
        out.display()
    );
    Ok((s, ExitCode::SUCCESS))
}

#[derive(clap::Args, Clone, Debug)]
pub struct RenderArgs {
    /// The run's output folder (holding checkpoint.json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Frames on a circle around the scene.
    #[arg(long, conflicts_with = "path")]
    pub orbit: Option<usize>,
    /// A camera path: a nerfstudio `camera_path.json` (from the viewer's
    /// render panel), an instant-ngp `base_cam.json` (from its camera path
    /// editor; keyframes in the run's dataset are interpolated as
    /// instant-ngp does), or a dataset folder / transforms.json whose
    /// `test` split gives the cameras. Told apart by their keys.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Dataset folder the orbit is fitted to, whose `scale` / `offset`
    /// place an instant-ngp path, and whose normalisation (for nerfstudio
    /// data) places a nerfstudio path (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// nerfstudio's `dataparser_transforms.json` of the run that made the
    /// camera path: its poses are in nerfstudio's re-oriented, rescaled
    /// world; this maps them back to the transforms.json world.
    #[arg(long)]
    pub dataparser_transforms: Option<PathBuf>,
    /// Frames along an instant-ngp path (default: fps x its
    /// `duration_seconds`, or 1 s when it has none).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Frames per second of the video (default: the nerfstudio path's
    /// `fps`; 60 for instant-ngp paths, as its run.py; 12.5 otherwise).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Image width (default: the path's `render_width`, else the
    /// dataset's); alone, the height keeps the aspect ratio.
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height; alone, the width keeps the aspect ratio.
    #[arg(long)]
    pub height: Option<u32>,
    #[arg(long, default_value = "white")]
    pub background: Background,
    /// Divides the image size (after --width / --height).
    #[arg(long, default_value_t = 1)]
    pub downscale: u32,
    #[arg(long, default_value = "render")]
    pub out: PathBuf,
}

/// The GIF's frame rate for orbits and dataset paths: its old fixed 80 ms
/// a frame.
const DEFAULT_FPS: f64 = 12.5;
/// instant-ngp's `scripts/run.py` defaults: `--video_fps 60`,
/// `--video_n_seconds 1`.
const NGP_FPS: f64 = 60.0;
const NGP_SECONDS: f64 = 1.0;

/// What to render: the cameras, their image size, the video's frame rate
/// and file stem.
struct Plan {
    cameras: Vec<Camera>,
    width: u32,
    height: u32,
    fps: f64,
    stem: String,
}

pub fn render(args: RenderArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    if args.orbit == Some(0) {
        anyhow::bail!("--orbit 0: the orbit needs at least one frame");
    }
    if args.frames == Some(0) {
        anyhow::bail!("--frames 0: a path needs at least one frame");
    }
    if args.downscale == 0 {
        anyhow::bail!("--downscale 0: expected a factor of at least 1");
    }
    if let Some(f) = args.fps {
        if !(f.is_finite() && f > 0.0) {
            anyhow::bail!("--fps {f}: expected a positive frame rate");
        }
    }
    for (flag, v) in [("--width", args.width), ("--height", args.height)] {
        if let Some(v) = v {
            if v == 0 || v > nerfstudio::MAX_SIDE {
                anyhow::bail!("{flag} {v}: expected 1 to {} pixels", nerfstudio::MAX_SIDE);
            }
        }
    }
    // The path file is checked before the device starts and the run loads.
    let kind = match &args.path {
        Some(p) if !p.exists() => anyhow::bail!("--path {}: no such file or folder", p.display()),
        Some(p) if p.is_file() => Some(camera_path::detect(p)?),
        _ => None,
    };
    if args.dataparser_transforms.is_some() && kind != Some(PathKind::Nerfstudio) {
        anyhow::bail!("--dataparser-transforms: only a nerfstudio camera path is in nerfstudio's world");
    }
    if args.frames.is_some() && kind != Some(PathKind::Ngp) {
        anyhow::bail!("--frames: only an instant-ngp keyframe path is sampled (use --orbit N for an orbit; a nerfstudio path has a camera per frame)");
    }
    let device = device(backend)?;
    let (field, meta) = run::load_field(device, &args.checkpoint)?;
    let bg = args.background.color().context("--background: rendering needs white or black")?;
    let data = || args.data.clone().unwrap_or_else(|| PathBuf::from(&meta.run.data));
    let plan = match (&args.path, kind) {
        (Some(p), Some(PathKind::Nerfstudio)) => nerfstudio_plan(&args, p, &data())?,
        (Some(p), Some(PathKind::Ngp)) => {
            let path = ngp::read(p)?;
            // instant-ngp's camera space is the dataset's world through its
            // `scale` and `offset`; the size defaults to its images'.
            let train = run::load_split(&data(), Split::Train, args.downscale)?;
            let (width, height) = size(&args, (train.width, train.height), false)?;
            let fps = args.fps.unwrap_or(NGP_FPS);
            let seconds = if path.duration_seconds > 0.0 { f64::from(path.duration_seconds) } else { NGP_SECONDS };
            let n = args.frames.unwrap_or(((fps * seconds).round() as usize).max(1));
            let cameras = path.cameras(n, width, height, train.scale, train.offset);
            Plan { cameras, width, height, fps, stem: stem(p) }
        }
        (Some(p), _) => {
            let ds = run::load_split(p, Split::Test, args.downscale)?;
            let (width, height) = size(&args, (ds.width, ds.height), false)?;
            let cameras = resized(&ds.cameras, (ds.width, ds.height), (width, height));
            Plan { cameras, width, height, fps: args.fps.unwrap_or(DEFAULT_FPS), stem: "path".into() }
        }
        (None, _) => {
            let train = run::load_split(&data(), Split::Train, args.downscale)?;
            let orbit = run::orbit_cameras(&train, &field.scene, args.orbit.unwrap_or(60));
            let (width, height) = size(&args, (train.width, train.height), false)?;
            let cameras = resized(&orbit, (train.width, train.height), (width, height));
            Plan { cameras, width, height, fps: args.fps.unwrap_or(DEFAULT_FPS), stem: "orbit".into() }
        }
    };
    let Plan { cameras, width: w, height: h, fps, stem } = plan;
    let ffmpeg = video::find_program("ffmpeg", std::env::var_os("PATH").as_deref());
    let spr = run::cameras::render_frames(&field, &cameras, w, h, bg, &args.out, &mut view_progress("rendering frames"))?;
    let made = match video::encode(&args.out, &stem, cameras.len(), fps, w, h, ffmpeg.as_deref())? {
        Video::Mp4(p) => format!("MP4 {} (ffmpeg, {fps} fps)", p.display()),
        Video::Gif { path, ffmpeg_error: None } => format!("GIF {} (ffmpeg is not on the PATH)", path.display()),
        Video::Gif { path, ffmpeg_error: Some(e) } => {
            eprintln!("warning: ffmpeg failed, so no MP4 (the PNG frames are kept): {e}");
            format!("GIF {} (ffmpeg failed)", path.display())
        }
    };
    let mut s = String::new();
    let n = cameras.len();
    outln!(s, "rendered {n} frame{} ({w}x{h}, {spr:.1} samples/ray) into {}; {made}", if n == 1 { "" } else { "s" }, args.out.display());
    Ok((s, ExitCode::SUCCESS))
}

fn nerfstudio_plan(args: &RenderArgs, p: &Path, data: &Path) -> anyhow::Result<Plan> {
    let path = nerfstudio::read(p)?;
    let transform = args.dataparser_transforms.as_deref().map(DataparserTransform::read).transpose()?;
    let (width, height) = size(args, (path.width, path.height), true)?;
    let mut cameras = path.cameras(width, height, transform.as_ref());
    // The path is in the transforms.json's world; nerfstudio data was
    // normalised from there into the trainer's.
    if let Some(n) = run::nerfstudio_frame(data)? {
        for c in &mut cameras {
            c.c2w = n.pose_f32(c.c2w);
        }
    }
    Ok(Plan { cameras, width, height, fps: args.fps.unwrap_or(path.fps), stem: stem(p) })
}

/// The render size: `base` with --width / --height, divided by
/// --downscale when `base` is not already downscaled (a path file's size;
/// a dataset is loaded downscaled).
fn size(args: &RenderArgs, base: (u32, u32), divide_base: bool) -> anyhow::Result<(u32, u32)> {
    let d = args.downscale;
    let given = args.width.is_some() || args.height.is_some();
    let (w, h) = camera_path::resolve_size(base, args.width, args.height);
    let (w, h) = if given || divide_base { (w / d, h / d) } else { (w, h) };
    if w == 0 || h == 0 {
        anyhow::bail!("--downscale {d}: the image would be {w}x{h} pixels");
    }
    Ok((w, h))
}

/// Cameras of a `from` image for a `to` image: the intrinsics scaled per
/// axis, so the field of view stays.
fn resized(cameras: &[Camera], from: (u32, u32), to: (u32, u32)) -> Vec<Camera> {
    let sx = to.0 as f32 / from.0.max(1) as f32;
    let sy = to.1 as f32 / from.1.max(1) as f32;
    cameras.iter().map(|c| Camera { fx: c.fx * sx, cx: c.cx * sx, fy: c.fy * sy, cy: c.cy * sy, ..*c }).collect()
}

/// A path file's video name: its file name without the extension.
fn stem(p: &Path) -> String {
    p.file_stem().map_or_else(|| "path".into(), |s| s.to_string_lossy().into_owned())
}
