//! Helpers of the fault tests (issue 9, spec/pipeline.md 5.3-5.7): a spawned run that can be
//! signalled, and the checks of an output tree after a fault.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use dcomplete_io::atomic::{DISK_FULL_AFTER_ENV, FAIL_WRITE_AFTER_ENV};
use dcomplete_io::depth::read_depth;
use serde_json::Value;

use super::jsonl;

/// How long a signalled or faulted run may take to exit before the test fails.
const EXIT_DEADLINE: Duration = Duration::from_secs(120);

/// The dcomplete binary with the fault seams disarmed (a developer's shell may export them).
pub fn dcomplete_command() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dcomplete"));
    cmd.env_remove(FAIL_WRITE_AFTER_ENV)
        .env_remove(DISK_FULL_AFTER_ENV);
    cmd
}

/// Every file under `dir`, relative to it.
pub fn files_under(dir: &Path) -> BTreeSet<String> {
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
pub fn assert_no_temporaries(out: &Path) {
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
pub fn outputs_of(line: &Value) -> Vec<String> {
    line["outputs"]
        .as_object()
        .map(|o| {
            o.values()
                .map(|v| v.as_str().unwrap().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// A depth map under a final name reads back completely (EXR or npy), with the frame's
/// size when its line is known.
pub fn assert_depth_complete(out: &Path, file: &str, line: Option<&Value>) {
    if !(file.ends_with(".exr") || file.ends_with(".npy")) {
        return;
    }
    let map = read_depth(&out.join(file), None)
        .unwrap_or_else(|e| panic!("{file} under a final name does not read: {e}"));
    if let Some(line) = line {
        let size = (line["width"].as_u64(), line["height"].as_u64());
        assert_eq!(
            (Some(map.width as u64), Some(map.height as u64)),
            size,
            "{file}: size differs from its line"
        );
    }
}

/// The tree is consistent (5.3-5.5): the files on disk are exactly those of the ok lines
/// (and `frames.jsonl`), each depth map complete, no temporaries. Returns the lines.
pub fn assert_consistent_tree(out: &Path) -> Vec<Value> {
    assert_no_temporaries(out);
    let lines = jsonl(out);
    let mut listed = BTreeSet::from(["frames.jsonl".to_string()]);
    for line in &lines {
        let files = outputs_of(line);
        if line["ok"] == Value::Bool(true) {
            assert!(!files.is_empty(), "ok line without outputs: {line}");
        } else {
            assert!(files.is_empty(), "failed frame lists outputs: {line}");
        }
        for file in files {
            assert_depth_complete(out, &file, Some(line));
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

/// After a second signal (5.7): no temporaries, every ok line of the last frames.jsonl
/// rewrite (absent if the exit came before the first one) has its files, and every depth
/// map under a final name is complete (files of the newest frames may lack a line).
pub fn assert_nothing_partial(out: &Path) {
    assert_no_temporaries(out);
    if out.join("frames.jsonl").is_file() {
        for line in jsonl(out) {
            for file in outputs_of(&line) {
                assert!(out.join(&file).is_file(), "{file} of an ok line missing");
            }
        }
    }
    for file in files_under(out) {
        assert_depth_complete(out, &file, None);
    }
}

/// The `stem` of each line.
pub fn stems(lines: &[Value]) -> Vec<String> {
    lines
        .iter()
        .map(|l| l["stem"].as_str().unwrap().to_string())
        .collect()
}

/// The stems of the ok lines of `out`'s frames.jsonl whose files are all on disk: the
/// frames `--skip-existing` must keep.
pub fn done_stems(out: &Path) -> BTreeSet<String> {
    jsonl(out)
        .iter()
        .filter(|l| l["ok"] == Value::Bool(true))
        .filter(|l| outputs_of(l).iter().all(|f| out.join(f).is_file()))
        .map(|l| l["stem"].as_str().unwrap().to_string())
        .collect()
}

/// The last line of a process's stderr (the summary of 5.6).
pub fn last_stderr_line(stderr: &[u8]) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .last()
        .unwrap_or_default()
        .to_string()
}

/// A run stopped by one SIGINT (pipeline.md 5.7): exit status 130 and a summary that says
/// ` (interrupted)`.
pub fn assert_interrupted(output: &Output) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "stderr: {stderr}");
    let summary = last_stderr_line(&output.stderr);
    assert!(
        summary.ends_with(" (interrupted)"),
        "summary line: {summary:?}"
    );
}

/// A run ended by a second signal (pipeline.md 5.7): exit status 130 and nothing partial or
/// temporary left in `out`.
pub fn assert_second_signal_exit(output: &Output, out: &Path) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "stderr: {stderr}");
    assert_nothing_partial(out);
}

/// A run of `resume` (a `--skip-existing --json` command into `out`) after an interrupted
/// one: exit 0, it processes exactly the frames of `all` (in order) not already done, its
/// summary counts the skipped ones, every frame ends up ok with its files, and the kept
/// lines are unchanged.
pub fn assert_resume_redoes_only_the_rest(mut resume: Command, out: &Path, all: &[String]) {
    let before = jsonl(out);
    let done = done_stems(out);
    let resumed = resume.output().unwrap();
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
    let expected: Vec<&String> = all.iter().filter(|s| !done.contains(*s)).collect();
    assert_eq!(
        redone.iter().collect::<Vec<_>>(),
        expected,
        "resume must redo exactly the unfinished frames"
    );
    let skipped_note = format!(", {} skipped)", done.len());
    assert!(
        done.is_empty() || last_stderr_line(&resumed.stderr).contains(&skipped_note),
        "summary lacks {skipped_note:?}: {stderr}"
    );
    let after = assert_consistent_tree(out);
    assert_eq!(stems(&after), all);
    assert!(after.iter().all(|l| l["ok"] == Value::Bool(true)));
    for old in before
        .iter()
        .filter(|l| done.contains(l["stem"].as_str().unwrap()))
    {
        assert!(after.contains(old), "kept line changed: {old}");
    }
}

/// A running dcomplete whose stdout is read line by line.
pub struct Running {
    child: Child,
    stdout: BufReader<std::process::ChildStdout>,
}

impl Running {
    /// Spawns `cmd` with stdout and stderr piped.
    pub fn spawn(mut cmd: Command) -> Running {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn dcomplete");
        let stdout = BufReader::new(child.stdout.take().unwrap());
        Running { child, stdout }
    }

    /// Blocks until the next `--json` frame line (None at end of output).
    pub fn next_frame_line(&mut self) -> Option<Value> {
        let mut line = String::new();
        match self.stdout.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(serde_json::from_str(&line).expect("stdout line is JSON")),
        }
    }

    /// Polls `out`'s frames.jsonl until it holds an `"ok": true` line and returns that
    /// line; fails the test if the process exits first or nothing shows within the
    /// deadline. The file is only ever renamed into place, so every read sees a whole
    /// rewrite.
    pub fn wait_for_ok_line(&mut self, out: &Path) -> Value {
        let deadline = Instant::now() + EXIT_DEADLINE;
        loop {
            if let Ok(text) = std::fs::read_to_string(out.join("frames.jsonl")) {
                let ok = text
                    .lines()
                    .filter_map(|l| serde_json::from_str::<Value>(l).ok())
                    .find(|l| l["ok"] == Value::Bool(true));
                if let Some(line) = ok {
                    return line;
                }
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!("dcomplete exited ({status}) before an ok line appeared");
            }
            assert!(Instant::now() < deadline, "no ok line within the deadline");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Sends the signal `name` (as `kill -<name>` spells it).
    pub fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .arg(format!("-{name}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{name} failed");
    }

    /// Sends SIGINT, then the signal `second` (`INT` or `TERM`) once the handler has taken
    /// the first (two pending SIGINTs may be delivered as one).
    pub fn interrupt_twice(&self, second: &str) {
        self.signal("INT");
        std::thread::sleep(Duration::from_millis(100));
        self.signal(second);
    }

    /// Drains the output and waits, failing the test if the process hangs.
    pub fn finish(mut self) -> Output {
        let mut rest = Vec::new();
        let _ = self.stdout.read_to_end(&mut rest);
        let deadline = Instant::now() + EXIT_DEADLINE;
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
                panic!("dcomplete did not exit within {EXIT_DEADLINE:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
