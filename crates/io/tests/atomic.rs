//! Atomic writes (spec/io.md 1.8, spec/pipeline.md 5.3). The fault seam and the second
//! interrupt's cleanup are process-wide, so their tests live alone in atomic_fault.rs and
//! atomic_interrupt.rs.

use std::fs;
use std::path::Path;

use dcomplete_io::atomic::{remove_stale_temps, write_atomic, StagedFiles};

/// Every file name in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn temporaries_are_named_and_placed_beside_the_final_file() {
    let dir = tempfile::tempdir().unwrap();
    let depth = dir.path().join("depth");
    let mut staged = StagedFiles::new();
    staged
        .stage(&depth.join("000042.exr"), b"exr bytes")
        .unwrap();
    staged
        .stage(&dir.path().join("preview/000042.png"), b"png")
        .unwrap();
    let temps = names(&depth);
    assert_eq!(temps.len(), 1);
    let prefix = format!(".000042.exr.tmp-{}-", std::process::id());
    let n = temps[0]
        .strip_prefix(&prefix)
        .unwrap_or_else(|| panic!("{}", temps[0]));
    assert!(n.parse::<u64>().is_ok(), "{}", temps[0]);
    assert_eq!(fs::read(depth.join(&temps[0])).unwrap(), b"exr bytes");
    assert!(
        !depth.join("000042.exr").exists(),
        "nothing under the final name before commit"
    );
    staged.commit().unwrap();
    assert_eq!(names(&depth), ["000042.exr"]);
    assert_eq!(names(&dir.path().join("preview")), ["000042.png"]);
    assert_eq!(fs::read(depth.join("000042.exr")).unwrap(), b"exr bytes");
}

#[test]
fn commit_replaces_existing_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.jsonl");
    write_atomic(&path, b"old\n").unwrap();
    write_atomic(&path, b"new\n").unwrap();
    assert_eq!(fs::read(&path).unwrap(), b"new\n");
    assert_eq!(names(dir.path()), ["frames.jsonl"]);
}

#[test]
fn dropping_uncommitted_removes_every_temporary() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("a.exr"), b"previous run").unwrap();
    {
        let mut staged = StagedFiles::new();
        staged.stage(&dir.path().join("a.exr"), b"1").unwrap();
        staged.stage(&dir.path().join("b.npy"), b"2").unwrap();
        assert_eq!(names(dir.path()).len(), 3);
    }
    assert_eq!(names(dir.path()), ["a.exr"]);
    assert_eq!(fs::read(dir.path().join("a.exr")).unwrap(), b"previous run");
}

#[test]
fn failed_rename_leaves_none_of_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    // The second final path is an existing non-empty directory: rename onto it fails.
    fs::create_dir(dir.path().join("b.png")).unwrap();
    fs::write(dir.path().join("b.png/keep"), b"x").unwrap();
    let mut staged = StagedFiles::new();
    staged.stage(&dir.path().join("a.exr"), b"1").unwrap();
    staged.stage(&dir.path().join("b.png"), b"2").unwrap();
    staged.stage(&dir.path().join("c.ply"), b"3").unwrap();
    let e = staged.commit().unwrap_err().to_string();
    assert!(
        e.starts_with(&dir.path().join("b.png").display().to_string()),
        "{e}"
    );
    assert_eq!(names(dir.path()), ["b.png"]);
}

#[test]
fn write_errors_name_the_path_and_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("file"), b"").unwrap();
    // The parent is a file: the directory cannot be created.
    let e = write_atomic(&dir.path().join("file/x.exr"), b"1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("file"), "{e}");
    assert!(write_atomic(Path::new("/"), b"1").is_err(), "no file name");
    assert_eq!(names(dir.path()), ["file"]);
}

#[test]
fn stale_and_live_temporaries() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("depth");
    fs::create_dir(&sub).unwrap();
    for stale in [".a.exr.tmp-1-0", ".frames.jsonl.tmp-99-7"] {
        fs::write(dir.path().join(stale), b"").unwrap();
    }
    fs::write(sub.join(".b.png.tmp-5-3"), b"").unwrap();
    for keep in ["a.exr", ".hidden", "x.tmp-1-0", ".c.exr.tmpx"] {
        fs::write(sub.join(keep), b"").unwrap();
    }
    let mut live = StagedFiles::new();
    live.stage(&sub.join("live.exr"), b"in flight").unwrap();
    assert_eq!(remove_stale_temps(dir.path()).unwrap(), 3);
    assert!(names(dir.path()).iter().all(|n| !n.contains(".tmp-")));
    let mut left = names(&sub);
    left.retain(|n| !n.starts_with(".live.exr.tmp-"));
    assert_eq!(left, [".c.exr.tmpx", ".hidden", "a.exr", "x.tmp-1-0"]);
    assert_eq!(names(&sub).len(), 5, "the live temporary is kept");
    drop(live);
    assert_eq!(names(&sub).len(), 4);
}
