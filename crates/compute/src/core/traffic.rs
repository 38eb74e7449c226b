//! What a device has been asked to do, counted at the one place every
//! backend's calls pass through: submissions (each one a wait for the
//! device), the commands in them, and host reads and writes. The trainer's
//! per-step figures come from here (issue 10: fewer launches and host round
//! trips per step), on every backend alike.

use std::sync::atomic::{AtomicU64, Ordering};

/// Counts since the device was made (see [`crate::Device::traffic`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Traffic {
    /// `submit` calls with at least one command: each is a host wait.
    pub submissions: u64,
    pub dispatches: u64,
    pub fills: u64,
    pub copies: u64,
    /// Host reads (each a round trip) and the bytes they moved.
    pub reads: u64,
    pub read_bytes: u64,
    pub writes: u64,
    pub write_bytes: u64,
}

impl Traffic {
    /// Both counts added.
    pub fn plus(&self, o: &Traffic) -> Traffic {
        Traffic {
            submissions: self.submissions + o.submissions,
            dispatches: self.dispatches + o.dispatches,
            fills: self.fills + o.fills,
            copies: self.copies + o.copies,
            reads: self.reads + o.reads,
            read_bytes: self.read_bytes + o.read_bytes,
            writes: self.writes + o.writes,
            write_bytes: self.write_bytes + o.write_bytes,
        }
    }

    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &Traffic) -> Traffic {
        Traffic {
            submissions: self.submissions - earlier.submissions,
            dispatches: self.dispatches - earlier.dispatches,
            fills: self.fills - earlier.fills,
            copies: self.copies - earlier.copies,
            reads: self.reads - earlier.reads,
            read_bytes: self.read_bytes - earlier.read_bytes,
            writes: self.writes - earlier.writes,
            write_bytes: self.write_bytes - earlier.write_bytes,
        }
    }
}

/// The live counters.
#[derive(Debug, Default)]
pub(crate) struct Counters {
    submissions: AtomicU64,
    dispatches: AtomicU64,
    fills: AtomicU64,
    copies: AtomicU64,
    reads: AtomicU64,
    read_bytes: AtomicU64,
    writes: AtomicU64,
    write_bytes: AtomicU64,
}

impl Counters {
    pub(crate) fn submission(&self, commands: &[crate::Command<'_>]) {
        self.submissions.fetch_add(1, Ordering::Relaxed);
        for c in commands {
            let counter = match c {
                crate::Command::Dispatch { .. } => &self.dispatches,
                crate::Command::Fill { .. } => &self.fills,
                crate::Command::Copy { .. } => &self.copies,
            };
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub(crate) fn read(&self, bytes: usize) {
        self.reads.fetch_add(1, Ordering::Relaxed);
        self.read_bytes.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    pub(crate) fn write(&self, bytes: usize) {
        self.writes.fetch_add(1, Ordering::Relaxed);
        self.write_bytes.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    pub(crate) fn get(&self) -> Traffic {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Traffic {
            submissions: g(&self.submissions),
            dispatches: g(&self.dispatches),
            fills: g(&self.fills),
            copies: g(&self.copies),
            reads: g(&self.reads),
            read_bytes: g(&self.read_bytes),
            writes: g(&self.writes),
            write_bytes: g(&self.write_bytes),
        }
    }
}
