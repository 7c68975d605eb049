//! LayerNorm over the last axis (eps 1e-6, biased variance).

use rayon::prelude::*;

/// LayerNorm epsilon of DINOv2 (spec 2.1).
pub(crate) const LN_EPS: f32 = 1e-6;

/// Per-channel affine parameters of a LayerNorm.
pub(crate) struct LayerNorm {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// Rows handled per rayon task: enough work to amortise the scheduling.
const ROWS_PER_TASK: usize = 32;

impl LayerNorm {
    /// `out[r] = (x[r] - mean) / sqrt(var + eps) * weight + bias` for every row of width
    /// `weight.len()`; parallel over rows.
    pub fn forward(&self, x: &[f32], out: &mut [f32]) {
        let d = self.weight.len();
        assert_eq!(x.len(), out.len());
        out.par_chunks_mut(d * ROWS_PER_TASK)
            .zip(x.par_chunks(d * ROWS_PER_TASK))
            .for_each(|(out, x)| {
                normalize_rows(x, &self.weight, &self.bias, out);
            });
    }
}

super::math::multiversion! {
    /// LayerNorm of each row of `x` (width `weight.len()`) into `out`. The same operations
    /// in the same order at every vector width, so the AVX-512 build is bit-identical.
    fn normalize_rows(x: &[f32], weight: &[f32], bias: &[f32], out: &mut [f32]) {
        let n = weight.len() as f32;
        for (out, x) in out.chunks_exact_mut(weight.len()).zip(x.chunks_exact(weight.len())) {
            let mean = lane_sum(x.iter().copied()) / n;
            let var = lane_sum(x.iter().map(|&v| (v - mean) * (v - mean))) / n;
            let inv = 1.0 / (var + LN_EPS).sqrt();
            for (((o, &v), &w), &b) in out.iter_mut().zip(x).zip(weight).zip(bias) {
                *o = (v - mean) * inv * w + b;
            }
        }
    }
}

/// Sum with 16 independent partial sums: vectorises and halves the rounding error growth
/// of a single running sum.
#[inline(always)]
fn lane_sum(values: impl Iterator<Item = f32>) -> f32 {
    let mut lanes = [0.0f32; 16];
    for (i, v) in values.enumerate() {
        lanes[i % 16] += v;
    }
    lanes.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    #[test]
    fn matches_f64_reference() {
        let (rows, d) = (67, 45);
        let x: Vec<f32> = random(rows * d, 5).iter().map(|v| v * 3.0 + 0.7).collect();
        let ln = LayerNorm {
            weight: random(d, 6),
            bias: random(d, 7),
        };
        let mut out = vec![0.0; rows * d];
        ln.forward(&x, &mut out);
        let mut expected = vec![0.0; rows * d];
        for r in 0..rows {
            let row: Vec<f64> = x[r * d..(r + 1) * d].iter().map(|&v| v as f64).collect();
            let mean = row.iter().sum::<f64>() / d as f64;
            let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d as f64;
            for c in 0..d {
                let y =
                    (row[c] - mean) / (var + 1e-6).sqrt() * ln.weight[c] as f64 + ln.bias[c] as f64;
                expected[r * d + c] = y as f32;
            }
        }
        assert_close(&out, &expected, 2e-6, "layer_norm");
    }

    #[test]
    fn constant_row_gives_bias() {
        let ln = LayerNorm {
            weight: vec![2.0; 3],
            bias: vec![0.5, -1.0, 3.0],
        };
        let mut out = vec![0.0; 3];
        ln.forward(&[4.0; 3], &mut out);
        assert_eq!(out, [0.5, -1.0, 3.0]);
    }
}
