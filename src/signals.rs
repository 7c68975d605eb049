//! SIGINT / SIGTERM handling of pipeline.md 5.7: the first signal lets the frames in flight
//! finish and stops new ones; the second removes this process's temporaries and exits 130.

use std::sync::atomic::{AtomicBool, Ordering};

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Exit status of an interrupted run.
pub const EXIT_INTERRUPTED: i32 = 130;

/// Installs the handlers (once per process; later calls do nothing).
pub fn install() {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        let Ok(mut signals) = Signals::new([SIGINT, SIGTERM]) else {
            eprintln!("warning: could not install signal handlers; Ctrl-C will stop at once");
            return;
        };
        std::thread::spawn(move || {
            for _ in signals.forever() {
                if INTERRUPTED.swap(true, Ordering::SeqCst) {
                    // Held until the exit: the writer threads run on while the temporaries
                    // are removed, and this guard is what stops them from creating a new
                    // one or renaming a frame's files after the cleanup (they block on it,
                    // and exit does not wait for them).
                    let _writes_stopped = dcomplete_io::atomic::remove_live_temps();
                    std::process::exit(EXIT_INTERRUPTED);
                }
            }
        });
    });
}

/// True once a first signal arrived: start no new frame.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}
