//! Atomic writes (spec/io.md 1.8, spec/pipeline.md 5.3): every output goes to a temporary
//! `.<final name>.tmp-<pid>-<n>` beside its final path and is renamed over it when complete,
//! so a final name never holds a partial file.

use std::collections::HashSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

use crate::Error;

/// Per-process counter `n` of the temporary names.
static NEXT_TEMP: AtomicU64 = AtomicU64::new(0);

/// Temporaries this process has created and not yet renamed or removed.
static LIVE_TEMPS: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

/// Countdown of the test fault seam: 0 = off, k = the k-th next staged write fails.
static FAIL_COUNTDOWN: AtomicUsize = AtomicUsize::new(0);

/// The armed seam simulates a full disk (every write from the chosen one on fails) rather
/// than one failing write.
static FAULT_IS_DISK_FULL: AtomicBool = AtomicBool::new(false);

/// The simulated disk is full: set when the disk-full seam fires, until it is re-armed.
static DISK_FULL: AtomicBool = AtomicBool::new(false);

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

/// Environment variable arming the full-disk variant of the seam in a spawned binary
/// (test-only): its value `n` is read once, at the first staged write, as by
/// [`inject_disk_full_after`]. It wins over [`FAIL_WRITE_AFTER_ENV`] if both are set.
pub const DISK_FULL_AFTER_ENV: &str = "DCOMPLETE_TEST_DISK_FULL_AFTER";

/// The error a write into the simulated full disk gets: what Linux reports for ENOSPC.
const DISK_FULL_MESSAGE: &str = "No space left on device";

/// Test-only fault seam: the `n`-th staged write from now on (`n = 1`: the next one) fails
/// with an I/O error; `n = 0` disarms it. Process-wide.
#[doc(hidden)]
pub fn inject_write_failure_after(n: usize) {
    arm(n, false);
}

/// Test-only fault seam simulating a full disk: from the `n`-th staged write on (`n = 1`:
/// the next one) every write stores part of its bytes and then fails with
/// [`std::io::ErrorKind::StorageFull`], "No space left on device"; `n = 0` disarms it
/// (the disk has room again). Process-wide.
#[doc(hidden)]
pub fn inject_disk_full_after(n: usize) {
    arm(n, true);
}

fn arm(n: usize, disk_full: bool) {
    DISK_FULL.store(false, Ordering::SeqCst);
    FAULT_IS_DISK_FULL.store(disk_full, Ordering::SeqCst);
    FAIL_COUNTDOWN.store(n, Ordering::SeqCst);
}

/// The failure the fault seam injects into this write, if any (counts the write down).
fn injected_failure() -> Option<InjectedFailure> {
    static FROM_ENV: std::sync::Once = std::sync::Once::new();
    FROM_ENV.call_once(|| {
        let count = |name| std::env::var(name).ok().and_then(|v| v.parse().ok());
        if let Some(n) = count(DISK_FULL_AFTER_ENV) {
            inject_disk_full_after(n);
        } else if let Some(n) = count(FAIL_WRITE_AFTER_ENV) {
            inject_write_failure_after(n);
        }
    });
    if DISK_FULL.load(Ordering::SeqCst) {
        return Some(InjectedFailure::DiskFull);
    }
    let chosen = FAIL_COUNTDOWN
        .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |k| k.checked_sub(1))
        .is_ok_and(|k| k == 1);
    if !chosen {
        None
    } else if FAULT_IS_DISK_FULL.load(Ordering::SeqCst) {
        DISK_FULL.store(true, Ordering::SeqCst);
        Some(InjectedFailure::DiskFull)
    } else {
        Some(InjectedFailure::Once)
    }
}

/// What the fault seam does to a write.
enum InjectedFailure {
    /// This write fails before writing anything.
    Once,
    /// The disk is full: part of the bytes land in the file, then the write fails.
    DiskFull,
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
    match injected_failure() {
        None => {}
        Some(InjectedFailure::Once) => {
            return Err(std::io::Error::other(
                "injected write failure (test fault seam)",
            ))
        }
        Some(InjectedFailure::DiskFull) => {
            // A real full disk takes the blocks it still has before refusing the rest, so
            // the temporary is left partial, as it would be.
            file.write_all(&bytes[..bytes.len() / 2])?;
            return Err(std::io::Error::new(
                std::io::ErrorKind::StorageFull,
                DISK_FULL_MESSAGE,
            ));
        }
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
