//! Host-memory buffers and the per-dispatch views of them.

use std::sync::{Mutex, MutexGuard, PoisonError};

use yamata_compute::{Error, Result};

/// A cpu device buffer: host memory kept as 32-bit words, so every view of it
/// as `f32`, `u32` or a struct of 4-byte fields is aligned.
#[derive(Debug)]
pub struct HostBuffer {
    words: Mutex<Vec<u32>>,
}

/// Buffers at least this large are checked against [`available_bytes`].
const CHECKED_BYTES: u64 = 64 << 20;

/// What the host can still give without the OOM killer: Linux's
/// `MemAvailable`, and the cgroup's `memory.max - memory.current` when the
/// process runs under a limit (a container). `None` where neither is known.
pub(crate) fn available_bytes() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        s.lines()
            .find_map(|l| l.strip_prefix("MemAvailable:"))
            .and_then(|v| v.trim().strip_suffix("kB"))
            .and_then(|kb| kb.trim().parse::<u64>().ok())
            .map(|kb| kb.saturating_mul(1024))
    });
    let read = |f: &str| std::fs::read_to_string(format!("/sys/fs/cgroup/{f}")).ok()?.trim().parse::<u64>().ok();
    // `memory.max` is "max" (no limit) or a byte count.
    let cgroup = read("memory.max").zip(read("memory.current")).map(|(max, used)| max.saturating_sub(used));
    match (meminfo, cgroup) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

impl HostBuffer {
    /// `words` zeroed words, or `None` if the host cannot provide them.
    pub(crate) fn zeroed(words: usize) -> Option<Self> {
        // Linux overcommits: `try_reserve` succeeds for far more than the
        // machine has, and zeroing the pages then ends in the OOM killer.
        // A large buffer is checked against what the host can still give.
        let bytes = (words as u64).saturating_mul(4);
        if bytes >= CHECKED_BYTES && available_bytes().is_some_and(|free| bytes > free) {
            return None;
        }
        let mut v = Vec::new();
        v.try_reserve_exact(words).ok()?;
        v.resize(words, 0);
        Some(Self {
            words: Mutex::new(v),
        })
    }

    /// The words. A panic elsewhere while holding the lock cannot leave
    /// plain words in a state worse than "some were written", so a poisoned
    /// lock is simply taken over.
    pub(crate) fn lock(&self) -> MutexGuard<'_, Vec<u32>> {
        self.words.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Address, for locking several buffers in one global order (no deadlock
    /// between submissions on different threads) and for identity.
    pub(crate) fn address(&self) -> usize {
        self as *const Self as usize
    }
}

/// Lock `a` and `b` (distinct buffers) in address order; the guards come back
/// in argument order.
pub(crate) fn lock_pair<'a>(
    a: &'a HostBuffer,
    b: &'a HostBuffer,
) -> (MutexGuard<'a, Vec<u32>>, MutexGuard<'a, Vec<u32>>) {
    if a.address() < b.address() {
        let ga = a.lock();
        (ga, b.lock())
    } else {
        let gb = b.lock();
        (a.lock(), gb)
    }
}

/// `words[offset/4 .. (offset+size)/4]`, for a range already checked against
/// the buffer's size (still never a panic if it were not).
pub(crate) fn word_range(words: &[u32], offset: u64, size: u64) -> Result<std::ops::Range<usize>> {
    let start = usize::try_from(offset / 4).ok();
    let end = usize::try_from((offset.saturating_add(size)) / 4).ok();
    match (start, end) {
        (Some(s), Some(e)) if s <= e && e <= words.len() => Ok(s..e),
        _ => Err(Error::BufferRange(format!(
            "bytes {offset}..{} of a {}-byte buffer",
            offset.saturating_add(size),
            words.len() * 4
        ))),
    }
}

/// One storage binding of a dispatch.
enum View<'g> {
    Read(&'g [u32]),
    Write(&'g mut [u32]),
}

/// The storage bindings of one dispatch, in binding order, as typed slices.
pub(crate) struct Bindings<'g> {
    kernel: String,
    views: Vec<Option<View<'g>>>,
}

impl<'g> Bindings<'g> {
    fn internal(&self, slot: usize, what: &str) -> Error {
        Error::InvalidLaunch {
            kernel: self.kernel.clone(),
            reason: format!("binding slot {slot}: {what}"),
        }
    }

    /// A read-only binding as `T`s.
    pub(crate) fn read<T: bytemuck::Pod>(&self, slot: usize) -> Result<&'g [T]> {
        match self.views.get(slot) {
            Some(Some(View::Read(words))) => {
                bytemuck::try_cast_slice(words).map_err(|e| self.internal(slot, &format!("{e:?}")))
            }
            _ => Err(self.internal(slot, "not a read-only binding")),
        }
    }

    /// A read-write binding as `T`s (each may be taken once).
    pub(crate) fn write<T: bytemuck::Pod>(&mut self, slot: usize) -> Result<&'g mut [T]> {
        match self.views.get_mut(slot).and_then(Option::take) {
            Some(View::Write(words)) => bytemuck::try_cast_slice_mut(words)
                .map_err(|e| self.internal(slot, &format!("{e:?}"))),
            _ => Err(self.internal(slot, "not a read-write binding (or taken twice)")),
        }
    }
}

/// Run `f` on the dispatch's bindings: `buffers[i]` is bound to slot `i`,
/// written if `writable[i]`. Each distinct buffer is locked once, however
/// many slots it is bound to (two read-only bindings of one buffer are a
/// legal launch; a written buffer bound twice was refused by the core's
/// validation, and is refused here too rather than aliased).
pub(crate) fn with_bindings<R>(
    kernel: &str,
    buffers: &[&HostBuffer],
    writable: &[bool],
    f: impl FnOnce(Bindings<'_>) -> Result<R>,
) -> Result<R> {
    let mut distinct: Vec<&HostBuffer> = buffers.to_vec();
    distinct.sort_by_key(|b| b.address());
    distinct.dedup_by_key(|b| b.address());
    let slot_of = |b: &HostBuffer| {
        distinct
            .binary_search_by_key(&b.address(), |d| d.address())
            .ok()
    };
    let mut written = vec![false; distinct.len()];
    let mut bound = vec![0usize; distinct.len()];
    for (b, &w) in buffers.iter().zip(writable) {
        if let Some(d) = slot_of(b) {
            written[d] |= w;
            bound[d] += 1;
        }
    }
    if let Some(d) = (0..distinct.len()).find(|&d| written[d] && bound[d] > 1) {
        return Err(Error::InvalidLaunch {
            kernel: kernel.into(),
            reason: format!("a written buffer is bound {} times", bound[d]),
        });
    }
    // Lock in address order (`distinct` is sorted).
    let mut guards: Vec<MutexGuard<'_, Vec<u32>>> = distinct.iter().map(|b| b.lock()).collect();
    let mut by_buffer: Vec<Option<View<'_>>> = guards
        .iter_mut()
        .zip(&written)
        .map(|(g, &w)| {
            Some(if w {
                View::Write(g.as_mut_slice())
            } else {
                View::Read(g.as_slice())
            })
        })
        .collect();
    let mut views = Vec::with_capacity(buffers.len());
    for b in buffers {
        let d = slot_of(b).ok_or_else(|| Error::InvalidLaunch {
            kernel: kernel.into(),
            reason: "a bound buffer went missing".into(),
        })?;
        let shared = match &by_buffer[d] {
            Some(View::Read(words)) => Some(View::Read(words)),
            _ => None,
        };
        views.push(shared.or_else(|| by_buffer[d].take()));
    }
    f(Bindings {
        kernel: kernel.into(),
        views,
    })
}

#[cfg(test)]
mod memory_tests {
    use super::{available_bytes, HostBuffer};

    #[test]
    fn a_buffer_larger_than_the_host_can_give_is_refused_before_it_is_touched() {
        let Some(free) = available_bytes() else {
            eprintln!("skipping: this host does not say how much memory it has free");
            return;
        };
        let words = usize::try_from(free / 4 * 2 + (1 << 20)).unwrap_or(usize::MAX);
        assert!(HostBuffer::zeroed(words).is_none(), "{} bytes with {free} free", words as u64 * 4);
        assert!(HostBuffer::zeroed(16).is_some());
    }
}
