//! `yamata scene`: writes a built-in capture to a folder, for trying the
//! loaders without a download. `--kind unbounded` is the unbounded capture
//! of `nerf::scene::capture` (objects on a ground under a sky dome, a band
//! of inward-looking cameras) as instant-ngp, nerfstudio or a COLMAP model
//! (text or binary), optionally through lens distortion; `--kind object`
//! is the demo's NeRF-synthetic scene.

use std::path::PathBuf;
use std::process::ExitCode;

use yamata_nerf::scene::capture::{add_passers_by, render_capture, write_capture, CaptureFormat, CaptureLens, CaptureOptions};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// The demo's object scene, NeRF-synthetic layout, transparent background.
    Object,
    /// Objects on a ground under a sky dome, every pixel opaque.
    Unbounded,
}

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Which scene.
    #[arg(long, value_enum, default_value = "unbounded")]
    pub kind: Kind,
    /// The unbounded capture's format: ngp, nerfstudio, colmap-text or colmap-binary.
    #[arg(long, default_value = "colmap-binary")]
    pub format: CaptureFormat,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Image width and height.
    #[arg(long, num_args = 2, value_names = ["W", "H"], default_values_t = [64, 48])]
    pub size: Vec<u32>,
    /// Views (unbounded: a multiple of 8; object: training views).
    #[arg(long, default_value_t = 32)]
    pub views: usize,
    /// Render the unbounded capture through OpenCV radial-tangential distortion.
    #[arg(long, conflicts_with = "fisheye")]
    pub distorted: bool,
    /// Render the unbounded capture through a 120 degree fisheye (OpenCV's
    /// fisheye model: COLMAP's OPENCV_FISHEYE camera).
    #[arg(long)]
    pub fisheye: bool,
    /// Paint a passer-by (a block of garbage) into every training view of
    /// the unbounded capture and, for ngp and nerfstudio, write masks
    /// (`mask_path`) that exclude it.
    #[arg(long)]
    pub passers_by: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: Args) -> anyhow::Result<(String, ExitCode)> {
    let (width, height) = match args.size[..] {
        [w, h] if (8..=4096).contains(&w) && (8..=4096).contains(&h) => (w, h),
        _ => anyhow::bail!("--size {:?}: expected two sides of 8 to 4096 pixels", args.size),
    };
    match args.kind {
        Kind::Object => {
            let opts = SceneOptions { width, height, n_train: args.views, seed: args.seed, ..SceneOptions::default() };
            write_nerf_synthetic(&args.out, opts)?;
            Ok((format!("wrote the object scene (NeRF-synthetic, {width}x{height}, {} training views) to {}\n", args.views, args.out.display()), ExitCode::SUCCESS))
        }
        Kind::Unbounded => {
            let lens = match (args.distorted, args.fisheye) {
                (_, true) => CaptureLens::Fisheye,
                (true, false) => CaptureLens::Distorted,
                (false, false) => CaptureLens::Pinhole,
            };
            let opts = CaptureOptions { width, height, n_views: args.views, seed: args.seed, lens, ..CaptureOptions::default() };
            let mut capture = render_capture(&opts)?;
            if args.passers_by {
                add_passers_by(&mut capture, args.seed);
            }
            write_capture(&args.out, &capture, args.format)?;
            Ok((
                format!(
                    "wrote the unbounded capture ({}, {width}x{height}, {} views, {} sparse points{}{}) to {}\n",
                    args.format.name(),
                    args.views,
                    capture.points.len(),
                    match lens {
                        CaptureLens::Pinhole => "",
                        CaptureLens::Distorted => ", distorted",
                        CaptureLens::Fisheye => ", fisheye",
                    },
                    match (args.passers_by, args.format) {
                        (false, _) => "",
                        (true, CaptureFormat::Ngp | CaptureFormat::Nerfstudio) => ", passers-by masked",
                        (true, _) => ", passers-by (COLMAP has no masks)",
                    },
                    args.out.display()
                ),
                ExitCode::SUCCESS,
            ))
        }
    }
}
