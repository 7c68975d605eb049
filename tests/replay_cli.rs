//! End-to-end tests of `dcomplete replay`: the binary on the two shared sample logs (ROS 2
//! and ROS 1) against their ground truth (spec/io.md 3.11), frames.jsonl's keys (3.8), the
//! `--out-mcap` file read back against the EXRs (3.9), resume, and the usage errors (3.1).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use dcomplete_io::mcap::McapLog;
use dcomplete_io::ros::{self, Wire};
use serde_json::Value;

mod common;
use common::{dcomplete, jsonl, read_exr_y, repo, stderr, tiny_model};

fn shared_mcap(name: &str) -> PathBuf {
    repo().join("../shared/fixtures/mcap").join(name)
}

fn case(name: &str) -> PathBuf {
    repo().join("fixtures/mcap/cases").join(name)
}

/// `dcomplete replay LOG --model tiny -o OUT --threads 2 EXTRA...`.
fn replay(log: &Path, out: &Path, extra: &[&str]) -> Output {
    let (log, out, model) = (
        log.display().to_string(),
        out.display().to_string(),
        tiny_model(),
    );
    let mut args = vec![
        "replay",
        &log,
        "--model",
        &model,
        "-o",
        &out,
        "--threads",
        "2",
    ];
    args.extend_from_slice(extra);
    dcomplete(&args)
}

fn gt(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(shared_mcap(name)).unwrap()).unwrap()
}

/// The (u, v, depth) rows of a `--save-points` CSV, checking its header.
fn read_points(path: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("u,v,depth"), "{}", path.display());
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 3, "{}: {l}", path.display());
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// Same point set (greedy nearest match, no point used twice): u, v within 1e-3 px, depth
/// within 1e-4 m. Returns the max |du|, |dv| and |d depth|.
fn compare_points(label: &str, got: &[[f64; 3]], want: &[Value]) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{label}: point count");
    let mut used = vec![false; got.len()];
    let (mut max_uv, mut max_d) = (0.0f64, 0.0f64);
    for (i, w) in want.iter().enumerate() {
        let w = [
            w["u"].as_f64().unwrap(),
            w["v"].as_f64().unwrap(),
            w["depth"].as_f64().unwrap(),
        ];
        let found = (0..got.len()).find(|&j| {
            !used[j]
                && (got[j][0] - w[0]).abs() <= 1e-3
                && (got[j][1] - w[1]).abs() <= 1e-3
                && (got[j][2] - w[2]).abs() <= 1e-4
        });
        let j = found.unwrap_or_else(|| panic!("{label}: expected point {i} {w:?} not in {got:?}"));
        used[j] = true;
        max_uv = max_uv.max((got[j][0] - w[0]).abs().max((got[j][1] - w[1]).abs()));
        max_d = max_d.max((got[j][2] - w[2]).abs());
    }
    (max_uv, max_d)
}

/// Runs a sample log with --save-points and checks every frame against its gt.json;
/// returns the points per stem.
fn check_sample(
    log: &str,
    gt_name: &str,
    out: &Path,
    extra: &[&str],
) -> BTreeMap<String, Vec<[f64; 3]>> {
    let mut args = vec!["--save-points"];
    args.extend_from_slice(extra);
    let result = replay(&shared_mcap(log), out, &args);
    let err = stderr(&result);
    assert!(result.status.success(), "{log}: {err}");
    let gt = gt(gt_name);
    let frames = gt["frames"].as_array().unwrap();
    let summary = err.lines().last().unwrap();
    assert!(
        // 4 frames without radar and frame 11's empty message; 89 kept points
        summary.starts_with("20 frames (0 failed), 5 without points, 4.5 points per frame, ")
            && summary.ends_with(", 0 messages skipped"),
        "{log}: {summary}"
    );

    let mut all = BTreeMap::new();
    let (mut max_uv, mut max_d, mut checked) = (0.0f64, 0.0f64, 0);
    for f in frames {
        let stem = f["stamp_ns"].as_u64().unwrap().to_string();
        let points = read_points(&out.join(format!("points/{stem}.csv")));
        if f["radar"].is_null() {
            assert!(points.is_empty(), "{log} {stem}: no radar, no points");
        }
        if f["pairing_unambiguous"].as_bool().unwrap() {
            let (uv, d) = compare_points(
                &format!("{log} {stem}"),
                &points,
                f["points"].as_array().unwrap(),
            );
            max_uv = max_uv.max(uv);
            max_d = max_d.max(d);
            checked += 1;
        }
        all.insert(stem, points);
    }
    // 11 paired and 3 unpaired frames are unambiguous (fixtures README)
    assert_eq!(checked, 14, "{log}: unambiguous frames");
    eprintln!("{log}: {checked} frames match the ground truth, max |du|,|dv| {max_uv:.2e} px, max |d depth| {max_d:.2e} m");
    all
}

#[test]
fn ros2_and_ros1_samples_match_the_ground_truth_and_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let ros2 = check_sample(
        "sample_ros2.mcap",
        "sample_ros2.gt.json",
        &dir.path().join("ros2"),
        &[],
    );
    let ros1 = check_sample(
        "sample_ros1.mcap",
        "sample_ros1.gt.json",
        &dir.path().join("ros1"),
        &[],
    );
    assert_eq!(ros2, ros1, "both encodings give the same points");
    let extrinsic = gt("sample_ros2.gt.json")["extrinsic_arg"]
        .as_str()
        .unwrap()
        .to_string();
    let with_extrinsic = check_sample(
        "sample_ros2.mcap",
        "sample_ros2.gt.json",
        &dir.path().join("extrinsic"),
        &["--extrinsic", &extrinsic],
    );
    for (stem, points) in &with_extrinsic {
        let tf = &ros2[stem];
        assert_eq!(points.len(), tf.len(), "{stem}");
        for (a, b) in points.iter().zip(tf) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-9, "{stem}: {a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn frames_jsonl_has_replay_keys_and_out_mcap_depth_equals_the_exrs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out_mcap = dir.path().join("mcap/depth.mcap");
    let result = replay(
        &shared_mcap("sample_ros1.mcap"),
        &out,
        &["--out-mcap", out_mcap.to_str().unwrap(), "--json"],
    );
    assert!(result.status.success(), "{}", stderr(&result));
    let gt = gt("sample_ros1.gt.json");
    let gt_frames = gt["frames"].as_array().unwrap();
    let lines = jsonl(&out);
    assert_eq!(lines.len(), 20);
    let stdout = String::from_utf8(result.stdout).unwrap();
    assert_eq!(
        stdout.lines().count(),
        20,
        "--json prints one line per frame"
    );

    let mut previous = 0;
    for (line, want) in lines.iter().zip(gt_frames) {
        let stamp = line["stamp_ns"].as_i64().unwrap();
        assert!(stamp > previous, "sorted by stamp");
        previous = stamp;
        assert_eq!(line["stamp_ns"].as_u64(), want["stamp_ns"].as_u64());
        assert_eq!(line["log_time_ns"].as_u64(), want["log_time_ns"].as_u64());
        assert_eq!(line["stem"], stamp.to_string());
        assert_eq!(line["ok"], true);
        assert_eq!(line["file"], format!("depth/{stamp}.exr"));
        assert_eq!(line["image_topic"], gt["image_topic"]);
        assert_eq!(line["points_topic"], gt["points_topic"]);
        assert_eq!(line["pairing_unambiguous"], want["pairing_unambiguous"]);
        for key in ["image", "dataset", "points_file", "points_format"] {
            assert!(line[key].is_null(), "{key}");
        }
        assert!(line.get("tf_error").is_none());
        assert_eq!(
            (line["width"].as_u64(), line["height"].as_u64()),
            (Some(320), Some(240))
        );
        let kept = want["points"].as_array().unwrap().len() as u64;
        assert_eq!(line["points_read"].as_u64(), Some(kept));
        match want["radar"].as_object() {
            None => {
                assert!(line["radar_stamp_ns"].is_null() && line["dt_ms"].is_null());
                assert_eq!(line["points_in"], 0);
            }
            Some(radar) => {
                assert_eq!(line["radar_stamp_ns"].as_u64(), radar["stamp_ns"].as_u64());
                let dt = radar["dt_ns"].as_i64().unwrap() as f64 / 1e6;
                assert_eq!(line["dt_ms"].as_f64(), Some(dt));
                assert_eq!(line["points_in"], radar["points_in_message"]);
                assert_eq!(line["dropped"], radar["dropped"]);
            }
        }
        // points_dropped counts both stages
        let replay_drops: u64 = line["dropped"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        let pipeline_drops: u64 = line["drop_reasons"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(
            line["points_dropped"].as_u64(),
            Some(replay_drops + pipeline_drops)
        );
        assert_eq!(line["points_used"].as_u64().unwrap() + pipeline_drops, kept);
        for phase in ["read", "preprocess", "network", "postprocess", "write"] {
            assert!(
                line["latency_phases_ms"][phase].as_f64().is_some(),
                "{phase}"
            );
        }
    }
    // frame 14 drops one point of each kind, with the warnings named in io.md 3.8
    let frame14 = &lines[14];
    let warnings: Vec<&str> = frame14["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    for reason in ["nonfinite", "zero", "behind", "fold", "outside"] {
        assert!(
            warnings.contains(&format!("dropped_{reason}: 1 point(s)").as_str()),
            "{warnings:?}"
        );
    }

    // --out-mcap: each depth image equals its EXR bit for bit
    let log = McapLog::open(&out_mcap).unwrap();
    let depth = log.messages("/dcomplete/depth").unwrap();
    let infos = log.messages("/dcomplete/camera_info").unwrap();
    assert_eq!((depth.len(), infos.len()), (20, 20));
    for (msg, line) in depth.iter().zip(&lines) {
        let image = ros::decode_image_msg(&msg.data, Wire::Cdr).unwrap();
        let stamp = image.header.stamp_ns;
        assert_eq!(stamp, line["stamp_ns"].as_i64().unwrap());
        assert_eq!(msg.log_time, line["log_time_ns"].as_u64().unwrap());
        assert_eq!(image.encoding, "32FC1");
        assert_eq!(image.header.frame_id, gt["image_frame"]);
        let (w, h, exr) = read_exr_y(&out.join(format!("depth/{stamp}.exr")));
        assert_eq!((image.width as usize, image.height as usize), (w, h));
        assert_eq!(image.step as usize, 4 * w);
        let values: Vec<u32> = image
            .data
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(values.len(), exr.len());
        for (i, (a, b)) in values.iter().zip(&exr).enumerate() {
            assert_eq!(
                *a,
                b.to_bits(),
                "{stamp}: pixel {i} differs: {:e} vs EXR {b:e}",
                f32::from_bits(*a)
            );
        }
    }
    assert!(
        std::fs::read_dir(dir.path().join("mcap"))
            .unwrap()
            .all(|e| !e.unwrap().file_name().to_string_lossy().starts_with('.')),
        "no temporary left beside --out-mcap"
    );
}

#[test]
fn skip_existing_resumes_and_keeps_the_out_mcap_complete() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let log = shared_mcap("sample_ros2.mcap");
    let first = replay(&log, &out, &["--save-points"]);
    assert!(first.status.success(), "{}", stderr(&first));
    let before = jsonl(&out);
    // one frame lost its CSV, one failed line: both run again
    let lost = before[3]["stem"].as_str().unwrap().to_string();
    std::fs::remove_file(out.join(format!("points/{lost}.csv"))).unwrap();
    std::fs::write(out.join("depth/.x.exr.tmp-1-1"), b"stale").unwrap();
    let out_mcap = dir.path().join("depth.mcap");
    let second = replay(
        &log,
        &out,
        &[
            "--save-points",
            "--skip-existing",
            "--out-mcap",
            out_mcap.to_str().unwrap(),
        ],
    );
    let err = stderr(&second);
    assert!(second.status.success(), "{err}");
    assert!(
        err.lines()
            .last()
            .unwrap()
            .starts_with("20 frames (0 failed, 19 skipped)"),
        "{err}"
    );
    assert!(
        !out.join("depth/.x.exr.tmp-1-1").exists(),
        "stale temporary removed"
    );
    let after = jsonl(&out);
    assert_eq!(after.len(), 20);
    for (a, b) in before.iter().zip(&after) {
        if a["stem"] != lost.as_str() {
            assert_eq!(a, b, "kept lines unchanged");
        }
    }
    assert!(out.join(format!("points/{lost}.csv")).is_file());
    // skipped frames reach the --out-mcap too, from their EXRs
    let depth = McapLog::open(&out_mcap)
        .unwrap()
        .messages("/dcomplete/depth")
        .unwrap();
    assert_eq!(depth.len(), 20);
    for msg in &depth {
        let image = ros::decode_image_msg(&msg.data, Wire::Cdr).unwrap();
        let (_, _, exr) = read_exr_y(&out.join(format!("depth/{}.exr", image.header.stamp_ns)));
        let bytes: Vec<u8> = exr.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(bytes == image.data, "{}", image.header.stamp_ns);
    }
}

#[test]
fn bad_image_with_skip_bad_fails_its_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let log = case("bad_messages.mcap");
    let stopped = replay(&log, &out, &[]);
    assert_eq!(stopped.status.code(), Some(1), "{}", stderr(&stopped));
    assert!(
        stderr(&stopped).contains("does not decode: field \"z\""),
        "{}",
        stderr(&stopped)
    );

    let result = replay(&log, &out, &["--skip-bad"]);
    let err = stderr(&result);
    assert_eq!(result.status.code(), Some(1), "a failed frame: {err}");
    assert!(err.contains("warning: skipped: /radar/points"), "{err}");
    let summary = err.lines().last().unwrap();
    assert!(
        summary.starts_with("4 frames (1 failed)") && summary.ends_with(", 2 messages skipped"),
        "{summary}"
    );
    let lines = jsonl(&out);
    assert_eq!(lines.len(), 4);
    let failed: Vec<&Value> = lines.iter().filter(|l| l["ok"] == false).collect();
    assert_eq!(failed.len(), 1);
    let error = failed[0]["error"].as_str().unwrap();
    assert!(error.contains("data has 100 bytes"), "{error}");
    assert!(failed[0]["file"].is_null());
    assert_eq!(failed[0]["outputs"], serde_json::json!({}));
}

/// Runs with `extra`, expecting status 2 and `want` in stderr.
fn expect_usage_error(log: &Path, extra: &[&str], want: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let result = replay(log, &out, extra);
    let err = stderr(&result);
    assert_eq!(result.status.code(), Some(2), "{extra:?}: {err}");
    assert!(err.contains(want), "{extra:?}: expected {want:?} in {err}");
    assert!(!out.join("frames.jsonl").exists(), "nothing processed");
}

#[test]
fn usage_and_selection_errors_exit_2() {
    let two = case("two_cameras.mcap");
    expect_usage_error(
        &two,
        &[],
        &format!(
            "error: {} has 2 image topics; choose one with --image-topic:\n  \
             /cam0/image_raw  sensor_msgs/msg/Image  3 messages\n  \
             /cam1/image_raw  sensor_msgs/msg/Image  3 messages\n",
            two.display()
        ),
    );
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(case("expected.json")).unwrap()).unwrap();
    let no_tf = expected["no_tf.mcap"]["error"].as_str().unwrap();
    assert!(
        no_tf.contains("give the extrinsic with --extrinsic"),
        "{no_tf}"
    );
    expect_usage_error(&case("no_tf.mcap"), &[], &format!("error: {no_tf}\n"));

    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a log\n").unwrap();
    expect_usage_error(
        &text,
        &[],
        &format!("error: {}: not an MCAP file", text.display()),
    );
    expect_usage_error(&dir.path().join("missing.mcap"), &[], "missing.mcap");

    let sample = shared_mcap("sample_ros2.mcap");
    expect_usage_error(
        &sample,
        &["--extrinsic", "1,2,3"],
        "--extrinsic \"1,2,3\": 3 values",
    );
    expect_usage_error(
        &sample,
        &["--extrinsic", "-1,0,0,0,0,0,0"],
        "quaternion norm below 1e-6",
    );
    expect_usage_error(&sample, &["--max-dt", "-0.1"], "--max-dt -0.1");
    expect_usage_error(&sample, &["--tf-tolerance", "inf"], "--tf-tolerance inf");
    expect_usage_error(&sample, &["--image-topic", "/nope"], "/nope");
    expect_usage_error(&sample, &["--camera-model", "pinhole"], "pinhole");
    expect_usage_error(&sample, &["--format", "tiff"], "tiff");
}
