//! Faults during `dcomplete infer` (issue 9, spec/pipeline.md 5.3-5.7): an output folder
//! that becomes unwritable mid-run, an injected write error (the test-only seam of
//! dcomplete_io::atomic, armed through its environment variable), and SIGINT once and twice.
//! Each test runs the real binary and inspects the output tree afterwards.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dcomplete_io::atomic::{DISK_FULL_AFTER_ENV, FAIL_WRITE_AFTER_ENV};
use serde_json::Value;

mod common;
use common::faults::{
    assert_consistent_tree, assert_depth_complete, assert_interrupted, assert_nothing_partial,
    assert_resume_redoes_only_the_rest, assert_second_signal_exit, dcomplete_command,
    last_stderr_line, stems, Running,
};
use common::{repo, tiny_model};

/// `infer` arguments for `dataset` into `out` with the tiny model, one network thread (the
/// CI machine is small) and per-frame JSON on stdout; `extra` is appended.
fn infer_command(dataset: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = dcomplete_command();
    cmd.arg("infer")
        .args(["--model", &tiny_model()])
        .arg("-o")
        .arg(out)
        .args(["--threads", "1", "--json"])
        .args(extra)
        .arg(dataset);
    cmd
}

/// A dataset of `n` frames cycling through the three demo frames, stems `000000`...
fn demo_dataset(root: &Path, n: usize) -> PathBuf {
    let demo = repo().join("fixtures/demo");
    let dataset = root.join("frames");
    for sub in ["rgb", "sparse"] {
        std::fs::create_dir_all(dataset.join(sub)).unwrap();
    }
    std::fs::copy(
        demo.join("intrinsics.json"),
        dataset.join("intrinsics.json"),
    )
    .unwrap();
    for i in 0..n {
        let src = format!("{:06}", i % 3);
        let stem = format!("{i:06}");
        std::fs::copy(
            demo.join(format!("rgb/{src}.png")),
            dataset.join(format!("rgb/{stem}.png")),
        )
        .unwrap();
        std::fs::copy(
            demo.join(format!("sparse/{src}.csv")),
            dataset.join(format!("sparse/{stem}.csv")),
        )
        .unwrap();
    }
    dataset
}

/// A temporary root holding a dataset of `n` demo frames and the path of its output folder.
fn scratch_run(n: usize) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), n);
    let out = root.path().join("out");
    (root, dataset, out)
}

/// The first `n` stems in input order.
fn first_stems(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{i:06}")).collect()
}

/// One SIGINT after the first frame: the frame in flight finishes, none starts, exit 130,
/// the summary says so, and `--skip-existing` finishes the rest.
#[test]
fn first_sigint_finishes_the_frame_in_flight_and_resume_completes() {
    let n = 150;
    let (_root, dataset, out) = scratch_run(n);
    let mut run = Running::spawn(infer_command(&dataset, &out, &[]));
    let first = run.next_frame_line().expect("a first frame line");
    assert_eq!(first["stem"], "000000");
    run.signal("INT");
    let output = run.finish();
    assert_interrupted(&output);
    let lines = assert_consistent_tree(&out);
    let k = lines.len();
    assert!((1..n).contains(&k), "{k} frame lines after an early SIGINT");
    // Input order, no gap: frames that never started have no line.
    assert_eq!(stems(&lines), first_stems(k));
    assert!(lines.iter().all(|l| l["ok"] == Value::Bool(true)));
    let resume = infer_command(&dataset, &out, &["--skip-existing"]);
    assert_resume_redoes_only_the_rest(resume, &out, &first_stems(n));
}

/// Two SIGINTs: the process exits 130 at once, removing its temporaries; whatever is under a
/// final name is complete, and `--skip-existing` redoes exactly the frames not recorded ok.
#[test]
fn second_sigint_exits_at_once_without_temporaries() {
    let n = 150;
    let (_root, dataset, out) = scratch_run(n);
    let mut run = Running::spawn(infer_command(
        &dataset,
        &out,
        &["--preview", "--format", "exr,npy"],
    ));
    run.next_frame_line().expect("a first frame line");
    run.interrupt_twice("INT");
    let output = run.finish();
    assert_second_signal_exit(&output, &out);
    // Resume with the same outputs as the interrupted run.
    let resume = infer_command(
        &dataset,
        &out,
        &["--preview", "--format", "exr,npy", "--skip-existing"],
    );
    assert_resume_redoes_only_the_rest(resume, &out, &first_stems(n));
}

/// The 2nd staged write of the run fails (frame 0 writes exr, npy, preview in turn): frame
/// 0 fails as 5.4 says, leaving none of its files, and the other frames are unaffected.
#[test]
fn injected_write_error_fails_only_that_frame_and_leaves_none_of_its_files() {
    let (_root, dataset, out) = scratch_run(3);
    let output = infer_command(&dataset, &out, &["--preview", "--format", "exr,npy"])
        .env(FAIL_WRITE_AFTER_ENV, "2")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "stderr: {stderr}");
    let lines = assert_consistent_tree(&out);
    assert_eq!(stems(&lines), first_stems(3));
    let failed: Vec<&Value> = lines
        .iter()
        .filter(|l| l["ok"] == Value::Bool(false))
        .collect();
    assert_eq!(failed.len(), 1, "exactly one frame fails: {lines:?}");
    assert_eq!(failed[0]["stem"], "000000");
    let error = failed[0]["error"].as_str().unwrap();
    assert!(
        error.contains("injected write failure") && error.contains("000000"),
        "error names the file and the reason: {error}"
    );
    assert!(
        last_stderr_line(&output.stderr).starts_with("3 frames (1 failed)"),
        "{stderr}"
    );
}

/// OUT/depth/ is replaced by a plain file after the first frame (as root, permissions do
/// not stop writes; a file where the folder was does): later frames fail naming the path,
/// the first keeps its files, nothing half-written is left, exit status 1.
#[test]
fn output_folder_unwritable_mid_run_fails_the_later_frames_cleanly() {
    let n = 150;
    let (root, dataset, out) = scratch_run(n);
    let mut run = Running::spawn(infer_command(&dataset, &out, &[]));
    let first = run.next_frame_line().expect("a first frame line");
    assert_eq!(first["ok"], Value::Bool(true));
    let depth = out.join("depth");
    let kept = std::fs::read_dir(&depth).unwrap().count();
    let parked = root.path().join("depth-kept");
    std::fs::rename(&depth, &parked).unwrap();
    std::fs::write(&depth, b"not a folder").unwrap();
    let output = run.finish();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "stderr: {stderr}");
    // Put the folder back to check the tree against frames.jsonl.
    std::fs::remove_file(&depth).unwrap();
    std::fs::rename(&parked, &depth).unwrap();
    assert!(kept >= 1);
    let lines = assert_consistent_tree(&out);
    assert_eq!(stems(&lines), first_stems(n));
    let failed: Vec<&Value> = lines
        .iter()
        .filter(|l| l["ok"] == Value::Bool(false))
        .collect();
    assert!(!failed.is_empty(), "frames after the change must fail");
    for line in &failed {
        let error = line["error"].as_str().unwrap();
        assert!(
            error.contains("depth"),
            "error names the output path: {error}"
        );
    }
    // Every frame after the first failure failed too: the folder stayed a file.
    let first_failed = lines
        .iter()
        .position(|l| l["ok"] == Value::Bool(false))
        .unwrap();
    assert!(lines[first_failed..]
        .iter()
        .all(|l| l["ok"] == Value::Bool(false)));
}

/// What the linux kernel and the disk-full seam both report.
const NO_SPACE: &str = "No space left on device";

/// The invariants after a run into a disk that filled up (5.3-5.6): exit status 1; the
/// frames ran in order, the first ones ok and every one after the first failure failed
/// with the full-disk error naming its file (the disk stays full); the ok frames' files
/// are complete; nothing partial and no temporary is left under OUT. Returns how many
/// frames succeeded.
fn assert_filled_disk_run(out: &Path, output: &Output, n: usize) -> usize {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "stderr: {stderr}");
    let lines: Vec<Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(stems(&lines), first_stems(n), "every frame ran");
    let ok = lines
        .iter()
        .take_while(|l| l["ok"] == Value::Bool(true))
        .count();
    assert!((1..n).contains(&ok), "{ok} of {n} frames ok: {stderr}");
    for line in &lines[ok..] {
        let error = line["error"].as_str().unwrap_or_default();
        let stem = line["stem"].as_str().unwrap();
        assert!(
            line["ok"] == Value::Bool(false)
                && error.contains(NO_SPACE)
                && error.contains(&format!("{stem}.")),
            "a frame after the disk filled must fail naming its file and the reason: {line}"
        );
    }
    assert!(stderr.contains(NO_SPACE), "stderr: {stderr}");
    for line in &lines[..ok] {
        for file in line["outputs"].as_object().unwrap().values() {
            assert_depth_complete(out, file.as_str().unwrap(), Some(line));
        }
    }
    assert_nothing_partial(out);
    ok
}

/// The disk fills at the 4th staged write (frame 0's EXR, the first frames.jsonl rewrite,
/// frame 1's EXR, then frame 2's) and stays full: the later frames fail cleanly, the earlier
/// keep their files, and once there is room `--skip-existing` redoes only what is missing.
#[test]
fn full_disk_fails_the_later_frames_cleanly_and_resume_completes() {
    let n = 6;
    let (_root, dataset, out) = scratch_run(n);
    let output = infer_command(&dataset, &out, &[])
        .env(DISK_FULL_AFTER_ENV, "4")
        .output()
        .unwrap();
    let ok = assert_filled_disk_run(&out, &output, n);
    // Frames.jsonl could not be rewritten once the disk was full.
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&format!("frames.jsonl: {NO_SPACE}")),
        "stderr: {stderr}"
    );
    eprintln!("disk-full seam: {ok} of {n} frames ok before the disk filled");
    let resume = infer_command(&dataset, &out, &["--skip-existing"]);
    assert_resume_redoes_only_the_rest(resume, &out, &first_stems(n));
}

/// A tmpfs mount, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Mounts a tmpfs of `size` (as `mount -o size=` spells it) at `dir`; None when this
    /// machine does not allow it (not root, no mount namespace).
    fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .ok()?;
        mounted.status.success().then(|| Tmpfs(dir.to_path_buf()))
    }

    fn resize(&self, size: &str) {
        let status = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(status.success(), "remount of {}", self.0.display());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A real full disk: infer writes 12 npy depth maps (77 KB each) into a 320 KB tmpfs. The
/// run must end as with the seam; after the tmpfs grows, `--skip-existing` completes it.
/// Skipped where mounting is not allowed.
#[test]
fn real_full_tmpfs_fails_the_later_frames_cleanly_and_resume_completes() {
    let n = 12;
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), n);
    let out = root.path().join("tmpfs");
    let Some(tmpfs) = Tmpfs::mount(&out, "320k") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let output = infer_command(&dataset, &out, &["--format", "npy"])
        .output()
        .unwrap();
    let ok = assert_filled_disk_run(&out, &output, n);
    eprintln!("tmpfs: {ok} of {n} frames fitted");
    tmpfs.resize("4m");
    let resume = infer_command(&dataset, &out, &["--format", "npy", "--skip-existing"]);
    assert_resume_redoes_only_the_rest(resume, &out, &first_stems(n));
}
