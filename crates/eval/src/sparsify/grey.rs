//! The grey image of `sparsify` step 1: OpenCV 5's
//! `cvtColor(imread(path, IMREAD_COLOR), COLOR_BGR2GRAY)`.

use std::path::Path;

use image::DynamicImage;

use crate::Error;

/// An 8-bit grey image, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyImage {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// width * height samples.
    pub data: Vec<u8>,
}

/// OpenCV's fixed-point BGR2GRAY for 8-bit samples (15-bit coefficients, round half up);
/// verified against opencv-python 5.1 on all 2^24 colours (tools/make_eval_fixtures.py).
fn bgr_to_grey(r: u8, g: u8, b: u8) -> u8 {
    let y = (u32::from(b) * 3735 + u32::from(g) * 19235 + u32::from(r) * 9798 + (1 << 14)) >> 15;
    // The coefficients sum to 2^15, so y <= 255.
    y as u8
}

/// imread reduces 16-bit samples to 8 bits by dropping the low byte.
fn reduce16(v: u16) -> u8 {
    (v >> 8) as u8
}

/// Decodes an image (PNG or JPEG) to OpenCV's grey: grey images as they are, colour through
/// [`bgr_to_grey`], alpha ignored, 16-bit samples shifted right by 8, palettes and low bit
/// depths expanded as libpng does. `name` labels errors.
///
/// Two deliberate departures from `imread`: EXIF orientation is ignored (spec/pipeline.md
/// 1.1: points must refer to the stored pixel grid that `infer` uses), and JPEGs are
/// decoded by the `image` crate, which can differ from libjpeg-turbo by a few levels (1.1).
pub fn decode_grey(bytes: &[u8], name: &str) -> Result<GreyImage, Error> {
    let fail = |reason: String| Error::Image {
        file: name.to_string(),
        reason,
    };
    let img = image::load_from_memory(bytes).map_err(|e| fail(e.to_string()))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    if width == 0 || height == 0 {
        return Err(fail("the image has no pixels".into()));
    }
    let data: Vec<u8> = match img {
        DynamicImage::ImageLuma8(i) => i.into_raw(),
        DynamicImage::ImageLumaA8(i) => i.pixels().map(|p| p.0[0]).collect(),
        DynamicImage::ImageRgb8(i) => i
            .pixels()
            .map(|p| bgr_to_grey(p.0[0], p.0[1], p.0[2]))
            .collect(),
        DynamicImage::ImageRgba8(i) => i
            .pixels()
            .map(|p| bgr_to_grey(p.0[0], p.0[1], p.0[2]))
            .collect(),
        DynamicImage::ImageLuma16(i) => i.pixels().map(|p| reduce16(p.0[0])).collect(),
        DynamicImage::ImageLumaA16(i) => i.pixels().map(|p| reduce16(p.0[0])).collect(),
        DynamicImage::ImageRgb16(i) => i
            .pixels()
            .map(|p| bgr_to_grey(reduce16(p.0[0]), reduce16(p.0[1]), reduce16(p.0[2])))
            .collect(),
        DynamicImage::ImageRgba16(i) => i
            .pixels()
            .map(|p| bgr_to_grey(reduce16(p.0[0]), reduce16(p.0[1]), reduce16(p.0[2])))
            .collect(),
        other => return Err(fail(format!("unsupported sample type {:?}", other.color()))),
    };
    Ok(GreyImage {
        width,
        height,
        data,
    })
}

/// Reads and decodes an image file with [`decode_grey`].
pub fn read_grey(path: &Path) -> Result<GreyImage, Error> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| Error::Image {
        file: name.clone(),
        reason: e.to_string(),
    })?;
    decode_grey(&bytes, &name)
}
