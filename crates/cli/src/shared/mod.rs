//! What every command that runs a device uses: the device choice, the
//! shared training flags ([`settings`]) and the progress and summary output
//! ([`report`]).

pub mod report;
pub mod settings;

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

pub use report::{summary, view_progress, Reporter};
pub use settings::{network, parse_split, read_config, HoldoutArgs, SettingsArgs};

/// The device `--backend` (or `YAMATA_BACKEND`) selects; `auto` when unset.
/// With `auto`, a slow choice that a package would fix is said in one line.
pub fn device(backend: Option<yamata::BackendChoice>) -> anyhow::Result<Arc<dyn yamata::Device>> {
    let choice = backend.unwrap_or(yamata::BackendChoice::Auto);
    let device = yamata::select(choice)?;
    if choice == yamata::BackendChoice::Auto {
        if let Some(advice) = yamata::advice(device.as_ref()) {
            eprintln!("note: {advice}");
        }
    }
    Ok(device)
}

/// SIGINT (Ctrl-C) and SIGTERM set the returned flag: a training run
/// finishes its step, saves, and stops with the command that resumes it.
/// A second signal ends the process at once (exit status 130).
pub fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // In this order: the shutdown check sees the flag as the previous
        // signal left it, then the flag is set.
        signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&flag))?;
        signal_hook::flag::register(signal, Arc::clone(&flag))?;
    }
    Ok(flag)
}
