use std::process::ExitCode;

use yamata::BackendChoice;
use yamata_conformance::cases;

#[derive(clap::Args)]
pub struct Args {
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Only cases whose name contains this.
    #[arg(long)]
    filter: Option<String>,
}

/// Without `--backend` (or `YAMATA_BACKEND`), every backend; with it, the
/// one device that choice selects (`auto`: the best available). In CI a
/// backend missing from this machine fails the run either way (a
/// `YAMATA_BACKEND` left in CI's environment must not shrink the gate).
pub fn run(args: Args, backend: Option<BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    // Every kernel variant is a row of its own, named; nothing is tuned.
    yamata_nerf::model::autotune::set_enabled(false);
    let mut out = String::new();
    let report = match backend {
        None => cases::run_all(&[], args.filter.as_deref()),
        Some(choice) => {
            let device = yamata::select(choice)?;
            let missing = if yamata::ci::is_ci() { cases::open_devices(&[]).1 } else { Vec::new() };
            cases::run_on(&[device], missing, args.filter.as_deref())
        }
    };
    if args.json {
        outln!(out, "{}", serde_json::to_string_pretty(&report)?);
    } else {
        outp!(out, "{}", report.table());
    }
    Ok((out, if report.passed() { ExitCode::SUCCESS } else { ExitCode::FAILURE }))
}
