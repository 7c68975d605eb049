//! SIGINT during `dcomplete replay` (issue 9, spec/pipeline.md 5.7, whose rules replay
//! shares with infer): the real binary on the shared 20-frame sample log, signalled once or
//! twice after the first ok line reaches frames.jsonl, then the output tree is inspected and
//! the run resumed with `--skip-existing`.

use std::path::{Path, PathBuf};
use std::process::Command;

use dcomplete_io::mcap::McapLog;
use dcomplete_io::ros::{self, Wire};
use serde_json::Value;

mod common;
use common::faults::{
    assert_consistent_tree, assert_interrupted, assert_no_temporaries,
    assert_resume_redoes_only_the_rest, assert_second_signal_exit, dcomplete_command, stems,
    Running,
};
use common::{repo, tiny_model};

fn sample_log() -> PathBuf {
    repo().join("../shared/fixtures/mcap/sample_ros2.mcap")
}

/// The stems of the sample log's frames in output order (`<stamp_ns>`, from its ground
/// truth, which lists them by stamp).
fn sample_stems() -> Vec<String> {
    let gt = repo().join("../shared/fixtures/mcap/sample_ros2.gt.json");
    let gt: Value = serde_json::from_str(&std::fs::read_to_string(gt).unwrap()).unwrap();
    gt["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["stamp_ns"].as_u64().unwrap().to_string())
        .collect()
}

/// `replay` of the sample log into `out` with the tiny model on one thread and per-frame
/// JSON on stdout. `--input-size 518` makes a frame take a few hundred ms (the tiny model's
/// own size takes ~15 ms, and the whole log would be done before the signal lands).
fn replay_command(out: &Path, extra: &[&str]) -> Command {
    let mut cmd = dcomplete_command();
    cmd.arg("replay")
        .arg(sample_log())
        .args(["--model", &tiny_model()])
        .arg("-o")
        .arg(out)
        .args(["--threads", "1", "--input-size", "518", "--json"])
        .args(extra);
    cmd
}

/// The stamps of the depth images in an `--out-mcap` file, in log order.
fn out_mcap_stems(path: &Path) -> Vec<String> {
    let log = McapLog::open(path).unwrap_or_else(|e| panic!("--out-mcap unreadable: {e}"));
    log.messages("/dcomplete/depth")
        .unwrap()
        .iter()
        .map(|m| {
            let image = ros::decode_image_msg(&m.data, Wire::Cdr).unwrap();
            image.header.stamp_ns.to_string()
        })
        .collect()
}

/// One SIGINT once a frame is recorded: the frame in flight finishes, none starts, exit 130
/// with ` (interrupted)`, the tree holds exactly the recorded frames (complete, no
/// temporaries, a prefix of the log without gaps), `--out-mcap` is complete with those
/// frames, and `--skip-existing` does the rest.
#[test]
fn first_sigint_finishes_the_frame_in_flight_and_resume_completes() {
    let all = sample_stems();
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    let out_mcap = root.path().join("mcap/depth.mcap");
    let out_mcap_arg = ["--out-mcap", out_mcap.to_str().unwrap()];
    let mut run = Running::spawn(replay_command(&out, &out_mcap_arg));
    let first = run.wait_for_ok_line(&out);
    assert_eq!(first["stem"], all[0].as_str());
    run.signal("INT");
    let output = run.finish();
    assert_interrupted(&output);
    let lines = assert_consistent_tree(&out);
    let k = lines.len();
    assert!(
        (1..all.len()).contains(&k),
        "{k} frame lines after an early SIGINT"
    );
    // Frames that never started have no line: the lines are the first k frames.
    assert_eq!(stems(&lines), all[..k]);
    assert!(lines.iter().all(|l| l["ok"] == Value::Bool(true)));
    // The --json lines on stdout are those same frames.
    let printed: Vec<Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(stems(&printed), all[..k]);
    assert_eq!(out_mcap_stems(&out_mcap), all[..k]);
    assert_no_temporaries(&root.path().join("mcap"));
    let resume = replay_command(&out, &["--skip-existing"]);
    assert_resume_redoes_only_the_rest(resume, &out, &all);
}

/// SIGINT then SIGTERM with several files per frame (two depth formats, preview, points
/// CSV) and `--out-mcap`: exit 130 at once, no temporaries, whatever is under a final name
/// is complete and every ok line has its files; `--skip-existing` then redoes exactly the
/// frames without an ok line (also those whose files made it to disk after the last
/// frames.jsonl rewrite) and writes the whole `--out-mcap`.
#[test]
fn second_signal_exits_at_once_without_temporaries_and_resume_completes() {
    let all = sample_stems();
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    let out_mcap = root.path().join("mcap/depth.mcap");
    let extra = [
        "--format",
        "exr,npy",
        "--preview",
        "--save-points",
        "--out-mcap",
        out_mcap.to_str().unwrap(),
    ];
    let mut run = Running::spawn(replay_command(&out, &extra));
    run.wait_for_ok_line(&out);
    run.interrupt_twice("TERM");
    let output = run.finish();
    assert_second_signal_exit(&output, &out);
    // The --out-mcap file is written whole at the end of a run, so it is absent (or, had
    // the run ended first, complete).
    assert_no_temporaries(&root.path().join("mcap"));
    if out_mcap.exists() {
        out_mcap_stems(&out_mcap);
    }
    let mut resume = extra.to_vec();
    resume.push("--skip-existing");
    assert_resume_redoes_only_the_rest(replay_command(&out, &resume), &out, &all);
    // Skipped frames reach it from their EXRs.
    assert_eq!(out_mcap_stems(&out_mcap), all);
}
