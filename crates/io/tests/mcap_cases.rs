//! Replay reading on the generated logs of fixtures/mcap/cases (tools/make_mcap_cases.py):
//! tf chains with a moving intermediate edge, packed layouts, row padding, distortion models,
//! unchunked / lz4 / ROS 1 files, truncation, selection and tf errors, bad messages.

use std::path::{Path, PathBuf};

use dcomplete_io::mcap::{Error, McapReplay, ReplayFrame, ReplayOptions};
use serde_json::Value;

fn case(name: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/mcap/cases"
    ))
    .join(name)
}

fn expected(name: &str) -> Value {
    let text = std::fs::read_to_string(case("expected.json")).unwrap();
    let all: Value = serde_json::from_str(&text).unwrap();
    all[name].clone()
}

fn open(name: &str, opts: ReplayOptions) -> Result<McapReplay, Error> {
    McapReplay::open(&case(name), opts)
}

fn all_frames(replay: &McapReplay) -> Vec<ReplayFrame> {
    replay.frames().map(|f| f.unwrap()).collect()
}

/// Compares one frame with its expected pairing, drops and points (in order); returns the
/// max pixel and depth differences.
fn check_frame(label: &str, f: &ReplayFrame, w: &Value) -> (f64, f64) {
    assert_eq!(f.stamp_ns, w["stamp_ns"].as_i64().unwrap(), "{label}");
    assert_eq!(f.radar_stamp_ns, w["radar_stamp_ns"].as_i64(), "{label}");
    assert!(f.tf_error.is_none(), "{label}: {:?}", f.tf_error);
    assert_eq!(
        f.points_in as u64,
        w["points_in"].as_u64().unwrap(),
        "{label}"
    );
    let d = &w["dropped"];
    let got = [
        f.dropped.nonfinite,
        f.dropped.zero,
        f.dropped.behind,
        f.dropped.fold,
        f.dropped.outside,
    ];
    let want =
        ["nonfinite", "zero", "behind", "fold", "outside"].map(|k| d[k].as_u64().unwrap() as usize);
    assert_eq!(got, want, "{label}: drops");
    let pts = w["points"].as_array().unwrap();
    assert_eq!(f.points.len(), pts.len(), "{label}");
    let (mut px, mut dz) = (0.0f64, 0.0f64);
    for (k, (p, q)) in f.points.iter().zip(pts).enumerate() {
        let q: Vec<f64> = q
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let (eu, ev, ed) = (
            (p[0] - q[0]).abs(),
            (p[1] - q[1]).abs(),
            (p[2] - q[2]).abs(),
        );
        assert!(
            eu < 1e-6 && ev < 1e-6 && ed < 1e-9,
            "{label}: point {k} {p:?} vs {q:?}"
        );
        px = px.max(eu).max(ev);
        dz = dz.max(ed);
    }
    (px, dz)
}

fn check_frames(name: &str, frames: &[ReplayFrame]) {
    let want = expected(name);
    let want = want["frames"].as_array().unwrap();
    assert_eq!(frames.len(), want.len(), "{name}");
    let (mut px, mut dz) = (0.0f64, 0.0f64);
    for (i, (f, w)) in frames.iter().zip(want).enumerate() {
        let (a, b) = check_frame(&format!("{name} frame {i}"), f, w);
        px = px.max(a);
        dz = dz.max(b);
    }
    println!("{name}: max |du|,|dv| = {px:e} px, max |ddepth| = {dz:e} m");
}

#[test]
fn tf_chain_with_moving_intermediate_edge_and_packed_points() {
    let replay = open("chain_packed.mcap", ReplayOptions::default()).unwrap();
    assert!(replay.indexed());
    assert_eq!(replay.image_topic(), "/cam/image_raw");
    assert_eq!(replay.points_topic(), "/lidar/points");
    let frames = all_frames(&replay);
    check_frames("chain_packed.mcap", &frames);
    // rows were padded by 5 bytes: the decoded image is 64 x 48 x 3 of real pixels
    assert_eq!((frames[0].image.width, frames[0].image.height), (64, 48));
    assert_eq!(frames[0].image.rgb8.len(), 64 * 48 * 3);
    // the moving pan edge is interpolated: without tolerance past the samples it still works
    // because every frame lies between two samples
    let strict = ReplayOptions {
        tf_tolerance: 0.0,
        ..ReplayOptions::default()
    };
    check_frames(
        "chain_packed.mcap",
        &all_frames(&open("chain_packed.mcap", strict).unwrap()),
    );
}

#[test]
fn truncated_file_keeps_complete_chunks() {
    let want = expected("truncated.mcap");
    let replay = open("truncated.mcap", ReplayOptions::default()).unwrap();
    assert!(!replay.indexed());
    let text = format!(
        "log truncated at byte {}: read {} messages, the rest is lost",
        want["cut"], want["messages_read"]
    );
    let warnings = replay.take_warnings();
    assert!(
        warnings.iter().any(|w| w.ends_with(&text)),
        "{warnings:?} lacks {text}"
    );
    // the tf samples after the cut are lost: with no tf tolerance the frames past the last
    // sample read fail their lookup, the others are exactly those of the complete log
    let strict = ReplayOptions {
        tf_tolerance: 0.0,
        ..ReplayOptions::default()
    };
    let frames = all_frames(&open("truncated.mcap", strict).unwrap());
    let full = expected("chain_packed.mcap");
    let (mut same, mut tf_failed) = (0, 0);
    for (i, f) in frames.iter().enumerate() {
        match &f.tf_error {
            Some(e) => {
                assert!(e.contains("base_link -> pan"), "{e}");
                assert!(f.points.is_empty());
                tf_failed += 1;
            }
            None => {
                check_frame(&format!("truncated frame {i}"), f, &full["frames"][i]);
                same += 1;
            }
        }
    }
    assert!(same > 0 && tf_failed > 0, "{same} same, {tf_failed} failed");
}

#[test]
fn unchunked_file_with_legacy_cloud_equidistant_and_stamp0() {
    let replay = open("unchunked.mcap", ReplayOptions::default()).unwrap();
    assert!(!replay.indexed());
    let frames = all_frames(&replay);
    check_frames("unchunked.mcap", &frames);
    let warnings = replay.take_warnings();
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("/front/image_raw: header stamp 0")),
        "{warnings:?}"
    );
    assert!(
        warnings.iter().all(|w| !w.contains("truncated")),
        "{warnings:?}"
    );
    // bgr8: the stored bytes are B, G, R
    assert_eq!(frames[0].image.width, 40);
}

#[test]
fn ros1_lz4_binned_mono16_big_endian_cloud() {
    let replay = open("ros1_lz4.mcap", ReplayOptions::default()).unwrap();
    let frames = all_frames(&replay);
    check_frames("ros1_lz4.mcap", &frames);
    let want: Vec<f64> = expected("ros1_lz4.mcap")["intrinsics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let i = frames[0].intrinsics;
    assert_eq!(vec![i.fx, i.fy, i.cx, i.cy], want);
    assert_eq!((i.width, i.height), (32, 24));
    let img = &frames[0].image;
    assert!(img.rgb.iter().all(|v| (0.0..=1.0).contains(v)));
    assert_eq!(img.rgb[0], img.rgb[1], "grey replicated");
}

#[test]
fn several_image_topics_are_listed() {
    let path = case("two_cameras.mcap");
    let e = open("two_cameras.mcap", ReplayOptions::default())
        .err()
        .unwrap();
    assert_eq!(e.exit_code(), 2);
    assert_eq!(
        e.to_string(),
        format!(
            "{} has 2 image topics; choose one with --image-topic:\n  \
             /cam0/image_raw  sensor_msgs/msg/Image  3 messages\n  \
             /cam1/image_raw  sensor_msgs/msg/Image  3 messages",
            path.display()
        )
    );
    // a repeated stamp gets the output name <stamp>-1
    let opts = ReplayOptions {
        image_topic: Some("/cam0/image_raw".into()),
        ..ReplayOptions::default()
    };
    let replay = McapReplay::open(&path, opts).unwrap();
    let stems: Vec<String> = all_frames(&replay).into_iter().map(|f| f.stem).collect();
    let want: Vec<String> = expected("two_cameras.mcap")["cam0_stems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(stems, want);
    assert!(replay
        .take_warnings()
        .iter()
        .any(|w| w.contains("repeated")));
    // choosing the image picks the camera_info of its namespace
    let opts = ReplayOptions {
        image_topic: Some("/cam1/image_raw".into()),
        ..ReplayOptions::default()
    };
    let replay = McapReplay::open(&path, opts).unwrap();
    assert_eq!(replay.camera_info_topic(), Some("/cam1/camera_info"));
    assert_eq!(all_frames(&replay).len(), 3);
    // a depth topic can still be chosen, and then fails per frame on its encoding (its
    // namespace /cam1/depth has no camera_info: that one is chosen explicitly)
    let opts = ReplayOptions {
        image_topic: Some("/cam1/depth/image_raw".into()),
        camera_info_topic: Some("/cam1/camera_info".into()),
        ..ReplayOptions::default()
    };
    let replay = McapReplay::open(&path, opts).unwrap();
    let e = replay.frames().next().unwrap().err().unwrap().to_string();
    assert!(
        e.ends_with("does not decode: unsupported image encoding 32FC1"),
        "{e}"
    );
}

#[test]
fn missing_extrinsic_lists_frames_and_edges() {
    let e = open("no_tf.mcap", ReplayOptions::default()).err().unwrap();
    assert_eq!(e.exit_code(), 2);
    assert_eq!(
        e.to_string(),
        expected("no_tf.mcap")["error"].as_str().unwrap()
    );
    let opts = ReplayOptions {
        extrinsic: Some("0,0,0,0.5,-0.5,0.5,0.5".parse().unwrap()),
        ..ReplayOptions::default()
    };
    let frames = all_frames(&open("no_tf.mcap", opts).unwrap());
    // radar (5, 0, 0.1) seen by an optical frame at the same origin: depth 5
    assert_eq!(frames[0].points.len(), 1);
    assert!((frames[0].points[0][2] - 5.0).abs() < 1e-6);
}

#[test]
fn bad_messages_stop_the_run_or_are_skipped() {
    let want = expected("bad_messages.mcap");
    let e = open("bad_messages.mcap", ReplayOptions::default())
        .err()
        .unwrap();
    assert_eq!(e.exit_code(), 1);
    let text = e.to_string();
    let head = format!(
        "/radar/points (sensor_msgs/msg/PointCloud2): message at log time {} (chunk at byte ",
        want["bad_radar_log_time"]
    );
    assert!(text.starts_with(&head), "{text}");
    assert!(
        text.ends_with(" of the chunk) does not decode: field \"z\": offset 30 + 4 bytes exceeds point_step 32"),
        "{text}"
    );

    let opts = ReplayOptions {
        skip_bad: true,
        ..ReplayOptions::default()
    };
    let replay = open("bad_messages.mcap", opts).unwrap();
    assert_eq!(replay.skipped_messages(), 1);
    assert!(replay
        .take_warnings()
        .iter()
        .any(|w| w.starts_with("skipped: /radar/points")));
    let frames: Vec<_> = replay.frames().collect();
    assert_eq!(frames.len(), 4);
    let bad = frames[2].as_ref().err().unwrap().to_string();
    assert!(
        bad.contains(&format!(
            "message at log time {}",
            want["bad_image_log_time"]
        )),
        "{bad}"
    );
    assert!(bad.contains("data has 100 bytes"), "{bad}");
    assert_eq!(replay.skipped_messages(), 2);
    // the bad radar message is out of pairing: its image has no points
    let f1 = frames[1].as_ref().unwrap();
    assert_eq!((f1.radar_stamp_ns, f1.points.len()), (None, 0));
    assert_eq!(frames[0].as_ref().unwrap().points.len(), 1);
}

/// Damaged copies of every case and sample log: reading never panics.
#[test]
fn damaged_logs_never_panic() {
    let shared = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/mcap/sample_ros1.mcap"
    ));
    let files = [
        case("chain_packed.mcap"),
        case("unchunked.mcap"),
        case("ros1_lz4.mcap"),
        shared.to_path_buf(),
    ];
    let dir = tempfile::tempdir().unwrap();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut opened, mut failed) = (0, 0);
    for file in &files {
        let original = std::fs::read(file).unwrap();
        for trial in 0..40 {
            let mut bytes = original.clone();
            if trial % 2 == 0 {
                bytes.truncate((next() as usize) % bytes.len());
            } else {
                for _ in 0..1 + trial % 7 {
                    let at = (next() as usize) % bytes.len();
                    bytes[at] ^= 1 << (next() % 8);
                }
            }
            let path = dir.path().join("damaged.mcap");
            std::fs::write(&path, &bytes).unwrap();
            for skip_bad in [false, true] {
                let opts = ReplayOptions {
                    skip_bad,
                    ..ReplayOptions::default()
                };
                match McapReplay::open(&path, opts) {
                    Ok(r) => {
                        opened += 1;
                        for f in r.frames() {
                            let _ = f.map(|f| f.points.len());
                        }
                    }
                    Err(e) => {
                        failed += 1;
                        assert!(!e.to_string().is_empty());
                    }
                }
            }
        }
    }
    println!("damaged logs: {opened} opened, {failed} refused");
    assert!(opened > 0 && failed > 0);
}

/// File offset of the first chunk whose records hold `topic` messages, from the summary.
fn chunk_with(bytes: &[u8], topic: &str) -> u64 {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let id = summary
        .channels
        .values()
        .find(|c| c.topic == topic)
        .unwrap()
        .id;
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    chunks
        .iter()
        .find(|c| c.message_index_offsets.contains_key(&id))
        .unwrap()
        .chunk_start_offset
}

/// Chunk damage (spec/io.md 2.1): an error naming the chunk's byte offset, or with
/// `--skip-bad` a warning and the chunk's messages left out; on both container paths.
#[test]
fn damaged_chunks_are_errors_or_skipped() {
    let original = std::fs::read(case("chain_packed.mcap")).unwrap();
    let chunk = chunk_with(&original, "/lidar/points") as usize;
    // Chunk body: message start/end (16), uncompressed size (8), uncompressed CRC (4), then
    // the compression string (u32 length + bytes).
    let crc_at = chunk + 9 + 24;
    let name_at = crc_at + 4 + 4;
    assert_eq!(&original[name_at..name_at + 4], b"zstd");
    let dir = tempfile::tempdir().unwrap();
    for (what, edit, reason) in [
        ("crc", crc_at, "chunk CRC mismatch"),
        (
            "compression",
            name_at + 3,
            "unsupported chunk compression \"zstx\"",
        ),
    ] {
        for streamed in [false, true] {
            let mut bytes = original.clone();
            bytes[edit] = if what == "crc" {
                bytes[edit] ^ 0x55
            } else {
                b'x'
            };
            if streamed {
                let n = bytes.len();
                bytes[n - 1] ^= 0xff; // unreadable end magic: the streaming path
            }
            let path = dir.path().join(format!("{what}-{streamed}.mcap"));
            std::fs::write(&path, &bytes).unwrap();
            let e = McapReplay::open(&path, ReplayOptions::default())
                .err()
                .unwrap()
                .to_string();
            assert!(
                e.contains(&format!("chunk at byte {chunk}")) && e.contains(reason),
                "{what} {streamed}: {e}"
            );
            let opts = ReplayOptions {
                skip_bad: true,
                ..ReplayOptions::default()
            };
            let replay = McapReplay::open(&path, opts).unwrap();
            assert_eq!(replay.indexed(), !streamed);
            assert!(replay.skipped_messages() >= 1);
            let warnings = replay.take_warnings();
            let about: Vec<_> = warnings
                .iter()
                .filter(|w| w.contains(&format!("chunk at byte {chunk}")))
                .collect();
            assert_eq!(
                about.len(),
                1,
                "{what} {streamed}: one warning per chunk: {warnings:?}"
            );
            // frames whose images lie in other chunks still come out
            assert!(replay.frames().any(|f| f.is_ok()), "{what} {streamed}");
        }
    }
}
