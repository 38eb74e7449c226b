//! `yamata profile`: where a training step's time goes, kernel by kernel,
//! on each backend asked for (issue 10: launches, host round trips and the
//! fixed cost per step). The same measurement is a section of `yamata
//! bench`; this runs it alone, in a minute, for work on one kernel.

use std::path::PathBuf;
use std::process::ExitCode;

use yamata::BackendKind;
use yamata_bench::step_profile::{self, StepPlan};
use yamata_conformance::cases;

#[derive(clap::Args)]
pub struct Args {
    /// Backends to profile, comma-separated (default: every one built in;
    /// `--backend X` alone profiles X).
    #[arg(long, value_delimiter = ',')]
    backends: Vec<BackendKind>,
    /// Dataset to train on (default: the bench's built-in scene, rendered
    /// into OUT/scene).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Warm-up seconds before the measured steps (the occupancy grid and
    /// the ray count settle).
    #[arg(long, default_value_t = StepPlan::FULL.warmup_seconds)]
    warmup_seconds: f64,
    /// Steps measured.
    #[arg(long, default_value_t = StepPlan::FULL.steps)]
    steps: u64,
    /// Output folder (profile.json, and the scene when --data is not given).
    #[arg(long, default_value = "runs/profile")]
    out: PathBuf,
    /// Print JSON instead of the tables.
    #[arg(long)]
    json: bool,
}

pub fn run(mut args: Args, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    if let (true, Some(yamata::BackendChoice::Only(kind))) = (args.backends.is_empty(), backend) {
        args.backends = vec![kind];
    }
    if !(args.warmup_seconds.is_finite() && args.warmup_seconds >= 0.0) {
        anyhow::bail!("--warmup-seconds {}: expected a number of seconds >= 0", args.warmup_seconds);
    }
    if args.steps == 0 {
        anyhow::bail!("--steps 0: expected at least one step to measure");
    }
    let data = match &args.data {
        Some(d) if !d.exists() => anyhow::bail!("--data {}: no such file or folder", d.display()),
        Some(d) => d.clone(),
        None => {
            let dir = args.out.join("scene");
            yamata_bench::write_scene(&dir, false)?;
            dir
        }
    };
    let (devices, unavailable) = cases::open_devices(&args.backends);
    for u in &unavailable {
        eprintln!("profile: {} not profiled: {}", u.backend, u.reason);
    }
    if devices.is_empty() {
        anyhow::bail!("no backend has a device to profile");
    }
    let plan = StepPlan { warmup_seconds: args.warmup_seconds, max_warmup_steps: u64::MAX, steps: args.steps };
    let mut profiles = Vec::new();
    for device in &devices {
        eprintln!("profile: {} ({}): {} s of warm-up, then {} steps", device.info().backend, device.info().name, plan.warmup_seconds, plan.steps);
        profiles.push(step_profile::profile(device, &data, plan)?);
    }
    std::fs::create_dir_all(&args.out).map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let json = args.out.join("profile.json");
    yamata_nerf::io::write_json(&json, &profiles).map_err(|e| anyhow::anyhow!("{}: {e}", json.display()))?;
    let mut out = String::new();
    if args.json {
        outln!(out, "{}", serde_json::to_string_pretty(&profiles)?);
    } else {
        outln!(out, "{}", step_profile::markdown(&profiles));
        outln!(out, "json      {}", json.display());
    }
    Ok((out, ExitCode::SUCCESS))
}
