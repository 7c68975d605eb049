//! Faults during `dcomplete infer` (issue 9, spec/pipeline.md 5.3-5.7): an output folder
//! that becomes unwritable mid-run, an injected write error (the test-only seam of
//! dcomplete_io::atomic, armed through its environment variable), and SIGINT once and twice.
//! Each test runs the real binary and inspects the output tree afterwards.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use dcomplete_io::atomic::FAIL_WRITE_AFTER_ENV;
use dcomplete_io::depth::read_depth;
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `infer` arguments for `dataset` into `out` with the tiny model, one network thread (the
/// CI machine is small) and per-frame JSON on stdout; `extra` is appended.
fn infer_command(dataset: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dcomplete"));
    cmd.arg("infer")
        .arg("--model")
        .arg(repo().join("fixtures/tiny/model.safetensors"))
        .arg("-o")
        .arg(out)
        .args(["--threads", "1", "--json"])
        .args(extra)
        .arg(dataset)
        .env_remove(FAIL_WRITE_AFTER_ENV);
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

/// The lines of OUT/frames.jsonl, parsed.
fn frame_lines(out: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(out.join("frames.jsonl")).expect("frames.jsonl exists");
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad line {l:?}: {e}")))
        .collect()
}

/// Every file under `dir`, relative to it.
fn files_under(dir: &Path) -> BTreeSet<String> {
    fn walk(dir: &Path, root: &Path, acc: &mut BTreeSet<String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, root, acc);
            } else {
                let rel = path.strip_prefix(root).unwrap();
                acc.insert(rel.to_string_lossy().into_owned());
            }
        }
    }
    let mut acc = BTreeSet::new();
    walk(dir, dir, &mut acc);
    acc
}

/// No temporary (`.*.tmp-*`, spec/io.md 1.8) anywhere under `out`.
fn assert_no_temporaries(out: &Path) {
    let temps: Vec<String> = files_under(out)
        .into_iter()
        .filter(|f| {
            let name = f.rsplit('/').next().unwrap_or(f);
            name.starts_with('.') && name.contains(".tmp-")
        })
        .collect();
    assert!(temps.is_empty(), "temporaries left under OUT: {temps:?}");
}

/// The output files a frame line lists (`outputs`, relative to OUT).
fn outputs_of(line: &Value) -> Vec<String> {
    line["outputs"]
        .as_object()
        .map(|o| {
            o.values()
                .map(|v| v.as_str().unwrap().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// The tree is consistent (5.3-5.5): the files on disk are exactly those of the ok lines,
/// each one complete (the depth maps read back), no temporaries. Returns the lines.
fn assert_consistent_tree(out: &Path) -> Vec<Value> {
    assert_no_temporaries(out);
    let lines = frame_lines(out);
    let mut listed = BTreeSet::from(["frames.jsonl".to_string()]);
    for line in &lines {
        let files = outputs_of(line);
        if line["ok"] == Value::Bool(true) {
            assert!(!files.is_empty(), "ok line without outputs: {line}");
        } else {
            assert!(files.is_empty(), "failed frame lists outputs: {line}");
        }
        for file in files {
            let path = out.join(&file);
            if file.ends_with(".exr") || file.ends_with(".npy") {
                let map = read_depth(&path, None)
                    .unwrap_or_else(|e| panic!("{file} of an ok line does not read: {e}"));
                assert_eq!((map.width, map.height), (160, 120), "{file}");
            }
            listed.insert(file);
        }
    }
    let on_disk = files_under(out);
    assert_eq!(
        on_disk, listed,
        "files on disk differ from the ok lines' outputs"
    );
    lines
}

fn stems(lines: &[Value]) -> Vec<String> {
    lines
        .iter()
        .map(|l| l["stem"].as_str().unwrap().to_string())
        .collect()
}

/// The first `n` stems in input order.
fn first_stems(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{i:06}")).collect()
}

fn last_stderr_line(stderr: &[u8]) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .last()
        .unwrap_or_default()
        .to_string()
}

/// A running `infer` whose stdout is read line by line.
struct Running {
    child: Child,
    stdout: BufReader<std::process::ChildStdout>,
}

impl Running {
    fn spawn(mut cmd: Command) -> Running {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn dcomplete");
        let stdout = BufReader::new(child.stdout.take().unwrap());
        Running { child, stdout }
    }

    /// Blocks until the next `--json` frame line (None at end of output).
    fn next_frame_line(&mut self) -> Option<Value> {
        let mut line = String::new();
        match self.stdout.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(serde_json::from_str(&line).expect("stdout line is JSON")),
        }
    }

    fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .arg(format!("-{name}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{name} failed");
    }

    /// Drains the output and waits, failing the test if the process hangs.
    fn finish(mut self) -> Output {
        let mut rest = Vec::new();
        let _ = self.stdout.read_to_end(&mut rest);
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                let mut stderr = Vec::new();
                self.child
                    .stderr
                    .take()
                    .unwrap()
                    .read_to_end(&mut stderr)
                    .unwrap();
                return Output {
                    status,
                    stdout: rest,
                    stderr,
                };
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("dcomplete did not exit within 120 s of the signal");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// `--skip-existing` after an interrupted run: exit 0, every frame ends up ok, the kept
/// lines are unchanged, and only the frames without an ok line are processed again.
fn assert_resume_redoes_only_the_rest(dataset: &Path, out: &Path, n: usize) {
    let before = frame_lines(out);
    let done: BTreeSet<String> = before
        .iter()
        .filter(|l| l["ok"] == Value::Bool(true))
        .filter(|l| outputs_of(l).iter().all(|f| out.join(f).is_file()))
        .map(|l| l["stem"].as_str().unwrap().to_string())
        .collect();
    let resumed = infer_command(dataset, out, &["--skip-existing"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(resumed.status.code(), Some(0), "resume failed: {stderr}");
    let redone: Vec<String> = String::from_utf8_lossy(&resumed.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["stem"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    let expected: Vec<String> = first_stems(n)
        .into_iter()
        .filter(|s| !done.contains(s))
        .collect();
    assert_eq!(
        redone, expected,
        "resume must redo exactly the unfinished frames"
    );
    let skipped_note = format!(", {} skipped)", done.len());
    assert!(
        done.is_empty() || last_stderr_line(&resumed.stderr).contains(&skipped_note),
        "summary lacks {skipped_note:?}: {stderr}"
    );
    let after = assert_consistent_tree(out);
    assert_eq!(stems(&after), first_stems(n));
    assert!(after.iter().all(|l| l["ok"] == Value::Bool(true)));
    for old in before
        .iter()
        .filter(|l| done.contains(l["stem"].as_str().unwrap()))
    {
        assert!(after.contains(old), "kept line changed: {old}");
    }
}

/// One SIGINT after the first frame: the frame in flight finishes, none starts, exit 130,
/// the summary says so, and `--skip-existing` finishes the rest.
#[test]
fn first_sigint_finishes_the_frame_in_flight_and_resume_completes() {
    let n = 150;
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), n);
    let out = root.path().join("out");
    let mut run = Running::spawn(infer_command(&dataset, &out, &[]));
    let first = run.next_frame_line().expect("a first frame line");
    assert_eq!(first["stem"], "000000");
    run.signal("INT");
    let output = run.finish();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "stderr: {stderr}");
    let summary = last_stderr_line(&output.stderr);
    assert!(
        summary.ends_with(" (interrupted)"),
        "summary line: {summary:?}"
    );
    let lines = assert_consistent_tree(&out);
    let k = lines.len();
    assert!((1..n).contains(&k), "{k} frame lines after an early SIGINT");
    // Input order, no gap: frames that never started have no line.
    assert_eq!(stems(&lines), first_stems(k));
    assert!(lines.iter().all(|l| l["ok"] == Value::Bool(true)));
    assert_resume_redoes_only_the_rest(&dataset, &out, n);
}

/// Two SIGINTs: the process exits 130 at once, removing its temporaries; whatever is under a
/// final name is complete, and `--skip-existing` redoes exactly the frames not recorded ok.
#[test]
fn second_sigint_exits_at_once_without_temporaries() {
    let n = 150;
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), n);
    let out = root.path().join("out");
    let mut run = Running::spawn(infer_command(
        &dataset,
        &out,
        &["--preview", "--format", "exr,npy"],
    ));
    run.next_frame_line().expect("a first frame line");
    run.signal("INT");
    // Let the handler take the first one: two pending SIGINTs may be delivered as one.
    std::thread::sleep(Duration::from_millis(100));
    run.signal("INT");
    let output = run.finish();
    assert_eq!(
        output.status.code(),
        Some(130),
        "stderr: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_no_temporaries(&out);
    // frames.jsonl is its last rewrite (absent if the exit came before the first one):
    // every ok line in it has its files, but files of the newest frames may be on disk
    // without a line (the resume redoes those).
    let recorded = if out.join("frames.jsonl").is_file() {
        frame_lines(&out)
    } else {
        Vec::new()
    };
    for line in recorded {
        for file in outputs_of(&line) {
            assert!(out.join(&file).is_file(), "{file} of an ok line missing");
        }
    }
    for file in files_under(&out) {
        if file.ends_with(".exr") || file.ends_with(".npy") {
            read_depth(&out.join(&file), None)
                .unwrap_or_else(|e| panic!("{file} under a final name is incomplete: {e}"));
        }
    }
    // Resume with the same outputs as the interrupted run.
    let resumed = infer_command(
        &dataset,
        &out,
        &["--preview", "--format", "exr,npy", "--skip-existing"],
    )
    .output()
    .unwrap();
    assert_eq!(resumed.status.code(), Some(0));
    let lines = assert_consistent_tree(&out);
    assert_eq!(stems(&lines), first_stems(n));
}

/// The 2nd staged write of the run fails (frame 0 writes exr, npy, preview in turn): frame
/// 0 fails as 5.4 says, leaving none of its files, and the other frames are unaffected.
#[test]
fn injected_write_error_fails_only_that_frame_and_leaves_none_of_its_files() {
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), 3);
    let out = root.path().join("out");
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
    let root = tempfile::tempdir().unwrap();
    let dataset = demo_dataset(root.path(), n);
    let out = root.path().join("out");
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
