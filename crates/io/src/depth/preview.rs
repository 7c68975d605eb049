//! Preview PNG: inverse depth through the Turbo colour map (spec/io.md 1.6).

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};

use super::png16::dimensions;
use super::turbo::TURBO;
use super::{check_len, is_valid};
use crate::Error;

/// Encodes an 8-bit RGB preview of a W x H depth map: q = 1 / d over the valid pixels,
/// stretched between its 2nd and 98th percentiles, coloured with Turbo (near = red);
/// invalid pixels black.
pub fn encode_preview(width: usize, height: usize, depth: &[f32]) -> Result<Vec<u8>, Error> {
    let fail = |reason: String| Error::depth("preview output", reason);
    check_len(width, height, depth).map_err(fail)?;
    let (w, h) = dimensions(width, height).map_err(fail)?;
    let inverse = |d: f32| 1.0 / f64::from(d);
    let mut sorted: Vec<f64> = depth
        .iter()
        .copied()
        .filter(|&d| is_valid(d))
        .map(inverse)
        .collect();
    sorted.sort_unstable_by(f64::total_cmp);
    let (lo, hi) = (percentile(&sorted, 2.0), percentile(&sorted, 98.0));
    let mut rgb = Vec::with_capacity(3 * depth.len());
    for &d in depth {
        if !is_valid(d) {
            rgb.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let t = if hi > lo {
            ((inverse(d) - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let index = (255.0 * t + 0.5).floor() as usize;
        rgb.extend_from_slice(&TURBO[index.min(255)]);
    }
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&rgb, w, h, ExtendedColorType::Rgb8)
        .map_err(|e| fail(format!("cannot encode: {e}")))?;
    Ok(bytes)
}

/// The p-th percentile of sorted values with linear interpolation (numpy's default: position
/// p / 100 * (n - 1)); NaN for no values.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return f64::NAN;
    };
    let position = p / 100.0 * last as f64;
    let below = position.floor() as usize;
    let above = (below + 1).min(last);
    let fraction = position - below as f64;
    sorted[below] + (sorted[above] - sorted[below]) * fraction
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn percentile_interpolates_like_numpy() {
        // numpy.percentile([1, 2, 4, 8], [0, 2, 50, 98, 100]) = 1, 1.06, 3, 7.76, 8.
        let v = [1.0, 2.0, 4.0, 8.0];
        let expect = [
            (0.0, 1.0),
            (2.0, 1.06),
            (50.0, 3.0),
            (98.0, 7.76),
            (100.0, 8.0),
        ];
        for (p, want) in expect {
            let got = percentile(&v, p);
            assert!((got - want).abs() < 1e-12, "p{p}: {got} vs {want}");
        }
        assert_eq!(percentile(&[5.0], 98.0), 5.0);
        assert!(percentile(&[], 2.0).is_nan());
    }
}
