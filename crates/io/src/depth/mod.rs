//! Depth maps on disk (spec/io.md 1.1-1.6).
//!
//! The encoders are pure: they return the file's bytes, so that a frame can stage all of
//! its files before renaming any (crate::atomic). [`read_depth`] reads the three depth
//! formats for `eval`.

mod exr;
mod npy;
mod ply;
mod png16;
mod preview;
mod turbo;

use std::path::Path;

pub use self::exr::encode_exr;
pub use self::npy::encode_npy;
pub use self::ply::encode_ply;
pub use self::png16::encode_png16;
pub use self::preview::encode_preview;

use crate::Error;

/// A depth map as read: H x W f32 metres, row-major; a pixel is valid iff finite and > 0.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Width W.
    pub width: usize,
    /// Height H.
    pub height: usize,
    /// H * W values, row v then column u; invalid pixels as stored (NaN for PNG zeros).
    pub data: Vec<f32>,
    /// Non-fatal remarks about the file (e.g. an EXR data window unlike its display window).
    pub warnings: Vec<String>,
}

/// Reads a depth file by its extension (case-insensitive): `.exr` (channel per spec/io.md
/// 1.2, or `exr_channel` when given), `.png` (16-bit grey millimetres), `.npy`.
pub fn read_depth(path: &Path, exr_channel: Option<&str>) -> Result<DepthMap, Error> {
    let name = path.display().to_string();
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let read = || std::fs::read(path).map_err(|e| Error::io(&name, e));
    let result = match extension.as_deref() {
        Some("exr") => exr::decode(&read()?, exr_channel),
        Some("png") => png16::decode(&read()?),
        Some("npy") => npy::decode(&read()?),
        _ => Err("not a depth file (expected .exr, .png or .npy)".to_string()),
    };
    result.map_err(|reason| Error::depth(&name, reason))
}

/// Checks that a depth slice holds `width * height` values (an encoder's precondition).
fn check_len(width: usize, height: usize, depth: &[f32]) -> Result<(), String> {
    if width.checked_mul(height) == Some(depth.len()) && width > 0 && height > 0 {
        Ok(())
    } else {
        Err(format!(
            "depth map of {width}x{height} pixels needs {} values, got {}",
            width.saturating_mul(height),
            depth.len()
        ))
    }
}

/// True iff a depth value is usable: finite and > 0.
fn is_valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Largest depth map a reader accepts, in pixels (the image limit of the crate).
const MAX_PIXELS: u64 = crate::image::MAX_PIXELS;

/// Rejects sizes read from a file above [`MAX_PIXELS`] or empty.
fn check_size(width: usize, height: usize) -> Result<(), String> {
    let pixels = (width as u64).saturating_mul(height as u64);
    if pixels == 0 || pixels > MAX_PIXELS {
        Err(format!(
            "depth map of {width}x{height} pixels is empty or exceeds the limit of {MAX_PIXELS} pixels"
        ))
    } else {
        Ok(())
    }
}
