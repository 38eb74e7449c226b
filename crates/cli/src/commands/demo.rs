//! `yamata demo`: the README's main command. Renders the built-in scene
//! (an analytic ray tracer, `nerf::scene`) into NeRF-synthetic format,
//! trains on it for a bounded time on the best available backend, and
//! leaves metrics, test renders, the PSNR-vs-seconds plot and an orbit GIF.

use std::path::PathBuf;
use std::process::ExitCode;

use yamata_nerf::dataset::Split;
use yamata_nerf::job::{self, Budget, TrainJob};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

use super::train::{device, network, summary, Reporter, SettingsArgs};

#[derive(clap::Args, Clone, Debug)]
pub struct DemoArgs {
    /// Output folder (the scene goes to OUT/scene).
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Training seconds (wall clock, evaluation excluded).
    #[arg(long, default_value_t = 300.0)]
    pub max_seconds: f64,
    /// Image side of the built-in scene.
    #[arg(long, default_value_t = 200)]
    pub size: u32,
    /// Training views of the built-in scene.
    #[arg(long, default_value_t = 60)]
    pub views: usize,
    /// Orbit frames of the GIF.
    #[arg(long, default_value_t = 36)]
    pub orbit: usize,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

pub fn run(args: DemoArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    let device = device(backend)?;
    let info = device.info().clone();
    let scene = args.out.join("scene");
    let opts = SceneOptions { width: args.size, height: args.size, n_train: args.views, ..SceneOptions::default() };
    eprintln!("rendering the built-in scene ({0}x{0}, {1} training views) into {2}", args.size, args.views, scene.display());
    write_nerf_synthetic(&scene, opts)?;
    let job = TrainJob {
        data: scene.clone(),
        out: args.out.clone(),
        budget: Budget::Seconds(args.max_seconds),
        settings: args.settings.settings(None)?,
        network: Some(network(None, 1.0, args.settings.log2_hashmap_size)?),
        downscale: args.settings.downscale,
        eval_split: args.settings.split,
        eval_background: args.settings.eval_background,
        eval_views: args.settings.eval_views,
        checkpoint_every: args.settings.checkpoint_every,
        curve_points: args.settings.curve_points,
        curve_rays: args.settings.curve_rays,
        resume: false,
        backend: info.backend.to_string(),
        device: info.name.clone(),
    };
    eprintln!("training on {} ({}) for {} s", info.backend, info.name, args.max_seconds);
    let mut reporter = Reporter::new();
    let metrics = job::train(device.clone(), &job, &mut |p| reporter.update(p))?;
    reporter.finish();
    let (field, _) = job::load_field(device, &args.out)?;
    let train = job::load_split(&scene, Split::Train, args.settings.downscale)?;
    let cameras = job::orbit_cameras(&train, &field.scene, args.orbit);
    let bg = args.settings.eval_background.color().unwrap_or([1.0; 3]);
    job::render_path(&field, &cameras, train.width, train.height, bg, &args.out.join("orbit"), "orbit.gif")?;
    let mut out = String::new();
    summary(&mut out, &metrics, &args.out);
    outln!(out, "metrics   {}", args.out.join("metrics.json").display());
    outln!(out, "plot      {}", args.out.join("psnr.svg").display());
    outln!(out, "renders   {}", args.out.join("test").display());
    outln!(out, "orbit     {}", args.out.join("orbit/orbit.gif").display());
    Ok((out, ExitCode::SUCCESS))
}
