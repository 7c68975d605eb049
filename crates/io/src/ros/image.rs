//! Image and CompressedImage pixels to a [`DecodedImage`] (spec/io.md 2.7, 2.8).

use super::msgs::{CompressedImage, Image};
use super::DecodeError;
use crate::image::{decode_image, DecodedImage};

/// Raw encodings whose images are depth, not camera images (spec/io.md 3.2).
pub fn is_depth_encoding(encoding: &str) -> bool {
    matches!(encoding, "16UC1" | "32FC1")
}

/// Whether a CompressedImage format names the depth-image transport.
pub fn is_depth_format(format: &str) -> bool {
    format.to_lowercase().contains("compresseddepth")
}

/// Channel order of one raw encoding.
#[derive(Clone, Copy)]
enum Layout {
    Rgb,
    Bgr,
    Rgba,
    Bgra,
    Mono8,
    Mono16,
}

impl Layout {
    fn of(encoding: &str) -> Option<Layout> {
        Some(match encoding {
            "rgb8" => Layout::Rgb,
            "bgr8" | "8UC3" => Layout::Bgr,
            "rgba8" => Layout::Rgba,
            "bgra8" | "8UC4" => Layout::Bgra,
            "mono8" | "8UC1" => Layout::Mono8,
            "mono16" | "16UC1" => Layout::Mono16,
            _ => return None,
        })
    }

    fn bytes_per_pixel(self) -> usize {
        match self {
            Layout::Rgb | Layout::Bgr => 3,
            Layout::Rgba | Layout::Bgra => 4,
            Layout::Mono8 => 1,
            Layout::Mono16 => 2,
        }
    }
}

/// Decodes a raw sensor_msgs/Image to RGB (row padding skipped, alpha dropped, grey
/// replicated, mono16 scaled by 1/65535).
pub fn decode_raw_image(img: &Image<'_>) -> Result<DecodedImage, DecodeError> {
    let layout = Layout::of(&img.encoding)
        .ok_or_else(|| DecodeError::ImageEncoding(img.encoding.clone()))?;
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let bpp = layout.bytes_per_pixel();
    if w == 0 || h == 0 {
        return Err(DecodeError::Layout(format!("image size {w} x {h}")));
    }
    if (step as u64) < w as u64 * bpp as u64 {
        return Err(DecodeError::Layout(format!(
            "step {step} < width {w} * {bpp} bytes per pixel ({})",
            img.encoding
        )));
    }
    if (img.data.len() as u64) < step as u64 * h as u64 {
        return Err(DecodeError::Layout(format!(
            "data has {} bytes, step {step} * height {h} needs {}",
            img.data.len(),
            step as u64 * h as u64
        )));
    }
    // The checks bound w * h by the data length, so the buffers are sized by real bytes.
    let mut rgb = Vec::with_capacity(w * h * 3);
    let mut rgb8 = Vec::with_capacity(w * h * 3);
    for row in img.data.chunks_exact(step).take(h) {
        for px in row[..w * bpp].chunks_exact(bpp) {
            let (grey16, c8) = match layout {
                Layout::Rgb | Layout::Rgba => (None, [px[0], px[1], px[2]]),
                Layout::Bgr | Layout::Bgra => (None, [px[2], px[1], px[0]]),
                Layout::Mono8 => (None, [px[0]; 3]),
                Layout::Mono16 => {
                    let b = [px[0], px[1]];
                    let v = if img.is_bigendian != 0 {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    };
                    (Some(v), [((u32::from(v) + 128) / 257) as u8; 3])
                }
            };
            match grey16 {
                Some(v) => rgb.extend([f64::from(v) / 65535.0; 3]),
                None => rgb.extend(c8.map(|c| f64::from(c) / 255.0)),
            }
            rgb8.extend(c8);
        }
    }
    Ok(DecodedImage {
        width: w,
        height: h,
        rgb,
        rgb8,
        exif_orientation: None,
    })
}

/// Which codec a CompressedImage declares or carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Codec {
    Jpeg,
    Png,
}

fn codec_of_magic(data: &[u8]) -> Option<Codec> {
    if data.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Codec::Jpeg)
    } else if data.starts_with(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]) {
        Some(Codec::Png)
    } else {
        None
    }
}

/// Decodes a CompressedImage (JPEG or PNG, spec/io.md 2.8). Returns the image and whether the
/// declared format disagreed with the data's signature (the caller warns once per topic).
pub fn decode_compressed_image(
    msg: &CompressedImage<'_>,
    name: &str,
) -> Result<(DecodedImage, bool), DecodeError> {
    let format = msg.format.to_lowercase();
    if format.contains("compresseddepth") {
        return Err(DecodeError::CompressedDepth(msg.format.clone()));
    }
    let declared = if format.contains("jpeg") || format.contains("jpg") {
        Some(Codec::Jpeg)
    } else if format.contains("png") {
        Some(Codec::Png)
    } else {
        None
    };
    let magic = codec_of_magic(msg.data);
    if declared.is_none() && magic.is_none() {
        return Err(DecodeError::UnknownFormat(msg.format.clone()));
    }
    let mismatch = matches!((declared, magic), (Some(d), Some(m)) if d != m);
    let image = decode_image(msg.data, name).map_err(|e| DecodeError::Compressed(e.to_string()))?;
    Ok((image, mismatch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::Header;

    fn raw<'a>(enc: &str, w: u32, h: u32, step: u32, big: u8, data: &'a [u8]) -> Image<'a> {
        Image {
            header: Header::default(),
            height: h,
            width: w,
            encoding: enc.into(),
            is_bigendian: big,
            step,
            data,
        }
    }

    #[test]
    fn row_padding_and_channel_orders() {
        // 2 x 2 bgr8 with 2 padding bytes per row
        let data = [1, 2, 3, 4, 5, 6, 99, 99, 7, 8, 9, 10, 11, 12, 99, 99];
        let img = decode_raw_image(&raw("bgr8", 2, 2, 8, 0, &data)).unwrap();
        assert_eq!(img.rgb8, vec![3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]);
        assert_eq!(img.rgb[0], 3.0 / 255.0);
        let rgba = [1, 2, 3, 255, 4, 5, 6, 0];
        assert_eq!(
            decode_raw_image(&raw("rgba8", 2, 1, 8, 0, &rgba))
                .unwrap()
                .rgb8,
            vec![1, 2, 3, 4, 5, 6]
        );
        assert_eq!(
            decode_raw_image(&raw("8UC4", 2, 1, 8, 0, &rgba))
                .unwrap()
                .rgb8,
            vec![3, 2, 1, 6, 5, 4]
        );
        assert_eq!(
            decode_raw_image(&raw("mono8", 2, 1, 2, 0, &[7, 9]))
                .unwrap()
                .rgb8,
            vec![7, 7, 7, 9, 9, 9]
        );
        assert_eq!(
            decode_raw_image(&raw("rgb8", 1, 1, 3, 0, &[1, 2, 3]))
                .unwrap()
                .rgb8,
            vec![1, 2, 3]
        );
    }

    #[test]
    fn mono16_both_byte_orders() {
        let le = decode_raw_image(&raw("mono16", 1, 1, 2, 0, &[0x01, 0x02])).unwrap();
        assert_eq!(le.rgb, vec![513.0 / 65535.0; 3]);
        assert_eq!(le.rgb8, vec![2; 3]);
        let be = decode_raw_image(&raw("mono16", 1, 1, 2, 1, &[0xFF, 0xFF])).unwrap();
        assert_eq!(be.rgb, vec![1.0; 3]);
        assert_eq!(be.rgb8, vec![255; 3]);
    }

    #[test]
    fn bad_images() {
        let e = decode_raw_image(&raw("bayer_rggb8", 1, 1, 1, 0, &[0])).unwrap_err();
        assert_eq!(e.to_string(), "unsupported image encoding bayer_rggb8");
        assert!(decode_raw_image(&raw("32FC1", 1, 1, 4, 0, &[0; 4])).is_err());
        assert!(decode_raw_image(&raw("rgb8", 0, 1, 3, 0, &[0; 3])).is_err());
        assert!(decode_raw_image(&raw("rgb8", 2, 1, 5, 0, &[0; 6])).is_err());
        assert!(decode_raw_image(&raw("rgb8", 1, 2, 3, 0, &[0; 5])).is_err());
        let huge = raw("rgb8", u32::MAX, u32::MAX, u32::MAX, 0, &[0; 16]);
        assert!(decode_raw_image(&huge).is_err());
    }

    #[test]
    fn compressed_format_rules() {
        let msg = |format: &str, data: &'static [u8]| CompressedImage {
            header: Header::default(),
            format: format.into(),
            data,
        };
        let e = decode_compressed_image(&msg("16UC1; compressedDepth png", b"x"), "m").unwrap_err();
        assert!(matches!(e, DecodeError::CompressedDepth(_)));
        let e = decode_compressed_image(&msg("", b"not an image"), "m").unwrap_err();
        assert!(e.to_string().contains("format \"\""), "{e}");
        let e = decode_compressed_image(&msg("jpeg", b"\xFF\xD8\xFFgarbage"), "m").unwrap_err();
        assert!(matches!(e, DecodeError::Compressed(_)), "{e}");
    }
}
