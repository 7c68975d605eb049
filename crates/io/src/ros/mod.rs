//! Hand-written decoders for the ROS message types replay reads (spec/io.md 2.2-2.9), in both
//! wire formats (`cdr` for ROS 2, `ros1`), and the CDR encoders `--out-mcap` needs (3.9).
//!
//! The schema text of a channel is never interpreted: dispatch is on the schema name
//! ([`MessageKind::from_schema_name`]) and the channel's message encoding ([`Wire`]).

mod camera_info;
mod encode;
mod image;
mod msgs;
mod pointcloud;
mod wire;

pub use camera_info::{intrinsics_for_image, CameraInfoError, IntrinsicsNotes};
pub use encode::{
    encode_camera_info, encode_compressed_image, encode_image, encode_tf_message, EncodeError,
};
pub use image::{decode_compressed_image, decode_raw_image, is_depth_encoding, is_depth_format};
pub use msgs::{
    decode_camera_info, decode_compressed_image_msg, decode_header, decode_image_msg,
    decode_tf_message, CameraInfo, CompressedImage, Header, Image, RegionOfInterest, TfMessage,
    TransformStamped,
};
pub use pointcloud::{decode_point_cloud, decode_point_cloud2, PointCloud};
pub use wire::Wire;

/// The six supported message types (spec/io.md 2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `sensor_msgs/Image`.
    Image,
    /// `sensor_msgs/CompressedImage`.
    CompressedImage,
    /// `sensor_msgs/CameraInfo`.
    CameraInfo,
    /// `sensor_msgs/PointCloud2`.
    PointCloud2,
    /// `sensor_msgs/PointCloud` (legacy).
    PointCloud,
    /// `tf2_msgs/TFMessage` or ROS 1 `tf/tfMessage`.
    TfMessage,
}

impl MessageKind {
    /// The type named by a schema, with or without the ROS 2 `/msg/` infix; None if unsupported.
    pub fn from_schema_name(name: &str) -> Option<MessageKind> {
        let short = name.replacen("/msg/", "/", 1);
        Some(match short.as_str() {
            "sensor_msgs/Image" => MessageKind::Image,
            "sensor_msgs/CompressedImage" => MessageKind::CompressedImage,
            "sensor_msgs/CameraInfo" => MessageKind::CameraInfo,
            "sensor_msgs/PointCloud2" => MessageKind::PointCloud2,
            "sensor_msgs/PointCloud" => MessageKind::PointCloud,
            "tf2_msgs/TFMessage" | "tf/tfMessage" => MessageKind::TfMessage,
            _ => return None,
        })
    }
}

impl Wire {
    /// The wire format of an MCAP `message_encoding`; None for anything but `cdr` / `ros1`.
    pub fn from_message_encoding(encoding: &str) -> Option<Wire> {
        match encoding {
            "cdr" => Some(Wire::Cdr),
            "ros1" => Some(Wire::Ros1),
            _ => None,
        }
    }
}

/// Why a message's bytes do not decode. The Display is the reason part of spec/io.md 2.10's
/// error line (the caller adds topic, schema, log time and location).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// A read ran past the end of the message.
    #[error("field \"{field}\": needs {need} bytes at byte {at}, the message has {len}")]
    Truncated {
        /// Field being read.
        field: &'static str,
        /// Bytes it needs.
        need: usize,
        /// Offset of the read in the message.
        at: usize,
        /// Message length.
        len: usize,
    },
    /// A sequence count cannot fit in the bytes that are left.
    #[error("field \"{field}\": count {count} does not fit in the {remaining} bytes left")]
    CountTooLarge {
        /// The sequence field.
        field: &'static str,
        /// Its claimed element count.
        count: usize,
        /// Bytes left in the message.
        remaining: usize,
    },
    /// The CDR encapsulation header is not plain CDR.
    #[error("unsupported CDR encapsulation {0:02x} {1:02x}")]
    Encapsulation(u8, u8),
    /// A CDR string whose last byte is not NUL.
    #[error("field \"{field}\": string not NUL-terminated")]
    StringNotTerminated {
        /// The string field.
        field: &'static str,
    },
    /// A string that is not UTF-8.
    #[error("field \"{field}\": invalid UTF-8")]
    Utf8 {
        /// The string field.
        field: &'static str,
    },
    /// A PointCloud2 without one of x, y, z.
    #[error("field \"{name}\" missing (fields present: {})", present.join(", "))]
    MissingField {
        /// `x`, `y` or `z`.
        name: &'static str,
        /// The field names the cloud has.
        present: Vec<String>,
    },
    /// A PointField datatype outside 1..=8.
    #[error("field \"{field}\": unknown datatype {datatype}")]
    Datatype {
        /// `x`, `y` or `z`.
        field: &'static str,
        /// The datatype value found.
        datatype: u8,
    },
    /// A coordinate field that does not fit inside a point.
    #[error("field \"{field}\": offset {offset} + {size} bytes exceeds point_step {point_step}")]
    FieldBeyondStep {
        /// `x`, `y` or `z`.
        field: &'static str,
        /// Its offset in the point.
        offset: u32,
        /// Its size in bytes.
        size: u32,
        /// The cloud's point_step.
        point_step: u32,
    },
    /// Cloud or image dimensions inconsistent with step / data length.
    #[error("{0}")]
    Layout(String),
    /// An Image encoding outside the table of spec/io.md 2.7.
    #[error("unsupported image encoding {0}")]
    ImageEncoding(String),
    /// A CompressedImage from the depth-image transport.
    #[error("format \"{0}\" is a compressedDepth image, not a camera image")]
    CompressedDepth(String),
    /// A CompressedImage whose format and magic name neither JPEG nor PNG.
    #[error("format \"{0}\" is neither JPEG nor PNG and the data has no JPEG/PNG signature")]
    UnknownFormat(String),
    /// A JPEG/PNG payload that does not decode.
    #[error("compressed image does not decode: {0}")]
    Compressed(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_names_with_and_without_the_msg_infix() {
        assert_eq!(
            MessageKind::from_schema_name("sensor_msgs/msg/Image"),
            Some(MessageKind::Image)
        );
        assert_eq!(
            MessageKind::from_schema_name("sensor_msgs/Image"),
            Some(MessageKind::Image)
        );
        assert_eq!(
            MessageKind::from_schema_name("tf/tfMessage"),
            Some(MessageKind::TfMessage)
        );
        assert_eq!(
            MessageKind::from_schema_name("tf2_msgs/msg/TFMessage"),
            Some(MessageKind::TfMessage)
        );
        assert_eq!(
            MessageKind::from_schema_name("foxglove.CompressedImage"),
            None
        );
        assert_eq!(Wire::from_message_encoding("json"), None);
    }

    /// Valid messages with random byte flips, huge counts and truncations, through every
    /// decoder in both wires: errors, never panics.
    #[test]
    fn decoders_never_panic_on_mutated_messages() {
        let header = Header {
            stamp_ns: 1_700_000_000_123_456_789,
            frame_id: "cam".into(),
        };
        let data = [7u8; 48];
        let seeds = [
            encode_image(&Image {
                header: header.clone(),
                height: 2,
                width: 4,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: 12,
                data: &data[..24],
            })
            .unwrap(),
            encode_compressed_image(&CompressedImage {
                header: header.clone(),
                format: "png".into(),
                data: &data,
            })
            .unwrap(),
            encode_camera_info(&CameraInfo {
                header: header.clone(),
                height: 2,
                width: 4,
                distortion_model: "plumb_bob".into(),
                d: vec![0.1; 5],
                k: [1.0; 9],
                r: [0.0; 9],
                p: [0.0; 12],
                binning_x: 0,
                binning_y: 0,
                roi: RegionOfInterest::default(),
            })
            .unwrap(),
            encode_tf_message(&TfMessage {
                transforms: vec![
                    TransformStamped {
                        header: header.clone(),
                        child_frame_id: "child".into(),
                        translation: [1.0; 3],
                        rotation: [0.0, 0.0, 0.0, 1.0],
                    };
                    2
                ],
            })
            .unwrap(),
        ];
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut ok, mut err) = (0usize, 0usize);
        for seed in &seeds {
            for trial in 0..2000 {
                let mut b = seed.clone();
                match trial % 3 {
                    0 => b.truncate((next() as usize) % (b.len() + 1)),
                    1 => {
                        let at = 4 + (next() as usize) % (b.len() - 4);
                        b[at] = next() as u8;
                    }
                    _ => {
                        let at = 4 + (next() as usize) % (b.len() - 8);
                        b[at..at + 4].copy_from_slice(&(next() as u32 | 0x8000_0000).to_le_bytes());
                    }
                }
                for wire in [Wire::Cdr, Wire::Ros1] {
                    let results = [
                        decode_image_msg(&b, wire)
                            .map(|m| decode_raw_image(&m).is_ok())
                            .is_ok(),
                        decode_compressed_image_msg(&b, wire).is_ok(),
                        decode_camera_info(&b, wire).is_ok(),
                        decode_point_cloud2(&b, wire).is_ok(),
                        decode_point_cloud(&b, wire).is_ok(),
                        decode_tf_message(&b, wire).is_ok(),
                        decode_header(&b, wire).is_ok(),
                    ];
                    for r in results {
                        if r {
                            ok += 1;
                        } else {
                            err += 1;
                        }
                    }
                }
            }
        }
        assert!(ok > 1000 && err > 1000, "{ok} decoded, {err} refused");
    }
}
