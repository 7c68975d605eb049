//! Conversion of the network output to metric depth (pipeline.md 4). The bilinear
//! upsampling to the image size comes first and is done by the caller.

/// Metric depth in metres for every upsampled network output value `p` (an estimate of the
/// encoded value d_s): d_min * f / (f_c * p) in f64, clamped to [`d_min`, `d_max`], rounded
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
