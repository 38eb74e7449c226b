//! `yamata`: instant NeRF on every GPU API.

/// Append a line to a command's output (commands return their output, so
/// `main` can write it once and treat a closed pipe, as in `| head`, as done).
macro_rules! outln {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = writeln!($out, $($arg)*);
    }};
}
macro_rules! outp {
    ($out:expr, $($arg:tt)*) => {{
        use std::fmt::Write as _;
        let _ = write!($out, $($arg)*);
    }};
}

mod commands;
mod shared;

use std::io::Write as _;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "yamata", version, about = "Instant neural radiance fields on Vulkan, wgpu, OpenCL and the CPU")]
struct Cli {
    /// Backend for commands that use one device: auto picks the best device
    /// and falls through past backends whose driver is missing.
    #[arg(long, global = true, env = "YAMATA_BACKEND", value_parser = clap::value_parser!(yamata::BackendChoice))]
    backend: Option<yamata::BackendChoice>,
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
    /// Train a radiance field on a dataset, then evaluate it and write metrics and renders.
    Train(commands::train::TrainArgs),
    /// Evaluate a saved run on a split (PSNR, SSIM, renders).
    Eval(commands::render::EvalArgs),
    /// Render a saved run along an orbit or a camera path (PNG frames and a GIF).
    Render(commands::render::RenderArgs),
    /// Export a saved run: a mesh of its density (marching cubes) or the point cloud of its views' surfaces, as PLY.
    Export(commands::export::Args),
    /// Build the built-in scene, train on it for a bounded time, and leave metrics, renders, a plot and a GIF.
    Demo(commands::demo::DemoArgs),
    /// Write a built-in capture (the unbounded scene as instant-ngp, nerfstudio or COLMAP; or the object scene) to a folder.
    Scene(commands::scene::Args),
    /// Measure every backend's speed against its error: kernels, end to end, trade-offs; report.md, report.json, SVGs.
    Bench(commands::bench::Args),
    /// Where a training step's time goes on each backend: kernel by kernel, launches, host reads, fixed cost.
    Profile(commands::profile::Args),
}

fn main() -> ExitCode {
    // Mesa's Vulkan device-select layer prints "XDG_RUNTIME_DIR is invalid"
    // on every start without one (docs/design.md, "Drivers and crates"); it only reorders
    // devices, which `--backend` does for us. Set before any thread exists.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() && std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("YAMATA_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    // Kernel variants are tuned per device and driver on first use (off with
    // YAMATA_AUTOTUNE=off; docs/design.md, "Autotune").
    if let Err(e) = yamata_nerf::model::autotune::enable_from_env() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Devices(a) => commands::devices::run(a, cli.backend),
        Command::Kernels(a) => commands::kernels::run(a),
        Command::Conformance(a) => commands::conformance::run(a, cli.backend),
        Command::Train(a) => commands::train::run(a, cli.backend),
        Command::Eval(a) => commands::render::eval(a, cli.backend),
        Command::Render(a) => commands::render::render(a, cli.backend),
        Command::Export(a) => commands::export::run(a, cli.backend),
        Command::Demo(a) => commands::demo::run(a, cli.backend),
        Command::Scene(a) => commands::scene::run(a),
        Command::Bench(a) => commands::bench::run(a, cli.backend),
        Command::Profile(a) => commands::profile::run(a, cli.backend),
    };
    match result {
        Ok((output, code)) => {
            let mut stdout = std::io::stdout().lock();
            match stdout.write_all(output.as_bytes()).and_then(|()| stdout.flush()) {
                Ok(()) => code,
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => code,
                Err(e) => {
                    eprintln!("error: writing the output: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
