//! 16-bit greyscale PNG depth in millimetres (spec/io.md 1.3).

use std::io::Cursor;

use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{ColorType, ExtendedColorType, ImageDecoder, ImageEncoder, Limits};

use super::{check_len, is_valid, DepthMap};
use crate::Error;

/// Encodes a W x H depth map as a 16-bit grey PNG of millimetres: invalid (non-finite or
/// <= 0) -> 0, else floor(d * 1000 + 0.5) clamped to [1, 65535]. Returns the bytes and the
/// number of pixels that saturated (above 65535 mm before the clamp).
pub fn encode_png16(width: usize, height: usize, depth: &[f32]) -> Result<(Vec<u8>, usize), Error> {
    let fail = |reason: String| Error::depth("16-bit PNG output", reason);
    check_len(width, height, depth).map_err(fail)?;
    let (w, h) = dimensions(width, height).map_err(fail)?;
    let mut saturated = 0;
    let mut samples = Vec::with_capacity(2 * depth.len());
    for &d in depth {
        let mm = if is_valid(d) {
            let mm = (f64::from(d) * 1000.0 + 0.5).floor();
            if mm > 65535.0 {
                saturated += 1;
            }
            mm.clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        samples.extend_from_slice(&mm.to_ne_bytes());
    }
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&samples, w, h, ExtendedColorType::L16)
        .map_err(|e| fail(format!("cannot encode: {e}")))?;
    Ok((bytes, saturated))
}

/// Image dimensions as the PNG encoder takes them.
pub(super) fn dimensions(width: usize, height: usize) -> Result<(u32, u32), String> {
    match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(format!("{width}x{height} is too large for a PNG")),
    }
}

/// Decodes a 16-bit greyscale PNG: 0 -> NaN (no value), else value / 1000 m.
pub(super) fn decode(bytes: &[u8]) -> Result<DepthMap, String> {
    let mut decoder =
        PngDecoder::new(Cursor::new(bytes)).map_err(|e| format!("not a readable PNG: {e}"))?;
    let (w, h) = decoder.dimensions();
    let (width, height) = (w as usize, h as usize);
    super::check_size(width, height)?;
    if decoder.color_type() != ColorType::L16 {
        return Err(format!(
            "a depth PNG must be 16-bit greyscale, this one decodes as {:?}",
            decoder.color_type()
        ));
    }
    decoder
        .set_limits(Limits::default())
        .map_err(|e| format!("cannot decode PNG: {e}"))?;
    let mut raw = vec![0u8; width * height * 2];
    decoder
        .read_image(&mut raw)
        .map_err(|e| format!("cannot decode PNG: {e}"))?;
    let data = raw
        .chunks_exact(2)
        .map(|s| match u16::from_ne_bytes([s[0], s[1]]) {
            0 => f32::NAN,
            mm => f32::from(mm) / 1000.0,
        })
        .collect();
    Ok(DepthMap {
        width,
        height,
        data,
        warnings: Vec::new(),
    })
}
