use std::process::ExitCode;

use yamata::BackendKind;

#[derive(clap::Args)]
pub struct Args {
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Only these backends (repeatable; default: every backend).
    #[arg(long = "backend", value_parser = clap::value_parser!(BackendKind))]
    backends: Vec<BackendKind>,
    /// Only cases whose name contains this.
    #[arg(long)]
    filter: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let report = yamata_conformance::cases::run_all(&args.backends, args.filter.as_deref());
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    Ok(if report.passed() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
