//! Atomic writes (spec/io.md 1.8, spec/pipeline.md 5.3): every output goes to a temporary
//! `.<final name>.tmp-<pid>-<n>` beside its final path and is renamed over it when complete,
//! so a final name never holds a partial file.

use std::collections::HashSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

use crate::Error;

/// Per-process counter `n` of the temporary names.
static NEXT_TEMP: AtomicU64 = AtomicU64::new(0);

/// Temporaries this process has created and not yet renamed or removed.
static LIVE_TEMPS: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

/// Countdown of the test fault seam: 0 = off, k = the k-th next staged write fails.
static FAIL_COUNTDOWN: AtomicUsize = AtomicUsize::new(0);

/// The live-temporaries set; a panic elsewhere must not stop the cleanup, so poisoning is
/// ignored.
fn live() -> MutexGuard<'static, Option<HashSet<PathBuf>>> {
    LIVE_TEMPS
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The files of one frame, written to temporaries and renamed together by
/// [`StagedFiles::commit`]; dropping it uncommitted removes the temporaries.
#[derive(Debug, Default)]
pub struct StagedFiles {
    /// (temporary, final path), in staging order.
    staged: Vec<(PathBuf, PathBuf)>,
}

impl StagedFiles {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes `bytes` to a temporary beside `final_path` (creating its directory if needed).
    /// On error nothing of this file is left and the set is unchanged.
    pub fn stage(&mut self, final_path: &Path, bytes: &[u8]) -> Result<(), Error> {
        let fail = |e| Error::io(final_path.display(), e);
        let file_name = final_path
            .file_name()
            .ok_or_else(|| fail(std::io::Error::other("not a file path")))?;
        let dir = final_path.parent().filter(|p| !p.as_os_str().is_empty());
        if let Some(dir) = dir {
            fs::create_dir_all(dir).map_err(|e| Error::io(dir.display(), e))?;
        }
        let n = NEXT_TEMP.fetch_add(1, Ordering::Relaxed);
        let mut temp_name = std::ffi::OsString::from(".");
        temp_name.push(file_name);
        temp_name.push(format!(".tmp-{}-{n}", std::process::id()));
        let temp = dir.map_or_else(|| PathBuf::from(&temp_name), |d| d.join(&temp_name));
        // Registered before it exists, so that a second interrupt can never miss it.
        live().get_or_insert_with(HashSet::new).insert(temp.clone());
        match write_file(&temp, bytes) {
            Ok(()) => {
                self.staged.push((temp, final_path.to_path_buf()));
                Ok(())
            }
            Err(e) => {
                remove_temp(&temp);
                Err(fail(e))
            }
        }
    }

    /// Renames every staged temporary onto its final path. If one rename fails, the
    /// remaining temporaries and the files this call already renamed are removed, so the
    /// frame leaves none of its files.
    pub fn commit(mut self) -> Result<(), Error> {
        let staged = std::mem::take(&mut self.staged);
        for (i, (temp, final_path)) in staged.iter().enumerate() {
            if let Err(e) = fs::rename(temp, final_path) {
                for (_, done) in &staged[..i] {
                    // Best effort: the error below is what the caller reports.
                    let _ = fs::remove_file(done);
                }
                for (rest, _) in &staged[i..] {
                    remove_temp(rest);
                }
                return Err(Error::io(final_path.display(), e));
            }
            forget_temp(temp);
        }
        Ok(())
    }
}

impl Drop for StagedFiles {
    fn drop(&mut self) {
        for (temp, _) in &self.staged {
            remove_temp(temp);
        }
    }
}

/// Writes one file atomically (stage + commit).
pub fn write_atomic(final_path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let mut staged = StagedFiles::new();
    staged.stage(final_path, bytes)?;
    staged.commit()
}

/// Removes the stale temporaries (names `.*.tmp-*`) under `dir` and its subdirectories
/// (symbolic links are not followed) and returns how many were removed. Temporaries this
/// process still has open are kept.
pub fn remove_stale_temps(dir: &Path) -> std::io::Result<usize> {
    let mut removed = 0;
    for entry in fs::read_dir(dir)? {
        let entry = entry?;
        let kind = entry.file_type()?;
        let path = entry.path();
        if kind.is_dir() {
            removed += remove_stale_temps(&path)?;
        } else if is_temp_name(&entry.file_name().to_string_lossy())
            && !live().as_ref().is_some_and(|set| set.contains(&path))
        {
            fs::remove_file(&path)?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Removes every temporary this process created and has not renamed yet (the second
/// interrupt of spec/pipeline.md 5.7). Safe to call from any thread at any time.
pub fn remove_live_temps() {
    let temps = live().take().unwrap_or_default();
    for temp in temps {
        // Best effort: the process is about to exit.
        let _ = fs::remove_file(temp);
    }
}

/// Environment variable arming the fault seam in a spawned binary (test-only): its value
/// `n` is read once, at the first staged write, as by [`inject_write_failure_after`].
pub const FAIL_WRITE_AFTER_ENV: &str = "DCOMPLETE_TEST_FAIL_WRITE_AFTER";

/// Test-only fault seam: the `n`-th staged write from now on (`n = 1`: the next one) fails
/// with an I/O error as a full disk would; `n = 0` disarms it. Process-wide.
#[doc(hidden)]
pub fn inject_write_failure_after(n: usize) {
    FAIL_COUNTDOWN.store(n, Ordering::SeqCst);
}

/// True iff this write is the one the fault seam chose (counts the write down).
fn injected_failure() -> bool {
    static FROM_ENV: std::sync::Once = std::sync::Once::new();
    FROM_ENV.call_once(|| {
        if let Some(n) = std::env::var(FAIL_WRITE_AFTER_ENV)
            .ok()
            .and_then(|v| v.parse().ok())
        {
            inject_write_failure_after(n);
        }
    });
    FAIL_COUNTDOWN
        .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |k| k.checked_sub(1))
        .is_ok_and(|k| k == 1)
}

/// `.<name>.tmp-<anything>`.
fn is_temp_name(name: &str) -> bool {
    name.strip_prefix('.')
        .is_some_and(|rest| rest.contains(".tmp-"))
}

/// Creates `path` exclusively and writes `bytes` to it.
fn write_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)?;
    if injected_failure() {
        return Err(std::io::Error::other(
            "injected write failure (test fault seam)",
        ));
    }
    file.write_all(bytes)?;
    file.flush()
}

/// Deletes a temporary and forgets it.
fn remove_temp(temp: &Path) {
    // Best effort: it may not have been created.
    let _ = fs::remove_file(temp);
    forget_temp(temp);
}

/// Forgets a temporary that was renamed or removed.
fn forget_temp(temp: &Path) {
    if let Some(set) = live().as_mut() {
        set.remove(temp);
    }
}
