//! Replay's reading side against the shared fixtures `sample_ros2.mcap` / `sample_ros1.mcap`
//! and their ground truth (spec/io.md 3.11, fixtures/mcap/README.md).

use std::path::{Path, PathBuf};

use dcomplete_io::mcap::{McapReplay, ReplayFrame, ReplayOptions};
use serde_json::Value;

fn shared(name: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/mcap"
    ))
    .join(name)
}

fn gt(name: &str) -> Value {
    let text = std::fs::read_to_string(shared(name)).expect("ground truth readable");
    serde_json::from_str(&text).expect("ground truth is JSON")
}

fn frames(path: &Path, opts: ReplayOptions) -> (McapReplay, Vec<ReplayFrame>) {
    let replay =
        McapReplay::open(path, opts).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    let frames = replay.frames().map(|f| f.expect("frame decodes")).collect();
    (replay, frames)
}

/// Compares kept points with the ground truth as sets; returns (max |du|,|dv|, max |ddepth|).
fn compare_points(label: &str, got: &[[f64; 3]], want: &[Value]) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{label}: point count");
    let (mut max_px, mut max_d) = (0.0f64, 0.0f64);
    let mut used = vec![false; got.len()];
    for (k, w) in want.iter().enumerate() {
        let (u, v, d) = (
            w["u"].as_f64().unwrap(),
            w["v"].as_f64().unwrap(),
            w["depth"].as_f64().unwrap(),
        );
        let hit = got.iter().enumerate().find(|(i, p)| {
            !used[*i]
                && (p[0] - u).abs() <= 1e-3
                && (p[1] - v).abs() <= 1e-3
                && (p[2] - d).abs() <= 1e-4
        });
        let Some((i, p)) = hit else {
            panic!("{label}: ground-truth point {k} ({u}, {v}, {d}) has no match in {got:?}");
        };
        used[i] = true;
        max_px = max_px.max((p[0] - u).abs()).max((p[1] - v).abs());
        max_d = max_d.max((p[2] - d).abs());
    }
    (max_px, max_d)
}

fn check_against_gt(file: &str, gt_file: &str, opts: ReplayOptions) -> Vec<ReplayFrame> {
    let gt = gt(gt_file);
    let (replay, frames) = frames(&shared(file), opts);
    assert_eq!(replay.image_topic(), gt["image_topic"].as_str().unwrap());
    assert_eq!(replay.points_topic(), gt["points_topic"].as_str().unwrap());
    assert_eq!(replay.camera_info_topic(), gt["camera_info_topic"].as_str());
    let want = gt["frames"].as_array().unwrap();
    assert_eq!(frames.len(), want.len(), "{file}: frame count");
    let (mut max_px, mut max_d, mut compared) = (0.0f64, 0.0f64, 0);
    for (f, w) in frames.iter().zip(want) {
        let label = format!("{file} frame {}", w["index"]);
        assert_eq!(f.stamp_ns, w["stamp_ns"].as_i64().unwrap(), "{label}");
        assert_eq!(f.stem, f.stamp_ns.to_string());
        assert_eq!(f.log_time_ns, w["log_time_ns"].as_i64().unwrap(), "{label}");
        assert_eq!(
            f.pairing_unambiguous,
            w["pairing_unambiguous"].as_bool().unwrap(),
            "{label}"
        );
        assert_eq!((f.image.width, f.image.height), (320, 240));
        assert!(f.tf_error.is_none(), "{label}: {:?}", f.tf_error);
        match &w["radar"] {
            Value::Null => {
                assert_eq!(f.radar_stamp_ns, None, "{label}");
                assert!(f.points.is_empty() && f.points_in == 0, "{label}");
            }
            r => {
                assert_eq!(f.radar_stamp_ns, r["stamp_ns"].as_i64(), "{label}");
                let dt = r["dt_ns"].as_i64().unwrap();
                assert_eq!(f.dt_ms, Some(dt as f64 / 1e6), "{label}");
                assert_eq!(
                    f.points_in as u64,
                    r["points_in_message"].as_u64().unwrap(),
                    "{label}"
                );
                let d = &r["dropped"];
                let dropped = [
                    f.dropped.nonfinite,
                    f.dropped.zero,
                    f.dropped.behind,
                    f.dropped.fold,
                    f.dropped.outside,
                ];
                let want_dropped = ["nonfinite", "zero", "behind", "fold", "outside"]
                    .map(|k| d[k].as_u64().unwrap() as usize);
                assert_eq!(dropped, want_dropped, "{label}");
            }
        }
        // every frame's points are compared (the unambiguous ones are the acceptance set;
        // the ambiguous ones follow the same rules here)
        let (px, d) = compare_points(&label, &f.points, w["points"].as_array().unwrap());
        max_px = max_px.max(px);
        max_d = max_d.max(d);
        compared += f.points.len();
    }
    println!(
        "{file}: {compared} points, max |du|,|dv| = {max_px:e} px, max |ddepth| = {max_d:e} m"
    );
    frames
}

#[test]
fn ros2_sample_matches_ground_truth() {
    let frames = check_against_gt(
        "sample_ros2.mcap",
        "sample_ros2.gt.json",
        ReplayOptions::default(),
    );
    let kept: usize = frames.iter().map(|f| f.points.len()).sum();
    assert_eq!(kept, 89);
}

#[test]
fn ros1_sample_matches_ground_truth_and_ros2() {
    let ros1 = check_against_gt(
        "sample_ros1.mcap",
        "sample_ros1.gt.json",
        ReplayOptions::default(),
    );
    let (_, ros2) = frames(&shared("sample_ros2.mcap"), ReplayOptions::default());
    for (a, b) in ros1.iter().zip(&ros2) {
        assert_eq!(a.stamp_ns, b.stamp_ns);
        assert_eq!(
            a.points, b.points,
            "frame {}: ros1 and ros2 points differ",
            a.stem
        );
        assert_eq!(
            a.image, b.image,
            "frame {}: same JPEG bytes must decode equally",
            a.stem
        );
        assert_eq!(a.intrinsics, b.intrinsics);
    }
}

#[test]
fn extrinsic_option_gives_the_same_points() {
    for (file, gt_file) in [
        ("sample_ros2.mcap", "sample_ros2.gt.json"),
        ("sample_ros1.mcap", "sample_ros1.gt.json"),
    ] {
        let arg = gt(gt_file)["extrinsic_arg"].as_str().unwrap().to_string();
        let opts = ReplayOptions {
            extrinsic: Some(arg.parse().unwrap()),
            ..ReplayOptions::default()
        };
        check_against_gt(file, gt_file, opts);
    }
}

#[test]
fn intrinsics_follow_camera_info() {
    let (replay, frames) = frames(&shared("sample_ros2.mcap"), ReplayOptions::default());
    let i = frames[0].intrinsics;
    assert_eq!(
        (i.fx, i.fy, i.cx, i.cy, i.skew),
        (262.5, 261.8, 158.7, 121.3, 0.0)
    );
    assert!(replay.indexed());
    let (a, b) = replay.time_span();
    assert!(a >= 1_700_000_000_000_000_000 && b > a);
}

/// A copy of a fixture with its bytes changed, in a temporary directory.
fn altered(file: &str, edit: impl FnOnce(&mut Vec<u8>)) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(shared(file)).unwrap();
    edit(&mut bytes);
    let path = dir.path().join(file);
    std::fs::write(&path, bytes).unwrap();
    (dir, path)
}

#[test]
fn streaming_path_gives_identical_frames() {
    for file in ["sample_ros2.mcap", "sample_ros1.mcap"] {
        // a damaged end magic makes the summary unreadable: the file is streamed (Data End
        // is still there, so nothing is lost)
        let (_dir, path) = altered(file, |b| {
            let n = b.len();
            b[n - 1] ^= 0xff;
        });
        let (streamed, s) = frames(&path, ReplayOptions::default());
        assert!(!streamed.indexed());
        assert!(streamed
            .take_warnings()
            .iter()
            .all(|w| !w.contains("truncated")));
        let (indexed, i) = frames(&shared(file), ReplayOptions::default());
        assert!(indexed.indexed());
        assert_eq!(s.len(), i.len());
        for (a, b) in s.iter().zip(&i) {
            assert_eq!(
                (a.stamp_ns, &a.points, a.dropped),
                (b.stamp_ns, &b.points, b.dropped)
            );
            assert_eq!(a.image, b.image);
        }
    }
}

#[test]
fn truncated_log_is_read_up_to_the_last_complete_chunk() {
    let (_dir, path) = altered("sample_ros2.mcap", |b| b.truncate(150_000));
    let replay = McapReplay::open(&path, ReplayOptions::default()).unwrap();
    let warnings = replay.take_warnings();
    assert!(
        warnings
            .iter()
            .any(|w| w
                .ends_with("log truncated at byte 150000: read 104 messages, the rest is lost")),
        "{warnings:?}"
    );
    let frames: Vec<_> = replay.frames().collect::<Result<_, _>>().unwrap();
    assert!(
        !frames.is_empty() && frames.len() < 20,
        "{} frames",
        frames.len()
    );
    // the frames read are the first ones of the full log, with the same points
    let (_, full) = self::frames(&shared("sample_ros2.mcap"), ReplayOptions::default());
    for f in &frames {
        let g = full.iter().find(|g| g.stamp_ns == f.stamp_ns).unwrap();
        if f.radar_stamp_ns == g.radar_stamp_ns {
            assert_eq!(f.points, g.points);
        }
    }
}

#[test]
fn not_an_mcap_file() {
    let (_dir, path) = altered("sample_ros2.mcap", |b| b[0] = b'X');
    let e = McapReplay::open(&path, ReplayOptions::default())
        .err()
        .unwrap();
    assert!(e.to_string().ends_with(": not an MCAP file"), "{e}");
    assert_eq!(e.exit_code(), 2);
}

#[test]
fn explicit_topics_are_checked() {
    let opts = ReplayOptions {
        image_topic: Some("/nope".into()),
        ..ReplayOptions::default()
    };
    let e = McapReplay::open(&shared("sample_ros2.mcap"), opts)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("/nope") && e.contains("/camera/color/image_raw/compressed"),
        "{e}"
    );
    let opts = ReplayOptions {
        image_topic: Some("/radar/points".into()),
        ..ReplayOptions::default()
    };
    let e = McapReplay::open(&shared("sample_ros2.mcap"), opts)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("sensor_msgs/msg/PointCloud2"), "{e}");
}

#[test]
fn intrinsics_option_replaces_camera_info() {
    use dcomplete_io::camera::{Distortion, Intrinsics};
    // the fixture camera given at twice the resolution: scaled back to 320 x 240
    let (fx, fy, cx, cy) = (262.5, 261.8, 158.7, 121.3);
    let intr = Intrinsics {
        fx: 2.0 * fx,
        fy: 2.0 * fy,
        cx: (cx + 0.5) * 2.0 - 0.5,
        cy: (cy + 0.5) * 2.0 - 0.5,
        skew: 0.0,
        width: 640,
        height: 480,
        distortion: Distortion::PlumbBob([-0.21, 0.045, 0.0012, -0.0008, -0.004]),
    };
    let opts = ReplayOptions {
        intrinsics: Some(intr),
        ..ReplayOptions::default()
    };
    let (replay, frames) = frames(&shared("sample_ros2.mcap"), opts);
    assert_eq!(replay.camera_info_topic(), None);
    let i = frames[0].intrinsics;
    assert_eq!((i.width, i.height), (320, 240));
    assert!((i.fx - fx).abs() < 1e-12 && (i.cx - cx).abs() < 1e-12 && (i.cy - cy).abs() < 1e-12);
    let want = gt("sample_ros2.gt.json");
    for (f, w) in frames.iter().zip(want["frames"].as_array().unwrap()) {
        compare_points(&f.stem, &f.points, w["points"].as_array().unwrap());
    }
    // /dcomplete/camera_info is built from the intrinsics: plumb_bob with its D, P = [K | 0]
    let ci = &frames[0].depth_camera_info;
    assert_eq!(ci.distortion_model, "plumb_bob");
    assert_eq!(ci.d, vec![-0.21, 0.045, 0.0012, -0.0008, -0.004]);
    assert_eq!(ci.p[0], i.fx);
    assert_eq!(ci.header, frames[0].header);
}

#[test]
fn replay_can_be_shared_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<McapReplay>();
    assert_send_sync::<ReplayFrame>();
}
