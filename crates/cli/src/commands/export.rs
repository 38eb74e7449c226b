//! `yamata export mesh` and `yamata export points`: a saved run as a
//! triangle mesh (marching cubes over its density) or as the point cloud of
//! its views' expected surface points, in PLY (or OBJ), in the world
//! coordinates its dataset's cameras use.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use yamata_nerf::dataset::Split;
use yamata_nerf::export::{self, ply, MeshOptions, PointOptions};
use yamata_nerf::run;

use crate::shared::{device, parse_split, view_progress, HoldoutArgs};

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Clone, Debug)]
pub enum What {
    /// A triangle mesh of the density field (marching cubes), with vertex colours.
    Mesh(MeshArgs),
    /// The expected surface point of every pixel of a split's views, with colours.
    Points(PointsArgs),
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Ply,
    Obj,
}

/// Whose coordinates the file is in.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame {
    /// The dataset's own: COLMAP's world for a COLMAP capture, a
    /// nerfstudio transforms.json's own (where its poses and
    /// sparse_pc.ply are) for nerfstudio data (their normalisation
    /// undone), the poses' world for other transforms.json data.
    Data,
    /// The trainer's (COLMAP captures centred, levelled, scaled).
    Trainer,
}

/// The normalisation to undo for `frame`, if the run's data had one.
fn source_frame(frame: Frame, data: &Path) -> anyhow::Result<Option<yamata_nerf::dataset::colmap::Normalisation>> {
    Ok(match frame {
        Frame::Trainer => None,
        Frame::Data => run::source_frame(data)?,
    })
}

#[derive(clap::Args, Clone, Debug)]
pub struct MeshArgs {
    /// The run's output folder (holding checkpoint.json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Lattice points per axis over the scene box.
    #[arg(long, default_value_t = MeshOptions::default().res)]
    pub res: u32,
    /// The surface's density, in 1 / world units (instant-ngp's default).
    #[arg(long, default_value_t = MeshOptions::default().threshold)]
    pub threshold: f32,
    /// File format (default: from the extension of --out, else PLY).
    #[arg(long, value_enum)]
    pub format: Option<MeshFormat>,
    #[arg(long, default_value = "mesh.ply")]
    pub out: PathBuf,
    /// Also a PNG of the mesh (a z-buffered rasterisation, lit from the
    /// camera) seen from the orbit `yamata render` starts at: a look
    /// without a mesh viewer.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// The preview's width in pixels (the height keeps the views' aspect).
    #[arg(long, default_value_t = 512)]
    pub preview_width: u32,
    /// Dataset folder the preview's camera is fitted to, and whose
    /// coordinates --frame data means (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "data")]
    pub frame: Frame,
}

#[derive(clap::Args, Clone, Debug)]
pub struct PointsArgs {
    /// The run's output folder (holding checkpoint.json).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Dataset folder (default: the one the run trained on).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Whose pixels become points.
    #[arg(long, default_value = "train", value_parser = parse_split)]
    pub split: Split,
    #[command(flatten)]
    pub holdout: HoldoutArgs,
    /// Render the views at 1 / N of their size (N^2 times fewer points).
    #[arg(long, default_value_t = PointOptions::default().downscale)]
    pub downscale: u32,
    /// Pixels less opaque than this (background) give no point.
    #[arg(long, default_value_t = PointOptions::default().min_opacity)]
    pub min_opacity: f32,
    #[arg(long, default_value = "points.ply")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "data")]
    pub frame: Frame,
}

pub fn run(args: Args, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    match args.what {
        What::Mesh(a) => mesh(a, backend),
        What::Points(a) => points(a, backend),
    }
}

fn format_of(args: &MeshArgs) -> MeshFormat {
    args.format.unwrap_or(match args.out.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("obj") => MeshFormat::Obj,
        _ => MeshFormat::Ply,
    })
}

fn check_out(out: &Path) -> anyhow::Result<()> {
    if out.is_dir() {
        anyhow::bail!("{}: --out is a folder; give the file to write", out.display());
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", parent.display()))?;
    }
    Ok(())
}

fn mesh(args: MeshArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    let opts = MeshOptions { res: args.res, threshold: args.threshold };
    opts.validate()?;
    if !(16..=8192).contains(&args.preview_width) {
        anyhow::bail!("--preview-width {}: expected 16 to 8192 pixels", args.preview_width);
    }
    check_out(&args.out)?;
    let device = device(backend)?;
    let started = std::time::Instant::now();
    let (field, meta) = run::load_field(device.clone(), &args.checkpoint)?;
    // The lattice in tenths, so a log gets ten lines, a terminal a bar.
    let mut bar = view_progress("evaluating the density lattice (tenths)");
    let mut last = usize::MAX;
    let e = export::field_mesh(&field, opts, &mut |done, total| {
        let tenth = (10 * done / total.max(1)) as usize;
        if tenth != last {
            last = tenth;
            bar(tenth, 10);
        }
    })?;
    let data = args.data.clone().unwrap_or_else(|| PathBuf::from(&meta.run.data));
    let mut preview_line = String::new();
    if let Some(png) = &args.preview {
        let train = run::load_split(&data, Split::Train, 1)?;
        // The second of 8 orbit frames: the first looks along an axis.
        let cameras = run::orbit_cameras(&train, &field.scene, 8);
        let camera = cameras.get(1).context("the orbit has no camera")?;
        let scale = args.preview_width as f32 / train.width as f32;
        let (w, h) = (args.preview_width, ((train.height as f32 * scale).round() as u32).max(1));
        let rgb = export::preview::render(&e.mesh, &run::scaled_camera(camera, scale), w, h, [1.0; 3]);
        yamata_nerf::eval::save_png(png, w, h, &rgb)?;
        preview_line = format!("wrote {} ({w}x{h}, the mesh from an orbit camera)", png.display());
    }
    let mut mesh = e.mesh;
    let frame = source_frame(args.frame, &data)?;
    if let Some(n) = &frame {
        export::mesh_to_source(&mut mesh, n);
    }
    let comment = format!(
        "yamata export mesh: {} at step {}, res {}, threshold {}, {} coordinates",
        args.checkpoint.display(),
        meta.step,
        opts.res,
        opts.threshold,
        match (args.frame, frame.is_some()) {
            (Frame::Trainer, _) => "trainer",
            (Frame::Data, true) => "dataset (normalisation undone)",
            (Frame::Data, false) => "dataset",
        }
    );
    let format = format_of(&args);
    let bytes = match format {
        MeshFormat::Ply => ply::mesh_ply(&mesh, &comment),
        MeshFormat::Obj => ply::mesh_obj(&mesh, &comment),
    };
    ply::save(&args.out, &bytes)?;
    let mut s = String::new();
    if !preview_line.is_empty() {
        outln!(s, "{preview_line}");
    }
    outln!(
        s,
        "wrote {} ({:?}): {} vertices, {} triangles from a {}^3 lattice (voxel {:.4} world units), {} network evaluations on {} in {:.1} s",
        args.out.display(),
        format,
        mesh.positions.len(),
        mesh.triangles.len(),
        opts.res,
        e.voxel[0],
        e.evaluations,
        device.info().backend,
        started.elapsed().as_secs_f64()
    );
    if mesh.triangles.is_empty() {
        outln!(s, "warning: no surface at density {}: try a lower --threshold", opts.threshold);
    }
    Ok((s, ExitCode::SUCCESS))
}

fn points(args: PointsArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    let opts = PointOptions { downscale: args.downscale, min_opacity: args.min_opacity };
    if opts.downscale == 0 {
        anyhow::bail!("--downscale 0: expected a factor of at least 1");
    }
    check_out(&args.out)?;
    let device = device(backend)?;
    let started = std::time::Instant::now();
    let (field, meta) = run::load_field(device.clone(), &args.checkpoint)?;
    let data = args.data.clone().unwrap_or_else(|| PathBuf::from(&meta.run.data));
    let views = run::load_split_opts(&data, args.split, args.holdout.load_options(1), args.holdout.split()?)?;
    let (mut cloud, empty) = export::surface_points(&field, &views, opts, &mut view_progress("rendering views"))?;
    if let Some(n) = source_frame(args.frame, &data)? {
        export::points_to_source(&mut cloud, &n);
    }
    let comment = format!("yamata export points: {} at step {}, {} split", args.checkpoint.display(), meta.step, args.split.name());
    ply::save(&args.out, &ply::points_ply(&cloud, &comment))?;
    let mut s = String::new();
    outln!(
        s,
        "wrote {}: {} points from {} {} views at 1/{} size ({} background pixels left out) on {} in {:.1} s",
        args.out.display(),
        cloud.positions.len(),
        views.cameras.len(),
        args.split.name(),
        opts.downscale,
        empty,
        device.info().backend,
        started.elapsed().as_secs_f64()
    );
    Ok((s, ExitCode::SUCCESS))
}
