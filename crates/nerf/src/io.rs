//! Writing files atomically: every output of a run (metrics, images, plots,
//! GIFs, the checkpoint pair) goes through [`Staged`], so a reader -- or a
//! crash -- sees the old file or the whole new one, never a prefix.
//!
//! A file is first written in full to a temp file in the destination's
//! folder (same file system, so the rename is atomic, POSIX `rename(2)`)
//! and fsynced, then renamed over the destination. [`write_atomic`] does
//! both for one file; a caller replacing several files together (the
//! checkpoint) stages them all first and commits them one after another,
//! so the window in which they disagree is as many renames long, then
//! calls [`sync_dir`] so the renames survive a power cut.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

/// A file that could not be written. One line naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot {op}: {}", path.display(), one_line(.source))]
pub struct WriteError {
    pub path: PathBuf,
    /// What was being done, e.g. "create a temp file beside it".
    pub op: &'static str,
    #[source]
    pub source: std::io::Error,
}

/// `s` on one line (OS and encoder messages may hold line breaks).
pub(crate) fn one_line(s: impl std::fmt::Display) -> String {
    s.to_string().replace(['\n', '\r'], " ")
}

/// Distinguishes temp files of writes running at once in one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A complete, fsynced copy of a file's new content next to it, renamed
/// over it by [`Staged::commit`]; removed again if dropped uncommitted (a
/// failed write leaves no temp file behind).
#[must_use = "a staged file replaces its destination only when committed"]
pub struct Staged {
    temp: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl Staged {
    /// Write `bytes` to a fresh temp file beside `dest` and fsync it.
    pub fn write(dest: &Path, bytes: &[u8]) -> Result<Staged, WriteError> {
        let fail = |op: &'static str| move |source| WriteError { path: dest.to_path_buf(), op, source };
        let file_name = dest
            .file_name()
            .ok_or_else(|| fail("name a temp file for it")(std::io::Error::other("the path has no file name")))?
            .to_string_lossy();
        let dir = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        // pid + counter are unique among live writers; the clock makes a
        // collision with a stale file from a crashed process of the same pid
        // unlikely, and `create_new` turns a collision into an error, never
        // into writing over someone else's file.
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
        let temp = dir.join(format!(
            ".{file_name}.tmp-{}-{}-{nanos}",
            std::process::id(),
            TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(fail("create a temp file beside it"))?;
        let staged = Staged { temp, dest: dest.to_path_buf(), committed: false };
        file.write_all(bytes).map_err(fail("write its temp file"))?;
        file.sync_all().map_err(fail("fsync its temp file"))?;
        Ok(staged)
    }

    /// Rename the temp file over the destination.
    pub fn commit(mut self) -> Result<(), WriteError> {
        fs::rename(&self.temp, &self.dest).map_err(|source| WriteError {
            path: self.dest.clone(),
            op: "replace it with the new temp file",
            source,
        })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            // Best effort: the write already reports its own error.
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// Replace `path` with `bytes` atomically (see the module docs).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    Staged::write(path, bytes)?.commit()
}

/// Pretty JSON with a final newline, written atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), WriteError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| WriteError {
        path: path.to_path_buf(),
        op: "serialize it as JSON",
        source: std::io::Error::other(e),
    })?;
    write_atomic(path, (text + "\n").as_bytes())
}

/// Makes renames in `dir` durable: on POSIX a rename is recorded in the
/// folder, which needs its own fsync (rename(2), fsync(2) "Notes").
#[cfg(unix)]
pub fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    let fail = |op| move |source| WriteError { path: dir.to_path_buf(), op, source };
    fs::File::open(dir).map_err(fail("open the folder to fsync it"))?.sync_all().map_err(fail("fsync the folder"))
}

/// Elsewhere (Windows) a folder cannot be opened and fsynced like a file:
/// the renames stay atomic, only their durability across a power cut is
/// left to the file system.
#[cfg(not(unix))]
pub fn sync_dir(_dir: &Path) -> Result<(), WriteError> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.txt");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_uncommitted_stage_is_removed_and_the_old_file_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.txt");
        write_atomic(&path, b"old").unwrap();
        drop(Staged::write(&path, b"new").unwrap());
        assert_eq!(fs::read(&path).unwrap(), b"old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_write_names_the_destination_on_one_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("out.json");
        let e = write_json(&path, &[1, 2]).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()) && !e.contains('\n'), "{e}");
    }
}

/// JSON has no NaN or infinity: serde_json writes them as `null`, so a
/// saved number reads `null` back as NaN (`#[serde(deserialize_with)]`).
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}
