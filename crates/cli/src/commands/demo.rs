//! `yamata demo`: the README's main command. Renders the built-in scene
//! (an analytic ray tracer, `nerf::scene`) into NeRF-synthetic format,
//! trains on it for a bounded time on the best available backend, and
//! leaves metrics, test renders, the PSNR-vs-seconds plot and an orbit GIF.

use std::path::PathBuf;
use std::process::ExitCode;

use yamata_nerf::dataset::Split;
use yamata_nerf::run::{self, Budget};
use yamata_nerf::scene::{write_nerf_synthetic, SceneOptions};

use yamata_nerf::train::MachineDefaults;

use crate::shared::{device, network, stop_on_signals, summary, Reporter, SettingsArgs};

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
    #[arg(long, default_value_t = 24)]
    pub orbit: usize,
    /// Orbit frame size relative to the training images.
    #[arg(long, default_value_t = 0.5)]
    pub orbit_scale: f32,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

pub fn run(args: DemoArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    // Checked before anything runs: the orbit comes after minutes of training.
    if args.orbit == 0 {
        anyhow::bail!("--orbit 0: the orbit needs at least one frame");
    }
    if !(args.orbit_scale.is_finite() && args.orbit_scale > 0.0) {
        anyhow::bail!("--orbit-scale {}: expected a positive factor", args.orbit_scale);
    }
    if !(8..=4096).contains(&args.size) {
        anyhow::bail!("--size {}: expected 8 to 4096 pixels", args.size);
    }
    if args.views < 2 {
        anyhow::bail!("--views {}: expected at least 2 training views", args.views);
    }
    let device = device(backend)?;
    let info = device.info().clone();
    let machine = MachineDefaults::for_device(&info);
    let scene = args.out.join("scene");
    let opts = SceneOptions { width: args.size, height: args.size, n_train: args.views, ..SceneOptions::default() };
    let network = network(None, 1.0, &args.settings, &machine)?;
    let mut job = args.settings.job(&scene, &args.out, Budget::Seconds(args.max_seconds), None, network, &info)?;
    job.validate()?;
    job.stop = Some(stop_on_signals()?);
    eprintln!("rendering the built-in scene ({0}x{0}, {1} training views) into {2}", args.size, args.views, scene.display());
    write_nerf_synthetic(&scene, opts)?;
    let (background, why) = args.settings.background.resolve(&run::load_split(&scene, Split::Train, args.settings.downscale)?);
    job.settings.background = background;
    eprintln!("{why}");
    eprintln!("training on {} ({}) for {} s", info.backend, info.name, args.max_seconds);
    let mut reporter = Reporter::new();
    let metrics = run::train(device.clone(), &job, &mut |p| reporter.update(p))?;
    reporter.finish();
    eprintln!("evaluated {} test views: {:.2} dB", metrics.eval_views, metrics.psnr);
    let (field, _) = run::load_field(device, &args.out)?;
    let train = run::load_split(&scene, Split::Train, args.settings.downscale)?;
    let s = args.orbit_scale.clamp(0.05, 4.0);
    let cameras: Vec<_> = run::orbit_cameras(&train, &field.scene, args.orbit).iter().map(|c| run::scaled_camera(c, s)).collect();
    let (w, h) = (((train.width as f32 * s).round() as u32).max(1), ((train.height as f32 * s).round() as u32).max(1));
    let bg = args.settings.eval_background.color().unwrap_or([1.0; 3]);
    eprintln!("rendering a {}-frame orbit ({w}x{h})", cameras.len());
    run::render_path(&field, &cameras, w, h, bg, &args.out.join("orbit"), "orbit.gif")?;
    let mut out = String::new();
    summary(&mut out, &metrics, &args.out);
    outln!(out, "metrics   {}", args.out.join("metrics.json").display());
    outln!(out, "plot      {}", args.out.join("psnr.svg").display());
    outln!(out, "renders   {}", args.out.join("test").display());
    outln!(out, "orbit     {}", args.out.join("orbit/orbit.gif").display());
    Ok((out, ExitCode::SUCCESS))
}
