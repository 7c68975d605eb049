//! Atomic writes (spec/io.md 1.8, spec/pipeline.md 5.3): every output goes to a temporary
//! `.<final name>.tmp-<pid>-<n>` beside its final path and is renamed over it when complete,
//! so a final name never holds a partial file.
//!
//! The temporaries in existence are kept in a registry so that a second interrupt
//! (spec/pipeline.md 5.7) can remove them before the process exits. Creating a temporary,
//! renaming a frame's temporaries and that cleanup all happen under the registry's lock,
//! and the cleanup keeps the lock until the process exits ([`remove_live_temps`]): without
//! that, a writer thread could create a temporary just after the cleanup listed the
//! registry, or rename one of a frame's files onto its final name, and leave it behind.

use std::collections::BTreeSet;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

use crate::Error;

/// Per-process counter `n` of the temporary names.
static NEXT_TEMP: AtomicU64 = AtomicU64::new(0);

/// The temporaries of this process (see the module documentation).
static REGISTRY: Mutex<Registry> = Mutex::new(Registry {
    live: BTreeSet::new(),
    closed: false,
});

/// Temporaries this process has created and not yet renamed or removed.
#[derive(Debug)]
struct Registry {
    live: BTreeSet<PathBuf>,
    /// Set by [`remove_live_temps`]: no temporary is created or renamed any more.
    closed: bool,
}

/// Countdown of the test fault seam: 0 = off, k = the k-th next staged write fails.
static FAIL_COUNTDOWN: AtomicUsize = AtomicUsize::new(0);

/// The armed seam simulates a full disk (every write from the chosen one on fails) rather
/// than one failing write.
static FAULT_IS_DISK_FULL: AtomicBool = AtomicBool::new(false);

/// The simulated disk is full: set when the disk-full seam fires, until it is re-armed.
static DISK_FULL: AtomicBool = AtomicBool::new(false);

/// The locked registry; a panic elsewhere must not stop the cleanup, so poisoning is
/// ignored.
fn registry() -> MutexGuard<'static, Registry> {
    REGISTRY
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The error of a write attempted after [`remove_live_temps`].
fn closed_error() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::Interrupted,
        "interrupted: writes stopped by a second signal",
    )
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
        let file = {
            // Created and registered under one lock: the cleanup of a second interrupt
            // either sees it or has run before, and then it is never created.
            let mut registry = registry();
            if registry.closed {
                return Err(fail(closed_error()));
            }
            let file = fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&temp)
                .map_err(fail)?;
            registry.live.insert(temp.clone());
            file
        };
        // Written outside the lock (a cleanup meanwhile unlinks the file, the writes then
        // go nowhere).
        match write_contents(file, bytes) {
            Ok(()) => {
                self.staged.push((temp, final_path.to_path_buf()));
                Ok(())
            }
            Err(e) => {
                remove_temp(&mut registry(), &temp);
                Err(fail(e))
            }
        }
    }

    /// Renames every staged temporary onto its final path. If one rename fails, the
    /// remaining temporaries and the files this call already renamed are removed, so the
    /// frame leaves none of its files.
    pub fn commit(mut self) -> Result<(), Error> {
        let staged = std::mem::take(&mut self.staged);
        // One lock for the whole frame: a second interrupt finds all its files renamed or
        // none.
        let mut registry = registry();
        for (i, (temp, final_path)) in staged.iter().enumerate() {
            let renamed = if registry.closed {
                Err(closed_error())
            } else {
                fs::rename(temp, final_path)
            };
            if let Err(e) = renamed {
                for (_, done) in &staged[..i] {
                    // Best effort: the error below is what the caller reports.
                    let _ = fs::remove_file(done);
                }
                for (rest, _) in &staged[i..] {
                    remove_temp(&mut registry, rest);
                }
                return Err(Error::io(final_path.display(), e));
            }
            registry.live.remove(temp);
        }
        Ok(())
    }
}

impl Drop for StagedFiles {
    fn drop(&mut self) {
        if self.staged.is_empty() {
            return;
        }
        let mut registry = registry();
        for (temp, _) in &self.staged {
            remove_temp(&mut registry, temp);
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
            && !registry().live.contains(&path)
        {
            fs::remove_file(&path)?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Removes every temporary this process created and has not renamed yet (the second
/// interrupt of spec/pipeline.md 5.7). Safe to call from any thread at any time.
///
/// The returned guard holds the registry's lock: while it lives, no other thread can create
/// a temporary or rename one onto its final name (they wait), so the caller keeps it until
/// the process exits and no file appears after the cleanup. Once it is dropped, every later
/// staged write or commit in this process fails with an "interrupted" error.
#[must_use = "dropping the guard lets writer threads go on before the process exits"]
pub fn remove_live_temps() -> WritesStopped {
    let mut registry = registry();
    registry.closed = true;
    for temp in std::mem::take(&mut registry.live) {
        // Best effort: the process is about to exit.
        let _ = fs::remove_file(temp);
    }
    WritesStopped { _lock: registry }
}

/// The lock of the temporaries' registry, held after the second interrupt's cleanup (see
/// [`remove_live_temps`]).
#[derive(Debug)]
pub struct WritesStopped {
    _lock: MutexGuard<'static, Registry>,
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

/// Writes `bytes` to a freshly created temporary.
fn write_contents(mut file: fs::File, bytes: &[u8]) -> std::io::Result<()> {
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
fn remove_temp(registry: &mut Registry, temp: &Path) {
    // Best effort: it may have been removed already.
    let _ = fs::remove_file(temp);
    registry.live.remove(temp);
}
