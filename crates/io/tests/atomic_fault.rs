//! The write-failure fault seam (issue 9): a failed staged write leaves no file at all.
//! Alone in its test binary because the seam is process-wide.

use std::fs;

use dcomplete_io::atomic::{inject_write_failure_after, write_atomic, StagedFiles};
use dcomplete_io::Error;

#[test]
fn injected_failure_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let frame = |staged: &mut StagedFiles| -> Result<(), Error> {
        staged.stage(&dir.path().join("depth/1.exr"), b"exr")?;
        staged.stage(&dir.path().join("preview/1.png"), b"png")?;
        staged.stage(&dir.path().join("pointcloud/1.ply"), b"ply")
    };
    // The second write of the frame fails: the first temporary is removed with the set.
    inject_write_failure_after(2);
    let mut staged = StagedFiles::new();
    let e = frame(&mut staged).unwrap_err();
    assert!(matches!(&e, Error::Io { .. }), "{e:?}");
    assert!(
        e.to_string().contains("preview/1.png") && e.to_string().contains("injected"),
        "{e}"
    );
    drop(staged);
    let mut files = Vec::new();
    for sub in ["depth", "preview", "pointcloud"] {
        if let Ok(rd) = fs::read_dir(dir.path().join(sub)) {
            files.extend(rd.map(|e| e.unwrap().path()));
        }
    }
    assert!(files.is_empty(), "left behind: {files:?}");
    // The seam fired once and is disarmed: the next frame writes normally.
    let mut staged = StagedFiles::new();
    frame(&mut staged).unwrap();
    staged.commit().unwrap();
    assert_eq!(
        fs::read(dir.path().join("pointcloud/1.ply")).unwrap(),
        b"ply"
    );
    // n = 1: the very next write fails; 0 disarms.
    inject_write_failure_after(1);
    assert!(write_atomic(&dir.path().join("x"), b"1").is_err());
    assert!(!dir.path().join("x").exists());
    inject_write_failure_after(3);
    inject_write_failure_after(0);
    for i in 0..4 {
        write_atomic(&dir.path().join(format!("y{i}")), b"1").unwrap();
    }
}
