//! `yamata bench`: every backend's speed against its error in one report
//! (`OUT/report.md`, `OUT/report.json`, SVG plots), measured in this run.
//! The command reads its `report.json` back and fails when the report is
//! incomplete: a backend missing from a section (in CI every backend is
//! required), a kernel that did not run or broke its error bound.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use yamata::BackendKind;
use yamata_bench::report::{Report, Unavailable};
use yamata_bench::BenchOptions;
use yamata_conformance::cases;

#[derive(clap::Args)]
pub struct Args {
    /// Backends to measure, comma-separated (default: every one built in;
    /// `--backend X` alone measures X).
    #[arg(long, value_delimiter = ',')]
    backends: Vec<BackendKind>,
    /// Dataset for the training sections (default: the built-in scene,
    /// rendered into OUT/scene).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Training seconds per backend end to end; each trade-off run gets a
    /// fifth (at least 10 s) [default: 300, or 3 with --quick].
    #[arg(long)]
    seconds: Option<f64>,
    /// Small sizes everywhere: the whole report in about 3 minutes on a
    /// 2-core CPU machine (CI runs this).
    #[arg(long)]
    quick: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/bench")]
    out: PathBuf,
}

/// A bar on a terminal; off one, a log line at each new stage and every 10 s.
struct Bar {
    bar: Option<ProgressBar>,
    started: Instant,
    last_log: Instant,
    last_stage: String,
}

impl Bar {
    fn new() -> Self {
        Self { bar: crate::shared::report::progress_bar(), started: Instant::now(), last_log: Instant::now(), last_stage: String::new() }
    }

    fn update(&mut self, stage: &str, fraction: f64) {
        match &self.bar {
            Some(b) => {
                b.set_position((fraction * 1000.0) as u64);
                b.set_message(stage.to_string());
            }
            None if stage != self.last_stage || self.last_log.elapsed() >= Duration::from_secs(10) => {
                eprintln!("[{:>6.1} s {:>3.0}%] {stage}", self.started.elapsed().as_secs_f64(), 100.0 * fraction);
                self.last_log = Instant::now();
                self.last_stage = stage.to_string();
            }
            None => {}
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

pub fn run(mut args: Args, backend: Option<yamata::BackendChoice>) -> anyhow::Result<(String, ExitCode)> {
    if let (true, Some(yamata::BackendChoice::Only(kind))) = (args.backends.is_empty(), backend) {
        args.backends = vec![kind];
    }
    let seconds = args.seconds.unwrap_or(if args.quick { 3.0 } else { 300.0 });
    if !(seconds.is_finite() && seconds > 0.0) {
        anyhow::bail!("--seconds {seconds}: expected a number of seconds > 0");
    }
    if let Some(d) = &args.data {
        if !d.exists() {
            anyhow::bail!("--data {}: no such file or folder", d.display());
        }
    }
    let (devices, unavailable) = cases::open_devices(&args.backends);
    let required: Vec<String> =
        unavailable.iter().filter(|u| u.required).map(|u| format!("{}: {} (CI requires every backend)", u.backend, u.reason)).collect();
    for u in &unavailable {
        eprintln!("bench: {} not measured: {}", u.backend, u.reason);
    }
    if devices.is_empty() {
        anyhow::bail!("no backend has a device to measure");
    }
    let options = BenchOptions {
        seconds,
        quick: args.quick,
        data: args.data.clone(),
        out: args.out.clone(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let unavailable = unavailable.into_iter().map(|u| Unavailable { backend: u.backend, reason: u.reason }).collect();
    let mut bar = Bar::new();
    let written = yamata_bench::run(&devices, unavailable, &options, &mut |stage, f| bar.update(stage, f));
    bar.finish();
    written?;
    // What CI checks: the file parses and is complete.
    let report = Report::read(&args.out.join("report.json"))?;
    let mut missing = report.missing();
    missing.extend(required);
    let mut out = String::new();
    outln!(out, "report    {}", args.out.join("report.md").display());
    outln!(out, "json      {}", args.out.join("report.json").display());
    outln!(out, "plots     {}", args.out.join("*.svg").display());
    outln!(out, "{} kernel rows, {} backends end to end, {:.0} s", report.kernels.len(), report.end_to_end.len(), report.seconds);
    if missing.is_empty() {
        return Ok((out, ExitCode::SUCCESS));
    }
    outln!(out, "incomplete report:");
    for m in &missing {
        outln!(out, "  {m}");
    }
    Ok((out, ExitCode::FAILURE))
}
