//! Assembling a [`SubmitReport`] from what the backend measured.

use crate::{BackendKind, Error, Result, SubmitOptions, SubmitReport};

/// The report of a submission of `commands` commands: nothing when
/// timestamps were not asked for; one `None` per command when asked but the
/// device has none (`measured` false); otherwise the backend's one entry per
/// command, which the hal contract promises and this checks.
pub(crate) fn report(
    options: SubmitOptions,
    measured: bool,
    commands: usize,
    times: Vec<Option<u64>>,
    backend: BackendKind,
) -> Result<SubmitReport> {
    let command_ns = match (options.timestamps, measured) {
        (false, _) => Vec::new(),
        (true, false) => vec![None; commands],
        (true, true) if times.len() == commands => times,
        (true, true) => {
            return Err(Error::Driver {
                backend,
                message: format!("{} timestamps for {commands} commands", times.len()),
            })
        }
    };
    Ok(SubmitReport { command_ns })
}
