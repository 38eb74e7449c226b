//! What every command that runs a device uses: the device choice, the
//! shared training flags ([`settings`]) and the progress and summary output
//! ([`report`]).

pub mod report;
pub mod settings;

use std::sync::Arc;

pub use report::{summary, Reporter};
pub use settings::{network, parse_split, read_config, HoldoutArgs, SettingsArgs};

/// The device `--backend` (or `YAMATA_BACKEND`) selects; `auto` when unset.
pub fn device(backend: Option<yamata::BackendChoice>) -> anyhow::Result<Arc<dyn yamata::Device>> {
    Ok(yamata::select(backend.unwrap_or(yamata::BackendChoice::Auto))?)
}
