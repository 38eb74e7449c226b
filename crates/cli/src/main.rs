//! `yamata`: instant NeRF on every GPU API.

mod commands;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "yamata", version, about = "Instant neural radiance fields on Vulkan, wgpu, OpenCL and the CPU")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List every backend with its devices and capabilities, or why it is unavailable.
    Devices(commands::devices::Args),
    /// Print what a backend gets for a kernel family: WGSL, SPIR-V or OpenCL C.
    Kernels(commands::kernels::Args),
    /// Run every kernel on every backend against the reference and print one table.
    Conformance(commands::conformance::Args),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("YAMATA_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Devices(a) => commands::devices::run(a),
        Command::Kernels(a) => commands::kernels::run(a),
        Command::Conformance(a) => commands::conformance::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
