//! Where a device's time goes: a [`Device`] that forwards everything to
//! another one and, on the way, times every command on the device
//! (timestamps, where the device has them) and every submission, read and
//! write on the host. Issue 10's step profile (`yamata profile`, the bench's
//! step section) wraps a trainer's device in one of these and reads
//! [`Profiler::take`] after the steps it wants measured.
//!
//! The figures it gives apart:
//! - per kernel entry (`family::entry`, or `fill` / `copy`): launches and
//!   device nanoseconds, summed;
//! - per submission: host wall time from the call to its return (recording,
//!   the driver's launch overhead, the device work and the wait);
//! - host reads and writes: calls, bytes and wall time.
//!
//! Wall time minus device time is what the host and the driver add around
//! the kernels: the fixed cost a step pays whatever its batch.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Instant;

use crate::{Buffer, Command, Device, DeviceInfo, Kernel, KernelSource, Result, Specialization, SubmitOptions, SubmitReport};

/// One kernel entry's (or fills', or copies') share of what was measured.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CommandTotals {
    pub launches: u64,
    /// Summed device time; `None` when the device has no timestamps.
    pub device_ns: Option<u64>,
}

/// Everything measured since the last [`Profiler::take`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Profile {
    /// Per `family::entry`, `fill` or `copy`.
    pub commands: BTreeMap<String, CommandTotals>,
    pub submissions: u64,
    /// Host wall time inside `submit`, summed.
    pub submit_wall_ns: u64,
    pub reads: u64,
    pub read_bytes: u64,
    pub read_wall_ns: u64,
    pub writes: u64,
    pub write_bytes: u64,
    pub write_wall_ns: u64,
}

impl Profile {
    /// Device time of every command, when every one was timed.
    pub fn device_ns(&self) -> Option<u64> {
        self.commands.values().map(|c| c.device_ns).sum()
    }
    /// Host wall time in submissions, reads and writes.
    pub fn wall_ns(&self) -> u64 {
        self.submit_wall_ns + self.read_wall_ns + self.write_wall_ns
    }
    pub fn launches(&self) -> u64 {
        self.commands.values().map(|c| c.launches).sum()
    }
}

/// A [`Device`] that measures what passes through it (see the module doc).
pub struct Profiler {
    inner: Arc<dyn Device>,
    profile: Mutex<Profile>,
}

impl Profiler {
    pub fn new(inner: Arc<dyn Device>) -> Self {
        Self { inner, profile: Mutex::new(Profile::default()) }
    }

    /// What was measured since the last call, and start again from zero.
    pub fn take(&self) -> Profile {
        std::mem::take(&mut *self.lock())
    }

    fn lock(&self) -> MutexGuard<'_, Profile> {
        // A panic while holding the lock leaves counts, never a broken
        // invariant: keep counting.
        self.profile.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The name a command is profiled under.
fn label(command: &Command<'_>) -> String {
    match command {
        Command::Dispatch { kernel, .. } => kernel.name(),
        Command::Fill { .. } => "fill".to_string(),
        Command::Copy { .. } => "copy".to_string(),
    }
}

fn elapsed_ns(start: Instant) -> u64 {
    u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

impl Device for Profiler {
    fn info(&self) -> &DeviceInfo {
        self.inner.info()
    }
    fn float_atomics(&self) -> crate::FloatAtomics {
        self.inner.float_atomics()
    }
    fn alloc(&self, bytes: u64) -> Result<Buffer> {
        self.inner.alloc(bytes)
    }
    fn write(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        let start = Instant::now();
        let r = self.inner.write(buffer, offset, data);
        let mut p = self.lock();
        p.writes += 1;
        p.write_bytes += data.len() as u64;
        p.write_wall_ns += elapsed_ns(start);
        r
    }
    fn read(&self, buffer: &Buffer, offset: u64, out: &mut [u8]) -> Result<()> {
        let start = Instant::now();
        let r = self.inner.read(buffer, offset, out);
        let mut p = self.lock();
        p.reads += 1;
        p.read_bytes += out.len() as u64;
        p.read_wall_ns += elapsed_ns(start);
        r
    }
    fn kernel(&self, source: &KernelSource, entry: &str, spec: &Specialization) -> Result<Kernel> {
        self.inner.kernel(source, entry, spec)
    }
    fn submit(&self, commands: &[Command<'_>], options: SubmitOptions) -> Result<SubmitReport> {
        let start = Instant::now();
        let report = self.inner.submit(commands, SubmitOptions { timestamps: true })?;
        let wall = elapsed_ns(start);
        let mut p = self.lock();
        if !commands.is_empty() {
            p.submissions += 1;
        }
        p.submit_wall_ns += wall;
        for (i, command) in commands.iter().enumerate() {
            let totals = p.commands.entry(label(command)).or_default();
            totals.launches += 1;
            let ns = report.command_ns.get(i).copied().flatten();
            // One untimed launch makes the entry's device time unknown.
            totals.device_ns = match (totals.launches, totals.device_ns, ns) {
                (1, _, Some(ns)) => Some(ns),
                (_, Some(sum), Some(ns)) => Some(sum + ns),
                _ => None,
            };
        }
        drop(p);
        // The caller gets what it asked for: no timestamps unless asked.
        Ok(if options.timestamps { report } else { SubmitReport::default() })
    }
    fn traffic(&self) -> crate::Traffic {
        self.inner.traffic()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_time_is_unknown_once_a_launch_was_untimed() {
        let mut p = Profile::default();
        p.commands.insert("a::x".into(), CommandTotals { launches: 2, device_ns: Some(30) });
        p.commands.insert("fill".into(), CommandTotals { launches: 1, device_ns: Some(12) });
        assert_eq!(p.device_ns(), Some(42));
        assert_eq!(p.launches(), 3);
        p.commands.insert("copy".into(), CommandTotals { launches: 1, device_ns: None });
        assert_eq!(p.device_ns(), None);
    }
}
