//! Conversion of the network output to metric depth (pipeline.md 4). The bilinear
//! upsampling to the image size comes first and is done by the caller.

/// Metric depth in metres for every upsampled network output value `p` (an estimate of the
/// encoded value d_s): d_min * f / (f_c * p) in f64, clamped to `[d_min, d_max]`, rounded
/// to f32. A NaN, infinite or non-positive p gives `d_max`.
///
/// `focal` is the f of [`crate::focal_length`], the one the input was encoded with.
pub fn to_metric_depth(
    p_upsampled: &[f32],
    focal: f64,
    canonical_focal: f64,
    d_min: f64,
    d_max: f64,
) -> Vec<f32> {
    p_upsampled
        .iter()
        .map(|&p| {
            let p = f64::from(p);
            let depth = if p.is_finite() && p > 0.0 {
                // max then min, as numpy's clip: no panic when d_min > d_max.
                (d_min * focal / (canonical_focal * p))
                    .max(d_min)
                    .min(d_max)
            } else {
                d_max
            };
            depth as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{fixture_json, json_f64, json_str, json_usize, read_tensor, Diff};
    use crate::{focal_length, network_input_size, FocalReference};

    /// Relative tolerance of pipeline.md 4 on the depth from `p_upsampled`.
    const DEPTH_TOLERANCE: f64 = 1e-6;

    #[test]
    fn spec_examples() {
        // f = 600, f_c = 900, d_min = 0.5, d_max = 80.
        let p = [
            0.066_666_7,
            1.0,
            0.001,
            0.0,
            -0.25,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-30,
        ];
        let depth = to_metric_depth(&p, 600.0, 900.0, 0.5, 80.0);
        assert!((depth[0] - 5.0).abs() < 1e-5, "{}", depth[0]);
        assert_eq!(&depth[1..], [0.5, 80.0, 80.0, 80.0, 80.0, 80.0, 80.0, 80.0]);
    }

    #[test]
    fn inverts_the_encoding() {
        // p = d_s of a depth inside the range gives that depth back, within f32 rounding.
        for depth in [0.5, 0.75, 3.0, 12.5, 79.99, 80.0] {
            let focal = 643.125;
            let p = (0.5 * focal / (900.0 * depth)) as f32;
            let got = f64::from(to_metric_depth(&[p], focal, 900.0, 0.5, 80.0)[0]);
            assert!((got - depth).abs() <= depth * 2e-7, "{depth}: {got}");
        }
    }

    #[test]
    fn inverted_range_does_not_panic() {
        // d_min > d_max is the caller's to reject; the conversion stays total (numpy clip order).
        assert_eq!(to_metric_depth(&[0.5], 600.0, 900.0, 10.0, 1.0), [1.0]);
    }

    #[test]
    fn fixture_cases() {
        let cases = fixture_json("output_cases.json");
        let cases = cases["cases"].as_array().expect("output_cases.json: cases");
        assert_eq!(cases.len(), 4, "number of output cases");
        for case in cases {
            let name = json_str(case, "name");
            let file = json_str(case, "file");
            let [width, height, s] =
                ["image_width", "image_height", "input_size"].map(|k| json_usize(case, k));
            let (w_in, _) = network_input_size(width, height, s);
            assert_eq!(w_in, json_usize(case, "input_width"), "{name}");
            // The reader scales fx by W / width (pipeline.md 1.2).
            let intrinsics = &case["intrinsics"];
            let fx = json_f64(intrinsics, "fx") * (width as f64 / json_f64(intrinsics, "width"));
            let reference: FocalReference = json_str(case, "focal_reference")
                .parse()
                .expect("focal reference");
            let focal = focal_length(reference, fx, width, w_in);
            assert_eq!(focal, json_f64(case, "focal"), "{name}: focal");

            let (shape, p_up) = read_tensor(file, "p_upsampled").expect("p_upsampled");
            assert_eq!(shape, [height, width], "{name}: p_upsampled shape");
            let (_, want) = read_tensor(file, "depth").expect("depth");
            let [fc, d_min, d_max] =
                ["canonical_focal", "d_min", "d_max"].map(|k| json_f64(case, k));
            let p32: Vec<f32> = p_up.iter().map(|&p| p as f32).collect();
            let got: Vec<f64> = to_metric_depth(&p32, focal, fc, d_min, d_max)
                .into_iter()
                .map(f64::from)
                .collect();
            Diff::new(&got, &want, DEPTH_TOLERANCE, true)
                .check(&format!("{name} depth (relative)"));
            for (i, (&p, &d)) in p_up.iter().zip(&got).enumerate() {
                assert!(
                    (d_min..=d_max).contains(&d),
                    "{name}: depth {d} at {i} outside the range"
                );
                if !(p.is_finite() && p > 0.0) {
                    assert_eq!(d, d_max, "{name}: p = {p} at {i}");
                }
            }
            let special = p_up
                .iter()
                .filter(|p| !(p.is_finite() && **p > 0.0))
                .count();
            println!("{name}: {special} non-finite or non-positive upsampled values");
        }
    }
}
