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

/// LayerNorm of each row of `x` (width `weight.len()`) into `out`.
fn normalize_rows(x: &[f32], weight: &[f32], bias: &[f32], out: &mut [f32]) {
    let d = weight.len();
    assert!(
        bias.len() == d && x.len() == out.len() && x.len().is_multiple_of(d),
        "LayerNorm shapes"
    );
    #[cfg(target_arch = "x86_64")]
    if d.is_multiple_of(16) && std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is present; the shapes are checked above.
        return unsafe { normalize_rows_avx512(x, weight, bias, out) };
    }
    normalize_rows_portable(x, weight, bias, out)
}

/// [`normalize_rows`] in plain Rust.
fn normalize_rows_portable(x: &[f32], weight: &[f32], bias: &[f32], out: &mut [f32]) {
    let d = weight.len();
    for (out, x) in out.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
        let n = d as f32;
        let mean = lane_sum(x.iter().copied()) / n;
        let var = lane_sum(x.iter().map(|&v| (v - mean) * (v - mean))) / n;
        let inv = 1.0 / (var + LN_EPS).sqrt();
        for (((o, &v), &w), &b) in out.iter_mut().zip(x).zip(weight).zip(bias) {
            *o = (v - mean) * inv * w + b;
        }
    }
}

/// [`normalize_rows`] for widths that are whole vectors: one vector register is exactly
/// [`lane_sum`]'s 16 partial sums, and each value goes through the same operations in the
/// same order (no FMA), so the result is bit-identical to the portable loop.
///
/// # Safety
/// AVX-512F must be present; `weight.len()` is a multiple of 16 and divides `x.len()`,
/// `bias.len() == weight.len()`, `out.len() == x.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn normalize_rows_avx512(x: &[f32], weight: &[f32], bias: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::*;
    let d = weight.len();
    let n = d as f32;
    let lanes_sum = |v: __m512| {
        let mut l = [0.0f32; 16];
        _mm512_storeu_ps(l.as_mut_ptr(), v);
        l.iter().sum::<f32>()
    };
    for (o, x) in out.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
        let (xp, op) = (x.as_ptr(), o.as_mut_ptr());
        let mut acc = _mm512_setzero_ps();
        for k in (0..d).step_by(16) {
            acc = _mm512_add_ps(acc, _mm512_loadu_ps(xp.add(k)));
        }
        let mean = _mm512_set1_ps(lanes_sum(acc) / n);
        let mut acc = _mm512_setzero_ps();
        for k in (0..d).step_by(16) {
            let c = _mm512_sub_ps(_mm512_loadu_ps(xp.add(k)), mean);
            acc = _mm512_add_ps(acc, _mm512_mul_ps(c, c));
        }
        let inv = _mm512_set1_ps(1.0 / (lanes_sum(acc) / n + LN_EPS).sqrt());
        for k in (0..d).step_by(16) {
            let c = _mm512_sub_ps(_mm512_loadu_ps(xp.add(k)), mean);
            let scaled = _mm512_mul_ps(
                _mm512_mul_ps(c, inv),
                _mm512_loadu_ps(weight.as_ptr().add(k)),
            );
            _mm512_storeu_ps(
                op.add(k),
                _mm512_add_ps(scaled, _mm512_loadu_ps(bias.as_ptr().add(k))),
            );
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
    fn vector_path_is_bit_identical_to_the_portable_loop() {
        for d in [16, 48, 384] {
            let rows = 9;
            let x: Vec<f32> = random(rows * d, d as u64)
                .iter()
                .map(|v| 3.0 * v + 0.5)
                .collect();
            let (w, b) = (random(d, 1), random(d, 2));
            let mut want = vec![0.0; rows * d];
            normalize_rows_portable(&x, &w, &b, &mut want);
            let mut got = vec![0.0; rows * d];
            normalize_rows(&x, &w, &b, &mut got);
            assert!(
                got.iter()
                    .zip(&want)
                    .all(|(a, e)| a.to_bits() == e.to_bits()),
                "LayerNorm d={d}: vector and portable paths differ"
            );
        }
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
