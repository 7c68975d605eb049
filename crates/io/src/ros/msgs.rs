//! Field layouts of spec/io.md 2.4: Header, Image, CompressedImage, CameraInfo, TFMessage.
//! (The point cloud types are in `pointcloud.rs`.)

use super::wire::{Reader, Wire};
use super::DecodeError;

/// std_msgs/Header without the ROS 1 `seq` (read and dropped).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// Header stamp in ns since the epoch.
    pub stamp_ns: i64,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

/// sensor_msgs/Image, data borrowed from the message bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    /// Stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `mono16`, ...).
    pub encoding: String,
    /// Non-zero: multi-byte samples are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixel rows.
    pub data: &'a [u8],
}

/// sensor_msgs/CompressedImage, data borrowed from the message bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    /// Stamp and camera frame.
    pub header: Header,
    /// `jpeg`, `png`, `rgb8; jpeg compressed bgr8`, ...
    pub format: String,
    /// The JPEG or PNG file bytes.
    pub data: &'a [u8],
}

/// sensor_msgs/RegionOfInterest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    /// Left column of the ROI in the full-resolution image.
    pub x_offset: u32,
    /// Top row of the ROI.
    pub y_offset: u32,
    /// ROI rows.
    pub height: u32,
    /// ROI columns.
    pub width: u32,
    /// Whether the ROI should be rectified.
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo (ROS 1 D, K, R, P are d, k, r, p here).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// Stamp and camera frame.
    pub header: Header,
    /// Calibrated image rows (0: unset).
    pub height: u32,
    /// Calibrated image columns (0: unset).
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, ...
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Camera matrix, row-major.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3 x 4.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1: none).
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// geometry_msgs/TransformStamped: the edge parent (`header.frame_id`) -> child.
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Translation (x, y, z) in metres.
    pub translation: [f64; 3],
    /// Rotation quaternion (x, y, z, w), as stored (not normalised).
    pub rotation: [f64; 4],
}

/// tf2_msgs/TFMessage (ROS 1 also `tf/tfMessage`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// The transforms, in message order.
    pub transforms: Vec<TransformStamped>,
}

pub(crate) fn read_header(r: &mut Reader<'_>) -> Result<Header, DecodeError> {
    if r.wire() == Wire::Ros1 {
        r.u32("header.seq")?;
    }
    let stamp_ns = r.time("header.stamp")?;
    let frame_id = r.string("header.frame_id")?;
    Ok(Header { stamp_ns, frame_id })
}

/// Only the header of any supported message (every type starts with one except TFMessage).
pub fn decode_header(data: &[u8], wire: Wire) -> Result<Header, DecodeError> {
    read_header(&mut Reader::new(data, wire)?)
}

/// Decodes a sensor_msgs/Image.
pub fn decode_image_msg(data: &[u8], wire: Wire) -> Result<Image<'_>, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    Ok(Image {
        header: read_header(&mut r)?,
        height: r.u32("height")?,
        width: r.u32("width")?,
        encoding: r.string("encoding")?,
        is_bigendian: r.u8("is_bigendian")?,
        step: r.u32("step")?,
        data: r.byte_seq("data")?,
    })
}

/// Decodes a sensor_msgs/CompressedImage.
pub fn decode_compressed_image_msg(
    data: &[u8],
    wire: Wire,
) -> Result<CompressedImage<'_>, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    Ok(CompressedImage {
        header: read_header(&mut r)?,
        format: r.string("format")?,
        data: r.byte_seq("data")?,
    })
}

/// Decodes a sensor_msgs/CameraInfo.
pub fn decode_camera_info(data: &[u8], wire: Wire) -> Result<CameraInfo, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    Ok(CameraInfo {
        header: read_header(&mut r)?,
        height: r.u32("height")?,
        width: r.u32("width")?,
        distortion_model: r.string("distortion_model")?,
        d: r.f64_seq("d")?,
        k: r.f64_array("k")?,
        r: r.f64_array("r")?,
        p: r.f64_array("p")?,
        binning_x: r.u32("binning_x")?,
        binning_y: r.u32("binning_y")?,
        roi: RegionOfInterest {
            x_offset: r.u32("roi.x_offset")?,
            y_offset: r.u32("roi.y_offset")?,
            height: r.u32("roi.height")?,
            width: r.u32("roi.width")?,
            do_rectify: r.bool("roi.do_rectify")?,
        },
    })
}

/// Smallest wire size of a TransformStamped (header, child string, 7 float64).
const MIN_TRANSFORM_BYTES: usize = 12 + 4 + 7 * 8;

/// Decodes a tf2_msgs/TFMessage.
pub fn decode_tf_message(data: &[u8], wire: Wire) -> Result<TfMessage, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    let n = r.seq_len("transforms", MIN_TRANSFORM_BYTES)?;
    let mut transforms = Vec::with_capacity(n);
    for _ in 0..n {
        let header = read_header(&mut r)?;
        let child_frame_id = r.string("child_frame_id")?;
        let t = r.f64_array::<3>("transform.translation")?;
        let q = r.f64_array::<4>("transform.rotation")?;
        transforms.push(TransformStamped {
            header,
            child_frame_id,
            translation: t,
            rotation: q,
        });
    }
    Ok(TfMessage { transforms })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros1_header(out: &mut Vec<u8>, stamp_s: u32, stamp_ns: u32, frame: &str) {
        out.extend_from_slice(&9u32.to_le_bytes());
        out.extend_from_slice(&stamp_s.to_le_bytes());
        out.extend_from_slice(&stamp_ns.to_le_bytes());
        out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        out.extend_from_slice(frame.as_bytes());
    }

    #[test]
    fn ros1_compressed_image_and_every_truncation() {
        let mut b = Vec::new();
        ros1_header(&mut b, 3_000_000_000, 5, "cam");
        b.extend_from_slice(&4u32.to_le_bytes());
        b.extend_from_slice(b"jpeg");
        b.extend_from_slice(&3u32.to_le_bytes());
        b.extend_from_slice(&[1, 2, 3]);
        let m = decode_compressed_image_msg(&b, Wire::Ros1).unwrap();
        // ROS 1 secs are unsigned: 3e9 s does not wrap
        assert_eq!(m.header.stamp_ns, 3_000_000_000_000_000_005);
        assert_eq!(m.header.frame_id, "cam");
        assert_eq!(m.format, "jpeg");
        assert_eq!(m.data, &[1, 2, 3]);
        for cut in 0..b.len() {
            assert!(
                decode_compressed_image_msg(&b[..cut], Wire::Ros1).is_err(),
                "cut {cut}"
            );
        }
    }

    #[test]
    fn cdr_camera_info_round_trips_through_the_encoder() {
        let info = CameraInfo {
            header: Header {
                stamp_ns: 1_700_000_000_123_456_789,
                frame_id: "cam_optical".into(),
            },
            height: 240,
            width: 320,
            distortion_model: "plumb_bob".into(),
            d: vec![-0.2, 0.04, 0.001, -0.0008, -0.004],
            k: [262.5, 0.0, 158.7, 0.0, 261.8, 121.3, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                262.5, 0.0, 158.7, 0.0, 0.0, 261.8, 121.3, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 2,
            binning_y: 1,
            roi: RegionOfInterest {
                x_offset: 1,
                y_offset: 2,
                height: 3,
                width: 4,
                do_rectify: true,
            },
        };
        let bytes = super::super::encode_camera_info(&info).unwrap();
        assert_eq!(decode_camera_info(&bytes, Wire::Cdr).unwrap(), info);
        for cut in 0..bytes.len() {
            assert!(
                decode_camera_info(&bytes[..cut], Wire::Cdr).is_err(),
                "cut {cut}"
            );
        }
    }

    #[test]
    fn tf_message_with_huge_count_fails() {
        let b = [0u8, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f, 0, 0, 0, 0];
        let e = decode_tf_message(&b, Wire::Cdr).unwrap_err();
        assert!(
            matches!(
                e,
                DecodeError::CountTooLarge {
                    field: "transforms",
                    ..
                }
            ),
            "{e}"
        );
    }
}
