//! Image decoding to RGB in [0, 1] (spec/pipeline.md 1.1).

use std::io::Cursor;
use std::path::Path;

use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader, Limits};

use crate::Error;

/// Largest image accepted, in pixels (about 8660 x 5773). The decoded f64 RGB alone takes
/// 24 bytes per pixel, so this bounds one frame's image to about 1.2 GB; a header claiming
/// more is rejected before any pixel is decoded (decompression bombs).
pub const MAX_PIXELS: u64 = 50_000_000;

/// Bytes the decoder itself may allocate (the 16-bit RGBA of [`MAX_PIXELS`] is 400 MB).
const MAX_DECODER_ALLOC: u64 = 512 << 20;

/// An image as read, in the pixel order stored in the file (EXIF orientation ignored).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedImage {
    /// Width W in pixels (>= 1).
    pub width: usize,
    /// Height H in pixels (>= 1).
    pub height: usize,
    /// H * W * 3 interleaved RGB in [0, 1]: 8-bit samples / 255, 16-bit samples / 65535,
    /// grey replicated, alpha dropped, palettes expanded, low bit depths expanded to 8 bits.
    pub rgb: Vec<f64>,
    /// H * W * 3 interleaved 8-bit RGB (16-bit samples as round(v / 257)), for point clouds.
    pub rgb8: Vec<u8>,
    /// `Some(o)` when the file carries an EXIF orientation `o` other than 1 (the frame gets
    /// the warning `exif_orientation_ignored`); `None` without one or when it is 1.
    pub exif_orientation: Option<u32>,
}

/// Reads and decodes the image at `path`; the format is recognised from the content.
pub fn read_image(path: &Path) -> Result<DecodedImage, Error> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::io(&name, e))?;
    decode_image(&bytes, &name)
}

/// Decodes an encoded PNG or JPEG; `name` is used in error messages.
pub fn decode_image(bytes: &[u8], name: &str) -> Result<DecodedImage, Error> {
    let fail = |reason: String| Error::Image {
        file: name.to_string(),
        reason,
    };
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    match reader.format() {
        None => return Err(fail("not a supported image format (PNG or JPEG)".into())),
        // The JPEG decoder fills missing data with grey instead of failing.
        Some(ImageFormat::Jpeg) if !jpeg_reaches_end(bytes) => {
            return Err(fail("truncated JPEG (no end-of-image marker)".into()))
        }
        Some(ImageFormat::Png) => check_png_palette(bytes).map_err(fail)?,
        Some(_) => {}
    }
    let mut decoder = reader
        .into_decoder()
        .map_err(|e| fail(format!("cannot decode: {e}")))?;
    let (width, height) = decoder.dimensions();
    check_dimensions(width, height).map_err(fail)?;
    let mut limits = Limits::default();
    limits.max_alloc = Some(MAX_DECODER_ALLOC);
    decoder
        .set_limits(limits)
        .map_err(|e| fail(format!("cannot decode: {e}")))?;
    // An unreadable orientation tag is ignored like the orientation itself.
    let exif_orientation = decoder
        .orientation()
        .ok()
        .map(|o| u32::from(o.to_exif()))
        .filter(|&o| o != 1);
    let image =
        DynamicImage::from_decoder(decoder).map_err(|e| fail(format!("cannot decode: {e}")))?;
    let (rgb, rgb8) = to_rgb(&image).map_err(fail)?;
    Ok(DecodedImage {
        width: width as usize,
        height: height as usize,
        rgb,
        rgb8,
        exif_orientation,
    })
}

/// True iff the JPEG's marker structure reaches its end-of-image marker: segments are
/// skipped by their lengths (so an EXIF thumbnail's markers do not count) and each scan's
/// entropy-coded data up to the next marker.
fn jpeg_reaches_end(bytes: &[u8]) -> bool {
    const EOI: u8 = 0xD9;
    let is_marker = |b: u8| b != 0x00 && b != 0xFF && !(0xD0..=0xD7).contains(&b);
    let mut i = 2; // after SOI
    loop {
        // Fill bytes and stray data before a marker are skipped, as libjpeg does.
        while i + 1 < bytes.len() && !(bytes[i] == 0xFF && is_marker(bytes[i + 1])) {
            i += 1;
        }
        let Some(&marker) = bytes.get(i + 1) else {
            return false;
        };
        match marker {
            EOI => return true,
            0x01 | 0xD8 => i += 2,
            _ => {
                let Some(length) = bytes.get(i + 2..i + 4) else {
                    return false;
                };
                // After a scan header, its entropy-coded data is skipped by the search above.
                i += 2 + usize::from(u16::from_be_bytes([length[0], length[1]]));
            }
        }
    }
}

/// Checks the PLTE chunk length, which the `png` crate (0.18) indexes without checking: a
/// PLTE that is not 3 x (1..=256) bytes panics inside its palette expansion (found by
/// fuzzing, issue 9; the PNG standard makes such a file invalid). Chunks are walked up to
/// the first IDAT; anything else malformed is left to the decoder.
fn check_png_palette(bytes: &[u8]) -> Result<(), String> {
    let mut at = 8; // after the signature
    while let Some(header) = bytes.get(at..at + 8) {
        let len = u32::from_be_bytes([header[0], header[1], header[2], header[3]]) as usize;
        match &header[4..8] {
            b"PLTE" if !len.is_multiple_of(3) || !(3..=768).contains(&len) => {
                return Err(format!(
                    "PNG chunk PLTE has {len} bytes, not 3 x 1..256 palette entries"
                ));
            }
            b"IDAT" | b"IEND" => break,
            _ => {}
        }
        // length, type, data, CRC
        match at.checked_add(12).and_then(|a| a.checked_add(len)) {
            Some(next) => at = next,
            None => break,
        }
    }
    Ok(())
}

/// Rejects empty images and images above [`MAX_PIXELS`].
fn check_dimensions(width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 {
        return Err(format!("image has size {width}x{height}"));
    }
    if u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(format!(
            "image of {width}x{height} pixels exceeds the limit of {MAX_PIXELS} pixels"
        ));
    }
    Ok(())
}

/// Converts a decoded image to ([0, 1] f64 RGB, 8-bit RGB), both interleaved H x W x 3.
fn to_rgb(image: &DynamicImage) -> Result<(Vec<f64>, Vec<u8>), String> {
    match image {
        DynamicImage::ImageLuma8(i) => Ok(expand8(i.as_raw(), 1)),
        DynamicImage::ImageLumaA8(i) => Ok(expand8(i.as_raw(), 2)),
        DynamicImage::ImageRgb8(i) => Ok(expand8(i.as_raw(), 3)),
        DynamicImage::ImageRgba8(i) => Ok(expand8(i.as_raw(), 4)),
        DynamicImage::ImageLuma16(i) => Ok(expand16(i.as_raw(), 1)),
        DynamicImage::ImageLumaA16(i) => Ok(expand16(i.as_raw(), 2)),
        DynamicImage::ImageRgb16(i) => Ok(expand16(i.as_raw(), 3)),
        DynamicImage::ImageRgba16(i) => Ok(expand16(i.as_raw(), 4)),
        other => Err(format!("unsupported pixel type {:?}", other.color())),
    }
}

/// Expands pixels of `channels` 8-bit samples (grey, grey+alpha, RGB, RGBA) to RGB.
fn expand8(samples: &[u8], channels: usize) -> (Vec<f64>, Vec<u8>) {
    let rgb8 = to_rgb_samples(samples, channels);
    let rgb = rgb8.iter().map(|&s| f64::from(s) / 255.0).collect();
    (rgb, rgb8)
}

/// Expands pixels of `channels` 16-bit samples to RGB, keeping the full precision.
fn expand16(samples: &[u16], channels: usize) -> (Vec<f64>, Vec<u8>) {
    let rgb16 = to_rgb_samples(samples, channels);
    let rgb = rgb16.iter().map(|&s| f64::from(s) / 65535.0).collect();
    // round(v / 257) in integers: (v + 128) / 257 never exceeds 255 for v <= 65535.
    let rgb8 = rgb16
        .iter()
        .map(|&s| ((u32::from(s) + 128) / 257) as u8)
        .collect();
    (rgb, rgb8)
}

/// Keeps the colour of each pixel as three samples: grey replicated, alpha dropped.
fn to_rgb_samples<T: Copy>(samples: &[T], channels: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(samples.len() / channels * 3);
    for pixel in samples.chunks_exact(channels) {
        if channels < 3 {
            out.extend_from_slice(&[pixel[0]; 3]);
        } else {
            out.extend_from_slice(&pixel[..3]);
        }
    }
    out
}
