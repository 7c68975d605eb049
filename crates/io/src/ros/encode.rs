//! CDR encoders (ROS 2 layout, little-endian) for the messages `--out-mcap` writes or
//! re-encodes from ROS 1 inputs (spec/io.md 3.9).

use super::msgs::{CameraInfo, CompressedImage, Header, Image, TfMessage};
use super::wire::CdrWriter;

/// A message that cannot be represented in ROS 2 CDR.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// builtin_interfaces/Time holds an int32 sec.
    #[error("stamp {0} ns does not fit in a ROS 2 time (int32 seconds)")]
    StampRange(i64),
    /// A sequence or string longer than a u32 count.
    #[error("field \"{0}\" is too long for a CDR sequence")]
    TooLong(&'static str),
}

fn check_len(field: &'static str, n: usize) -> Result<(), EncodeError> {
    u32::try_from(n)
        .map(|_| ())
        .map_err(|_| EncodeError::TooLong(field))
}

fn header(w: &mut CdrWriter, h: &Header) -> Result<(), EncodeError> {
    let sec = h.stamp_ns.div_euclid(1_000_000_000);
    let nanosec = h.stamp_ns.rem_euclid(1_000_000_000);
    let sec = i32::try_from(sec).map_err(|_| EncodeError::StampRange(h.stamp_ns))?;
    w.i32(sec);
    w.u32(nanosec as u32);
    check_len("header.frame_id", h.frame_id.len() + 1)?;
    w.string(&h.frame_id);
    Ok(())
}

/// sensor_msgs/msg/Image.
pub fn encode_image(img: &Image<'_>) -> Result<Vec<u8>, EncodeError> {
    let mut w = CdrWriter::new();
    header(&mut w, &img.header)?;
    w.u32(img.height);
    w.u32(img.width);
    w.string(&img.encoding);
    w.u8(img.is_bigendian);
    w.u32(img.step);
    check_len("data", img.data.len())?;
    w.bytes(img.data);
    Ok(w.finish())
}

/// sensor_msgs/msg/CompressedImage.
pub fn encode_compressed_image(img: &CompressedImage<'_>) -> Result<Vec<u8>, EncodeError> {
    let mut w = CdrWriter::new();
    header(&mut w, &img.header)?;
    w.string(&img.format);
    check_len("data", img.data.len())?;
    w.bytes(img.data);
    Ok(w.finish())
}

/// sensor_msgs/msg/CameraInfo.
pub fn encode_camera_info(info: &CameraInfo) -> Result<Vec<u8>, EncodeError> {
    let mut w = CdrWriter::new();
    header(&mut w, &info.header)?;
    w.u32(info.height);
    w.u32(info.width);
    w.string(&info.distortion_model);
    w.f64_seq(&info.d);
    w.f64_array(&info.k);
    w.f64_array(&info.r);
    w.f64_array(&info.p);
    w.u32(info.binning_x);
    w.u32(info.binning_y);
    w.u32(info.roi.x_offset);
    w.u32(info.roi.y_offset);
    w.u32(info.roi.height);
    w.u32(info.roi.width);
    w.bool(info.roi.do_rectify);
    Ok(w.finish())
}

/// tf2_msgs/msg/TFMessage.
pub fn encode_tf_message(tf: &TfMessage) -> Result<Vec<u8>, EncodeError> {
    let mut w = CdrWriter::new();
    check_len("transforms", tf.transforms.len())?;
    w.len(tf.transforms.len());
    for t in &tf.transforms {
        header(&mut w, &t.header)?;
        w.string(&t.child_frame_id);
        w.f64_array(&t.translation);
        w.f64_array(&t.rotation);
    }
    Ok(w.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::{
        decode_compressed_image_msg, decode_image_msg, decode_tf_message, TransformStamped, Wire,
    };

    #[test]
    fn round_trips() {
        let h = Header {
            stamp_ns: -1_500_000_000,
            frame_id: "f".into(),
        };
        let data = [1u8, 2, 3, 4, 5];
        let img = Image {
            header: h.clone(),
            height: 1,
            width: 1,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 4,
            data: &data,
        };
        let bytes = encode_image(&img).unwrap();
        assert_eq!(decode_image_msg(&bytes, Wire::Cdr).unwrap(), img);
        for cut in 0..bytes.len() {
            assert!(
                decode_image_msg(&bytes[..cut], Wire::Cdr).is_err(),
                "cut {cut}"
            );
        }
        let c = CompressedImage {
            header: h.clone(),
            format: "png".into(),
            data: &data,
        };
        let back = encode_compressed_image(&c).unwrap();
        assert_eq!(decode_compressed_image_msg(&back, Wire::Cdr).unwrap(), c);
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: h,
                child_frame_id: "child".into(),
                translation: [1.0, 2.0, 3.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
            }],
        };
        assert_eq!(
            decode_tf_message(&encode_tf_message(&tf).unwrap(), Wire::Cdr).unwrap(),
            tf
        );
    }

    #[test]
    fn stamps_beyond_int32_seconds_fail() {
        let h = Header {
            stamp_ns: (1i64 << 31) * 1_000_000_000,
            frame_id: String::new(),
        };
        let c = CompressedImage {
            header: h,
            format: String::new(),
            data: &[],
        };
        assert!(matches!(
            encode_compressed_image(&c),
            Err(EncodeError::StampRange(_))
        ));
    }
}
