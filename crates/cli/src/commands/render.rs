//! `yamata eval` and `yamata render`: a saved run, re-evaluated or rendered
//! along a camera path.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use yamata_nerf::dataset::{Background, Split};
use yamata_nerf::run;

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
        "marching": if args.uniform { "uniform (no occupancy grid, no early stop)" } else { "occupancy grid + early stop" },
        "samples_per_ray": e.samples_per_ray,
        "eval_seconds": e.seconds,
    });
    yamata_nerf::io::write_json(&out.join("eval.json"), &report)?;
    let mut s = String::new();
    outln!(
        s,
        "{} PSNR {:.2} dB, SSIM {:.4} on {} views ({} background), {:.1} samples/ray ({}) in {:.1} s; wrote {}",
        args.split.name(),
        e.psnr,
        e.ssim,
        e.per_view.len(),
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
    /// A camera path: a dataset folder or transforms.json whose `test`
    /// split (instant-ngp: every 8th frame) gives the cameras; the loader
    /// validates its images too.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Dataset folder the orbit is fitted to (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, default_value = "white")]
    pub background: Background,
    #[arg(long, default_value_t = 1)]
    pub downscale: u32,
    #[arg(long, default_value = "render")]
    pub out: PathBuf,
}

pub fn render(args: RenderArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    if args.orbit == Some(0) {
        anyhow::bail!("--orbit 0: the orbit needs at least one frame");
    }
    if args.downscale == 0 {
        anyhow::bail!("--downscale 0: expected a factor of at least 1");
    }
    let device = device(backend)?;
    let (field, meta) = run::load_field(device, &args.checkpoint)?;
    let bg = args.background.color().context("--background: rendering needs white or black")?;
    let (cameras, w, h) = match (&args.path, args.orbit) {
        (Some(p), _) => {
            let ds = run::load_split(p, Split::Test, args.downscale)?;
            (ds.cameras.clone(), ds.width, ds.height)
        }
        (None, n) => {
            let data = args.data.clone().unwrap_or_else(|| PathBuf::from(&meta.run.data));
            let train = run::load_split(&data, Split::Train, args.downscale)?;
            (run::orbit_cameras(&train, &field.scene, n.unwrap_or(60)), train.width, train.height)
        }
    };
    let spr = run::render_path(&field, &cameras, w, h, bg, &args.out, "orbit.gif")?;
    let mut s = String::new();
    outln!(s, "rendered {} frames ({w}x{h}, {spr:.1} samples/ray) into {}", cameras.len(), args.out.display());
    Ok((s, ExitCode::SUCCESS))
}
