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
