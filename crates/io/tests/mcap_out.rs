//! `--out-mcap` (spec/io.md 3.9): written from both sample logs, read back by our reader and
//! independently by the `mcap` crate's own stream reader.

use std::path::{Path, PathBuf};

use dcomplete_io::mcap::{DepthMcapWriter, McapLog, McapReplay, ReplayFrame, ReplayOptions};
use dcomplete_io::ros::{self, Wire};

fn shared(name: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/mcap"
    ))
    .join(name)
}

/// A depth map with awkward bit patterns (NaN payload, -0.0, subnormal, inf) so that a
/// bit-exact comparison means something.
fn depth_for(frame: &ReplayFrame) -> Vec<f32> {
    let n = frame.image.width * frame.image.height;
    (0..n)
        .map(|i| match i % 97 {
            0 => f32::from_bits(0x7fc0_1234),
            1 => -0.0,
            2 => f32::from_bits(1),
            3 => f32::INFINITY,
            _ => 0.5 + (i as f32) * 1e-4 + (frame.stamp_ns % 1000) as f32,
        })
        .collect()
}

fn write_out(input: &Path, out: &Path) -> Vec<(ReplayFrame, Vec<f32>)> {
    let replay = McapReplay::open(input, ReplayOptions::default()).unwrap();
    let mut writer = DepthMcapWriter::new(out, &replay).unwrap();
    let mut done = Vec::new();
    for frame in replay.frames() {
        let frame = frame.unwrap();
        let depth = depth_for(&frame);
        writer
            .add_frame(&frame, frame.image.width, frame.image.height, &depth)
            .unwrap();
        done.push((frame, depth));
    }
    writer.finish().unwrap();
    done
}

fn schema_text(name: &str) -> Vec<u8> {
    std::fs::read(shared(&format!("schemas/ros2/{name}.msg"))).unwrap()
}

fn check_out(input: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("depth.mcap");
    let frames = write_out(&shared(input), &out);
    // nothing but the final file is left in the directory
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("depth.mcap")]);

    let log = McapLog::open(&out).unwrap();
    assert!(
        log.indexed(),
        "{input}: output has chunk and message indexes"
    );
    let topics = log.topics();
    let topic = |t: &str| {
        topics
            .iter()
            .find(|x| x.topic == t)
            .unwrap_or_else(|| panic!("{t} missing"))
    };
    for t in &topics {
        assert_eq!(t.message_encoding, "cdr", "{}", t.topic);
        assert_eq!(t.schema_encoding, "ros2msg", "{}", t.topic);
    }
    let counts: Vec<(&str, usize)> = [
        "/dcomplete/depth",
        "/dcomplete/camera_info",
        "/camera/color/image_raw/compressed",
        "/camera/color/camera_info",
        "/tf_static",
        "/tf",
    ]
    .iter()
    .map(|t| (*t, topic(t).message_count))
    .collect();
    assert_eq!(
        counts,
        vec![
            ("/dcomplete/depth", 20),
            ("/dcomplete/camera_info", 20),
            ("/camera/color/image_raw/compressed", 20),
            ("/camera/color/camera_info", 20),
            ("/tf_static", 2),
            ("/tf", 121)
        ]
    );
    assert_eq!(topics.len(), 6, "the points topic is not copied");
    assert_eq!(
        topic("/dcomplete/depth").schema_data,
        schema_text("sensor_msgs/msg/Image")
    );
    assert_eq!(
        topic("/dcomplete/camera_info").schema_data,
        schema_text("sensor_msgs/msg/CameraInfo")
    );
    assert_eq!(topic("/tf").schema_name, "tf2_msgs/msg/TFMessage");
    assert_eq!(
        topic("/tf").schema_data,
        schema_text("tf2_msgs/msg/TFMessage")
    );

    let depth = log.messages("/dcomplete/depth").unwrap();
    let infos = log.messages("/dcomplete/camera_info").unwrap();
    for ((frame, want), (msg, info)) in frames.iter().zip(depth.iter().zip(&infos)) {
        assert_eq!(msg.log_time as i64, frame.log_time_ns);
        assert_eq!(msg.publish_time as i64, frame.publish_time_ns);
        assert_eq!(msg.data[..4], [0, 1, 0, 0]);
        let img = ros::decode_image_msg(&msg.data, Wire::Cdr).unwrap();
        assert_eq!(img.header, frame.header);
        assert_eq!(
            (img.width as usize, img.height as usize),
            (frame.image.width, frame.image.height)
        );
        assert_eq!(
            (img.encoding.as_str(), img.is_bigendian, img.step),
            ("32FC1", 0, 4 * img.width)
        );
        let got: Vec<u32> = img
            .data
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let want: Vec<u32> = want.iter().map(|v| v.to_bits()).collect();
        assert!(
            got == want,
            "{input}: depth of {} differs bitwise",
            frame.stem
        );
        let ci = ros::decode_camera_info(&info.data, Wire::Cdr).unwrap();
        assert_eq!(ci.header, frame.header);
        assert_eq!(info.log_time, msg.log_time);
        let i = frame.intrinsics;
        assert_eq!(ci.k, [i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0]);
        assert_eq!(
            (ci.width, ci.height, ci.distortion_model.as_str()),
            (320, 240, "plumb_bob")
        );
        assert_eq!(ci.d, vec![-0.21, 0.045, 0.0012, -0.0008, -0.004]);
        assert_eq!(
            ci.p,
            [262.5, 0.0, 158.7, 0.0, 0.0, 261.8, 121.3, 0.0, 0.0, 0.0, 1.0, 0.0]
        );
    }
    // sequences count from 0 per channel; copies keep the input log/publish times and, from
    // a cdr input, the bytes
    let input_log = McapLog::open(&shared(input)).unwrap();
    for t in [
        "/camera/color/image_raw/compressed",
        "/camera/color/camera_info",
        "/tf_static",
        "/tf",
    ] {
        let a = input_log.messages(t).unwrap();
        let b = log.messages(t).unwrap();
        assert_eq!(a.len(), b.len());
        let wire = if input.contains("ros1") {
            Wire::Ros1
        } else {
            Wire::Cdr
        };
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                (x.log_time, x.publish_time),
                (y.log_time, y.publish_time),
                "{t}"
            );
            if wire == Wire::Cdr {
                assert_eq!(x.data, y.data, "{t}: cdr messages are copied verbatim");
            } else if t.contains("tf") {
                let (p, q) = (
                    ros::decode_tf_message(&x.data, wire).unwrap(),
                    ros::decode_tf_message(&y.data, Wire::Cdr).unwrap(),
                );
                assert_eq!(p, q, "{t}");
            } else if t.contains("compressed") {
                let p = ros::decode_compressed_image_msg(&x.data, wire).unwrap();
                let q = ros::decode_compressed_image_msg(&y.data, Wire::Cdr).unwrap();
                assert_eq!(p, q);
            } else {
                assert_eq!(
                    ros::decode_camera_info(&x.data, wire).unwrap(),
                    ros::decode_camera_info(&y.data, Wire::Cdr).unwrap()
                );
            }
        }
    }
    independent_read(&out);
}

/// The `mcap` crate's own reader: profile, library, and the message sequence numbers.
fn independent_read(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let mut header = None;
    for rec in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Header(h) = rec.unwrap() {
            header = Some(h);
        }
    }
    let header = header.unwrap();
    assert_eq!(header.profile, "ros2");
    assert!(
        header.library.starts_with("dcomplete "),
        "{}",
        header.library
    );
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(summary.stats.is_some() && !summary.chunk_indexes.is_empty());
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    let mut next_seq = std::collections::HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let seq = next_seq.entry(m.channel.topic.clone()).or_insert(0u32);
        assert_eq!(m.sequence, *seq, "{}", m.channel.topic);
        *seq += 1;
    }
    assert_eq!(next_seq["/dcomplete/depth"], 20);
}

#[test]
fn out_mcap_from_ros2_input() {
    check_out("sample_ros2.mcap");
}

#[test]
fn out_mcap_from_ros1_input_is_reencoded() {
    check_out("sample_ros1.mcap");
}

#[test]
fn bad_depth_size_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let replay = McapReplay::open(&shared("sample_ros2.mcap"), ReplayOptions::default()).unwrap();
    let frame = replay.frames().next().unwrap().unwrap();
    let mut w = DepthMcapWriter::new(&dir.path().join("o.mcap"), &replay).unwrap();
    assert!(w.add_frame(&frame, 320, 240, &[1.0; 10]).is_err());
}
