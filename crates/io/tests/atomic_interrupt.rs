//! The second interrupt's cleanup (spec/pipeline.md 5.7, `remove_live_temps`): it removes
//! every live temporary and, while its guard lives, no writer thread can create or rename
//! one; afterwards writes fail. Alone in its test binary because the cleanup is
//! process-wide.

use std::fs;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use dcomplete_io::atomic::{remove_live_temps, StagedFiles};

/// The names directly in `dir`, sorted, split into temporaries (`.*.tmp-*`) and the rest.
fn listing(dir: &Path) -> (Vec<String>, Vec<String>) {
    let mut names: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
        .into_iter()
        .partition(|n| n.starts_with('.') && n.contains(".tmp-"))
}

/// The temporaries directly in `dir`.
fn temps(dir: &Path) -> Vec<String> {
    listing(dir).0
}

#[test]
fn cleanup_removes_live_temps_and_blocks_then_refuses_every_later_write() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let mut in_flight = StagedFiles::new();
    in_flight
        .stage(&root.join("held.exr"), b"in flight")
        .unwrap();
    // Two writers staging and committing frames of two files as fast as they can, as the
    // pipeline's threads would when the second signal comes.
    let frames = Arc::new(AtomicUsize::new(0));
    let writers: Vec<_> = (0..2)
        .map(|w| {
            let (root, frames) = (root.clone(), Arc::clone(&frames));
            std::thread::spawn(move || -> String {
                for i in 0.. {
                    let mut staged = StagedFiles::new();
                    let frame = staged
                        .stage(&root.join(format!("{w}-{i}.exr")), &[7; 4096])
                        .and_then(|()| staged.stage(&root.join(format!("{w}-{i}.png")), b"png"))
                        .and_then(|()| staged.commit());
                    if let Err(e) = frame {
                        return e.to_string();
                    }
                    frames.fetch_add(1, Ordering::SeqCst);
                }
                unreachable!()
            })
        })
        .collect();
    while frames.load(Ordering::SeqCst) < 20 {
        std::thread::yield_now();
    }
    let stopped = remove_live_temps();
    // Final names appear only by a rename under the lock the guard holds, so the listing
    // must not change while it lives. (A writer's frame counter may still tick for a frame
    // it committed just before the cleanup: the files, not the counter, are the evidence.)
    let (_, at_cleanup) = listing(&root);
    std::thread::sleep(Duration::from_millis(50));
    let (temps_now, finals_now) = listing(&root);
    assert_eq!(temps_now, Vec::<String>::new(), "a temporary appeared");
    assert_eq!(
        finals_now, at_cleanup,
        "a frame was committed while the guard was held"
    );
    drop(stopped);
    for writer in writers {
        let error = writer.join().unwrap();
        assert!(error.contains("interrupted"), "{error}");
    }
    assert_eq!(temps(&root), Vec::<String>::new(), "a temporary was left");
    // Every frame under final names is whole: both files, complete.
    let mut finals: Vec<String> = fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    finals.sort();
    let exrs: Vec<&String> = finals.iter().filter(|n| n.ends_with(".exr")).collect();
    assert_eq!(
        exrs.len() * 2,
        finals.len(),
        "a frame lacks a file: {finals:?}"
    );
    for exr in exrs {
        assert_eq!(fs::read(root.join(exr)).unwrap(), [7; 4096], "{exr}");
        let png = exr.replace(".exr", ".png");
        assert_eq!(fs::read(root.join(&png)).unwrap(), b"png", "{png}");
    }
    // The cleanup removed its temporary; dropping it afterwards is harmless.
    drop(in_flight);
    assert!(fs::read_dir(&root).unwrap().count() == finals.len());
}
