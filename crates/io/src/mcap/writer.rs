//! `--out-mcap` (spec/io.md 3.9): a ros2-profile MCAP with `/dcomplete/depth` 32FC1 images
//! and their `/dcomplete/camera_info`, plus copies of the input image, camera_info and tf
//! topics (ROS 1 inputs re-encoded to CDR).

use std::collections::{BTreeMap, HashMap};
use std::io::Cursor;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use super::container::ChannelInfo;
use super::error::Error;
use super::replay::{McapReplay, ReplayFrame, Selected};
use super::select::typed;
use crate::ros::{self, Image, MessageKind, Wire};

const DEPTH_TOPIC: &str = "/dcomplete/depth";
const DEPTH_INFO_TOPIC: &str = "/dcomplete/camera_info";

/// The ROS 2 definition texts (main definition plus dependencies) written as schema data.
fn ros2_schema(kind: MessageKind) -> (&'static str, &'static str) {
    macro_rules! schema {
        ($name:literal) => {
            (
                $name,
                include_str!(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/../../fixtures/mcap/schemas/ros2/",
                    $name,
                    ".msg"
                )),
            )
        };
    }
    match kind {
        MessageKind::Image => schema!("sensor_msgs/msg/Image"),
        MessageKind::CompressedImage => schema!("sensor_msgs/msg/CompressedImage"),
        MessageKind::CameraInfo => schema!("sensor_msgs/msg/CameraInfo"),
        MessageKind::PointCloud2 => schema!("sensor_msgs/msg/PointCloud2"),
        MessageKind::PointCloud => schema!("sensor_msgs/msg/PointCloud"),
        MessageKind::TfMessage => schema!("tf2_msgs/msg/TFMessage"),
    }
}

/// Writes `--out-mcap` while replay runs; [`DepthMcapWriter::finish`] puts it in place
/// atomically.
pub struct DepthMcapWriter<'a> {
    path: PathBuf,
    replay: &'a McapReplay,
    out: mcap::Writer<Cursor<Vec<u8>>>,
    depth_channel: u16,
    info_channel: u16,
    sequences: HashMap<u16, u32>,
}

impl<'a> DepthMcapWriter<'a> {
    /// Starts the output file for `replay`'s log and copies the input image, camera_info,
    /// `/tf_static` and `/tf` messages into it.
    pub fn new(path: &Path, replay: &'a McapReplay) -> Result<DepthMcapWriter<'a>, Error> {
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("dcomplete ", env!("CARGO_PKG_VERSION")));
        let mut out = opts
            .create(Cursor::new(Vec::new()))
            .map_err(|e| write_err(path, e))?;
        let mut channel = |kind, topic: &str| -> Result<u16, Error> {
            let (name, text) = ros2_schema(kind);
            let schema = out
                .add_schema(name, "ros2msg", text.as_bytes())
                .map_err(|e| write_err(path, e))?;
            out.add_channel(schema, topic, "cdr", &BTreeMap::new())
                .map_err(|e| write_err(path, e))
        };
        let depth_channel = channel(MessageKind::Image, DEPTH_TOPIC)?;
        let info_channel = channel(MessageKind::CameraInfo, DEPTH_INFO_TOPIC)?;
        let mut w = DepthMcapWriter {
            path: path.into(),
            replay,
            out,
            depth_channel,
            info_channel,
            sequences: HashMap::new(),
        };
        w.copy_inputs()?;
        Ok(w)
    }

    fn write(
        &mut self,
        channel_id: u16,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), Error> {
        let seq = self.sequences.entry(channel_id).or_insert(0);
        let header = MessageHeader {
            channel_id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        *seq += 1;
        self.out
            .write_to_known_channel(&header, data)
            .map_err(|e| write_err(&self.path, e))
    }

    /// The copied channels: the selected image and camera_info topics and the tf topics.
    fn copied_channels(&self) -> Vec<(ChannelInfo, Selected)> {
        let log = self.replay.container();
        let mut chosen: Vec<Selected> = vec![self.replay.selected_image().clone()];
        chosen.extend(self.replay.selected_camera_info().cloned());
        for ch in log.channels.values() {
            if ch.topic == "/tf_static" || ch.topic == "/tf" {
                if let Some(t) = typed(ch).filter(|t| t.kind == MessageKind::TfMessage) {
                    chosen.push(Selected {
                        typed: t,
                        topic: ch.topic.clone(),
                        schema: ch.schema_name.clone(),
                    });
                }
            }
        }
        chosen
            .into_iter()
            .map(|s| (log.channels[&s.typed.channel_id].clone(), s))
            .collect()
    }

    fn copy_inputs(&mut self) -> Result<(), Error> {
        let log = self.replay.container();
        for (ch, sel) in self.copied_channels() {
            let wire = sel.typed.wire;
            let schema = match wire {
                Wire::Cdr => {
                    self.out
                        .add_schema(&ch.schema_name, &ch.schema_encoding, &ch.schema_data)
                }
                Wire::Ros1 => {
                    let (name, text) = ros2_schema(sel.typed.kind);
                    self.out.add_schema(name, "ros2msg", text.as_bytes())
                }
            }
            .map_err(|e| write_err(&self.path, e))?;
            let out_channel = self
                .out
                .add_channel(schema, &ch.topic, "cdr", &BTreeMap::new())
                .map_err(|e| write_err(&self.path, e))?;
            for m in log.messages_of(ch.id) {
                let copied = log.with_message(m, |rec| {
                    let data = match wire {
                        Wire::Cdr => Ok(Some(rec.data.to_vec())),
                        Wire::Ros1 => reencode(sel.typed.kind, rec.data),
                    };
                    (data, rec.publish_time)
                });
                match copied {
                    Ok((Ok(Some(data)), publish)) => {
                        self.write(out_channel, m.log_time, publish, &data)?
                    }
                    Ok((Err(source), _)) => {
                        return Err(Error::Encode {
                            topic: ch.topic.clone(),
                            log_time: m.log_time,
                            source,
                        })
                    }
                    // messages that do not decode were reported by replay; they are not copied
                    Ok((Ok(None), _)) | Err(_) => {}
                }
            }
        }
        Ok(())
    }

    /// Adds the depth image of `frame` (`width` x `height` f32 metres, row-major) and its
    /// camera_info, with the log and publish time of the input image.
    pub fn add_frame(
        &mut self,
        frame: &ReplayFrame,
        width: usize,
        height: usize,
        depth: &[f32],
    ) -> Result<(), Error> {
        let bad = |reason: String| Error::Write {
            path: self.path.clone(),
            reason,
        };
        let (w, h) = match (u32::try_from(width), u32::try_from(height)) {
            (Ok(w), Ok(h)) if depth.len() == width * height && w.checked_mul(4).is_some() => (w, h),
            _ => {
                return Err(bad(format!(
                    "depth map of {} values is not {width} x {height}",
                    depth.len()
                )))
            }
        };
        let data: Vec<u8> = depth.iter().flat_map(|v| v.to_le_bytes()).collect();
        let image = Image {
            header: frame.header.clone(),
            height: h,
            width: w,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 4 * w,
            data: &data,
        };
        let encode_err = |source| Error::Encode {
            topic: DEPTH_TOPIC.into(),
            log_time: frame.log_time_ns as u64,
            source,
        };
        let depth_msg = ros::encode_image(&image).map_err(encode_err)?;
        let mut info = frame.depth_camera_info.clone();
        info.width = w;
        info.height = h;
        let info_msg = ros::encode_camera_info(&info).map_err(encode_err)?;
        let (log_time, publish) = (frame.log_time_ns as u64, frame.publish_time_ns as u64);
        self.write(self.depth_channel, log_time, publish, &depth_msg)?;
        self.write(self.info_channel, log_time, publish, &info_msg)
    }

    /// Finishes the file (summary, indexes) and renames it into place.
    pub fn finish(mut self) -> Result<(), Error> {
        self.out.finish().map_err(|e| write_err(&self.path, e))?;
        let bytes = self.out.into_inner().into_inner();
        crate::atomic::write_atomic(&self.path, &bytes).map_err(|e| Error::Write {
            path: self.path.clone(),
            reason: e.to_string(),
        })
    }
}

fn write_err(path: &Path, e: mcap::McapError) -> Error {
    Error::Write {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// A ROS 1 message re-encoded as ROS 2 CDR; Ok(None) if it does not decode.
fn reencode(kind: MessageKind, data: &[u8]) -> Result<Option<Vec<u8>>, ros::EncodeError> {
    let w = Wire::Ros1;
    match kind {
        MessageKind::Image => match ros::decode_image_msg(data, w) {
            Ok(m) => ros::encode_image(&m).map(Some),
            Err(_) => Ok(None),
        },
        MessageKind::CompressedImage => match ros::decode_compressed_image_msg(data, w) {
            Ok(m) => ros::encode_compressed_image(&m).map(Some),
            Err(_) => Ok(None),
        },
        MessageKind::CameraInfo => match ros::decode_camera_info(data, w) {
            Ok(m) => ros::encode_camera_info(&m).map(Some),
            Err(_) => Ok(None),
        },
        MessageKind::TfMessage => match ros::decode_tf_message(data, w) {
            Ok(m) => ros::encode_tf_message(&m).map(Some),
            Err(_) => Ok(None),
        },
        MessageKind::PointCloud2 | MessageKind::PointCloud => Ok(None),
    }
}
