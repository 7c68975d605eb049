//! The 3-channel image tensor (pipeline.md 2.3-2.5): cubic resize, ImageNet normalisation,
//! CHW layout, and the 4-channel network input.

use crate::encoder::SparseChannel;
use crate::resize::{CubicResize, CHANNELS};

/// ImageNet mean per channel (R, G, B).
const MEAN: [f64; CHANNELS] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation per channel (R, G, B).
const STD: [f64; CHANNELS] = [0.229, 0.224, 0.225];

/// The normalised image tensor `[3, h_in, w_in]` (CHW, f32) for the network.
///
/// `rgb` is the image as read, `height` x `width` x 3 interleaved RGB in [0, 1] (f64, row
/// major). It is resized to `w_in` x `h_in` with OpenCV `INTER_CUBIC` semantics (not
/// clamped, no antialiasing), normalised per channel in f64 as `(x - mean) / std`, then
/// rounded to f32.
///
/// # Panics
/// If any size is 0 or `rgb.len() != width * height * 3`.
pub fn preprocess(rgb: &[f64], width: usize, height: usize, w_in: usize, h_in: usize) -> Vec<f32> {
    assert!(
        width > 0 && height > 0 && w_in > 0 && h_in > 0,
        "preprocess needs positive sizes, got {width}x{height} -> {w_in}x{h_in}"
    );
    assert_eq!(
        rgb.len(),
        width * height * CHANNELS,
        "rgb length for a {width}x{height} image"
    );
    let resize = CubicResize::new(width, height, w_in, h_in);
    let plane_len = w_in * h_in;
    let mut tensor = vec![0.0_f32; CHANNELS * plane_len];
    resize.for_each_row(rgb, |y, row| {
        for (c, plane) in tensor.chunks_exact_mut(plane_len).enumerate() {
            let out = &mut plane[y * w_in..(y + 1) * w_in];
            for (o, px) in out.iter_mut().zip(row.chunks_exact(CHANNELS)) {
                *o = normalise(px[c], c);
            }
        }
    });
    tensor
}

/// ImageNet normalisation of one resized sample of channel `c`, in f64, then rounded to f32.
fn normalise(value: f64, c: usize) -> f32 {
    ((value - MEAN[c]) / STD[c]) as f32
}

/// The 4-channel network input `[4, H_in, W_in]`: the image tensor of [`preprocess`]
/// (channels 0-2) followed by the sparse channel (channel 3, not normalised).
///
/// # Panics
/// If `image.len() != 3 * sparse.data.len()`.
pub fn network_input(image: &[f32], sparse: &SparseChannel) -> Vec<f32> {
    assert_eq!(
        image.len(),
        CHANNELS * sparse.data.len(),
        "image tensor and sparse channel sizes"
    );
    let mut input = Vec::with_capacity(image.len() + sparse.data.len());
    input.extend_from_slice(image);
    input.extend_from_slice(&sparse.data);
    input
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use serde_json::Value;

    use super::*;
    use crate::test_support::{
        fixture_bytes, fixture_json, json_str, json_usize, read_tensor, Diff,
    };

    /// Tolerance of pipeline.md 2.6 on the normalised tensor.
    const IMAGE_TOLERANCE: f64 = 5e-6;
    /// The f64 resize follows the reference's order of operations, so it should be exact.
    const RESIZED_TOLERANCE: f64 = 1e-12;

    /// HWC from a CHW tensor of `channels` planes.
    fn chw_to_hwc(chw: &[f64], channels: usize) -> Vec<f64> {
        let plane = chw.len() / channels;
        (0..chw.len())
            .map(|k| chw[(k % channels) * plane + k / channels])
            .collect()
    }

    /// The interleaved f64 RGB a case's resize sees: its 8-bit RGB PNG decoded by the
    /// `image` crate, or else its `input_rgb` tensor. When both exist they must agree.
    fn case_rgb(case: &Value, file: &str) -> Vec<f64> {
        let name = json_str(case, "name");
        let png = case
            .get("decoded")
            .and_then(Value::as_str)
            .unwrap_or(json_str(case, "image"));
        let decoded = match image::load_from_memory(&fixture_bytes(png)) {
            Ok(image::DynamicImage::ImageRgb8(img)) => Some(
                img.into_raw()
                    .into_iter()
                    .map(|v| f64::from(v) / 255.0)
                    .collect::<Vec<_>>(),
            ),
            Ok(_) => None,
            Err(e) => panic!("{name}: decoding {png}: {e}"),
        };
        let stored = read_tensor(file, "input_rgb").map(|(_, chw)| chw_to_hwc(&chw, CHANNELS));
        match (decoded, stored) {
            (Some(decoded), Some(stored)) => {
                assert_eq!(
                    decoded, stored,
                    "{name}: decoded {png} differs from input_rgb"
                );
                decoded
            }
            (Some(rgb), None) | (None, Some(rgb)) => rgb,
            (None, None) => panic!("{name}: {png} is not 8-bit RGB and the case has no input_rgb"),
        }
    }

    /// The f64 resize before normalisation, as CHW like the fixtures' `resized`.
    fn resized_chw(rgb: &[f64], width: usize, height: usize, w_in: usize, h_in: usize) -> Vec<f64> {
        let resize = CubicResize::new(width, height, w_in, h_in);
        let mut hwc = Vec::with_capacity(w_in * h_in * CHANNELS);
        resize.for_each_row(rgb, |_, row| hwc.extend_from_slice(row));
        let plane = w_in * h_in;
        (0..hwc.len())
            .map(|k| hwc[(k % plane) * CHANNELS + k / plane])
            .collect()
    }

    #[test]
    fn fixture_cases() {
        let cases = fixture_json("preprocess_cases.json");
        let cases = cases["cases"]
            .as_array()
            .expect("preprocess_cases.json: cases");
        assert_eq!(cases.len(), 16, "number of preprocessing cases");
        let mut failures = Vec::new();
        for case in cases {
            let name = json_str(case, "name");
            let file = json_str(case, "expected");
            let [width, height, s, w_in, h_in] = [
                "width",
                "height",
                "input_size",
                "input_width",
                "input_height",
            ]
            .map(|key| json_usize(case, key));
            assert_eq!(
                crate::network_input_size(width, height, s),
                (w_in, h_in),
                "{name}: network size"
            );
            let rgb = case_rgb(case, file);
            assert_eq!(rgb.len(), width * height * CHANNELS, "{name}: rgb size");

            let (shape, want) =
                read_tensor(file, "image").unwrap_or_else(|| panic!("{name}: no image tensor"));
            assert_eq!(shape, [CHANNELS, h_in, w_in], "{name}: image shape");
            let got: Vec<f64> = preprocess(&rgb, width, height, w_in, h_in)
                .into_iter()
                .map(f64::from)
                .collect();
            let mut checks = vec![(
                format!("{name} image"),
                Diff::new(&got, &want, IMAGE_TOLERANCE, false),
            )];
            if let Some((shape, want)) = read_tensor(file, "resized") {
                assert_eq!(shape, [CHANNELS, h_in, w_in], "{name}: resized shape");
                let got = resized_chw(&rgb, width, height, w_in, h_in);
                checks.push((
                    format!("{name} resized"),
                    Diff::new(&got, &want, RESIZED_TOLERANCE, false),
                ));
            }
            for (what, diff) in checks {
                if std::panic::catch_unwind(|| diff.check(&what)).is_err() {
                    failures.push(what);
                }
            }
        }
        assert!(failures.is_empty(), "failing comparisons: {failures:?}");
    }

    /// Times the paper's resolution, 640x480 -> 686x518 (run with `--nocapture`).
    #[test]
    fn timing_640x480() {
        let (width, height) = (640, 480);
        let (w_in, h_in) = crate::network_input_size(width, height, 518);
        let rgb: Vec<f64> = (0..width * height * CHANNELS)
            .map(|k| (k * 7919 % 256) as f64 / 255.0)
            .collect();
        let mut times: Vec<f64> = (0..21)
            .map(|_| {
                let start = Instant::now();
                let tensor = preprocess(&rgb, width, height, w_in, h_in);
                let elapsed = start.elapsed().as_secs_f64() * 1e3;
                assert_eq!(tensor.len(), CHANNELS * w_in * h_in);
                elapsed
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!(
            "preprocess 640x480 -> {w_in}x{h_in}: min {:.2} ms, median {:.2} ms",
            times[0], times[10]
        );
    }

    #[test]
    fn constant_image_gives_normalised_constant() {
        // Cubic weights sum to 1 (w3 = 1 - w0 - w1 - w2), so a constant stays constant up
        // to the f32 rounding of the weights.
        let rgb: Vec<f64> = [0.2, 0.5, 0.9].repeat(5 * 3);
        let tensor = preprocess(&rgb, 5, 3, 28, 14);
        for (c, plane) in tensor.chunks_exact(28 * 14).enumerate() {
            let want = ([0.2, 0.5, 0.9][c] - MEAN[c]) / STD[c];
            for &v in plane {
                assert!(
                    (f64::from(v) - want).abs() < 1e-6,
                    "channel {c}: {v} vs {want}"
                );
            }
        }
    }

    #[test]
    fn same_size_copies_the_image() {
        // W_in = W and H_in = H: OpenCV copies, and the weights 0, 1, 0, 0 give the same.
        let (w, h) = (28, 14);
        let rgb: Vec<f64> = (0..w * h * CHANNELS)
            .map(|k| (k * 7919 % 256) as f64 / 255.0)
            .collect();
        let tensor = preprocess(&rgb, w, h, w, h);
        for (k, &v) in rgb.iter().enumerate() {
            let (pixel, c) = (k / CHANNELS, k % CHANNELS);
            assert_eq!(
                tensor[c * w * h + pixel],
                normalise(v, c),
                "pixel {pixel}, channel {c}"
            );
        }
    }

    #[test]
    fn layout_is_channel_first() {
        // 1x1 image, no resize beyond replication: every pixel of plane c is channel c.
        let tensor = preprocess(&[1.0, 0.0, 0.5], 1, 1, 14, 14);
        assert_eq!(tensor.len(), 3 * 196);
        let want = [
            (1.0 - 0.485) / 0.229,
            (0.0 - 0.456) / 0.224,
            (0.5 - 0.406) / 0.225,
        ]
        .map(|v: f64| v as f32);
        for (c, plane) in tensor.chunks_exact(196).enumerate() {
            assert!(plane.iter().all(|&v| v == want[c]), "plane {c}");
        }
    }

    #[test]
    fn overshoot_is_not_clamped() {
        // A step edge upscaled: the cubic kernel overshoots below 0 and above 1.
        let mut rgb = vec![0.0; 8 * CHANNELS];
        rgb[4 * CHANNELS..].fill(1.0);
        let resized = resized_chw(&rgb, 8, 1, 32, 1);
        let red = &resized[..32];
        assert!(red.iter().any(|&v| v < 0.0), "{red:?}");
        assert!(red.iter().any(|&v| v > 1.0), "{red:?}");
    }

    #[test]
    fn network_input_appends_the_sparse_channel() {
        let image: Vec<f32> = (0..3 * 196).map(|k| k as f32).collect();
        let sparse = SparseChannel {
            data: vec![0.5; 196],
            patches: 1,
        };
        let input = network_input(&image, &sparse);
        assert_eq!(input.len(), 4 * 196);
        assert_eq!(&input[..3 * 196], &image[..]);
        assert!(input[3 * 196..].iter().all(|&v| v == 0.5));
    }
}
