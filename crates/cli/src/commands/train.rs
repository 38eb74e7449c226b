//! `yamata train`: train a radiance field on a dataset, then evaluate it.

use std::path::PathBuf;
use std::process::ExitCode;

use yamata_nerf::dataset::Split;
use yamata_nerf::run::{self, Budget};
use yamata_nerf::train::MachineDefaults;

use yamata_nerf::checkpoint;

use crate::shared::{device, network, read_config, stop_on_signals, summary, Reporter, SettingsArgs};

#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// Dataset folder: NeRF-synthetic (transforms_train.json), instant-ngp
    /// or nerfstudio (transforms.json), or a COLMAP capture (sparse/0).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: checkpoint, metrics.json, renders, plot.
    #[arg(long, default_value = "runs/latest")]
    pub out: PathBuf,
    /// Wall-clock training budget in seconds (evaluation excluded).
    #[arg(long, conflicts_with = "steps")]
    pub max_seconds: Option<f64>,
    /// Training steps instead of a time budget.
    #[arg(long)]
    pub steps: Option<u64>,
    /// instant-ngp-style JSON: "encoding", "network", "dir_encoding",
    /// "rgb_network", and optionally "loss" and "optimizer" (any other key
    /// is an error naming the file and the field's path).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue the run saved in --out with its saved settings and
    /// network (the flags above are then ignored); the budget counts the
    /// whole run, the part before the checkpoint included.
    #[arg(long, conflicts_with = "overwrite")]
    pub resume: bool,
    /// Start over in an --out that already holds a run (its checkpoint is
    /// removed before the first step).
    #[arg(long)]
    pub overwrite: bool,
    #[command(flatten)]
    pub settings: SettingsArgs,
}

pub fn run(args: TrainArgs, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    let manifest = checkpoint::json_path(&args.out);
    if !args.resume && !args.overwrite && manifest.is_file() {
        anyhow::bail!(
            "{}: --out already holds a run; pass --resume to continue it or --overwrite to start over",
            manifest.display()
        );
    }
    let budget = match (args.steps, args.max_seconds) {
        (Some(n), _) => Budget::Steps(n),
        (None, Some(s)) => Budget::Seconds(s),
        (None, None) => Budget::Seconds(300.0),
    };
    budget.validate()?;
    let device = device(backend)?;
    let info = device.info().clone();
    let machine = MachineDefaults::for_device(&info);
    let config = read_config(args.config.as_ref())?;
    let train = run::load_split_opts(&args.data, Split::Train, args.settings.holdout.load_options(args.settings.downscale), args.settings.holdout.split()?)?;
    let network = network(config.as_ref(), f64::from(train.aabb_scale), &args.settings, &machine)?;
    let mut job = args.settings.job(&args.data, &args.out, budget, config.as_ref(), network, &info)?;
    job.resume = args.resume;
    if !args.resume {
        let (background, why) = args.settings.background.resolve(&train);
        job.settings.background = background;
        eprintln!("{why}");
    }
    job.validate()?;
    job.stop = Some(stop_on_signals()?);
    eprintln!(
        "dataset: {} training images of {}x{}, aabb_scale {}",
        train.images.len(),
        train.width,
        train.height,
        train.aabb_scale
    );
    if let Some((_, line)) = run::normalisation(&args.data)? {
        eprintln!("{line}");
    }
    eprintln!("{}", job.settings.march_plan(&train).describe());
    if let (false, Some(n)) = (args.resume, &job.network) {
        eprintln!("hash grid: {}", n.encoding.describe());
    }
    drop(train);
    eprintln!("training on {} ({}) into {}", info.backend, info.name, args.out.display());
    let mut reporter = Reporter::new();
    let metrics = run::train(device, &job, &mut |p| reporter.update(p))?;
    reporter.finish();
    let mut out = String::new();
    summary(&mut out, &metrics, &args.out);
    Ok((out, ExitCode::SUCCESS))
}
