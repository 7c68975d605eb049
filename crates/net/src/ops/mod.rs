//! The primitive ops of the network (spec section 5) on contiguous f32 buffers.

pub(crate) mod attention;
pub(crate) mod conv;
pub(crate) mod gemm;
pub(crate) mod math;
pub(crate) mod norm;
mod resize;
#[cfg(test)]
pub(crate) mod testutil;

pub use resize::upsample_bilinear_align_corners;
pub(crate) use resize::{bicubic_pos_embed, upsample_planes};

use gemm::{matmul, MatRef};

/// A channel-first feature map `[c, h, w]`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Planes {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub data: Vec<f32>,
}

impl Planes {
    /// Wraps `data`, which must hold `c * h * w` values.
    pub fn new(c: usize, h: usize, w: usize, data: Vec<f32>) -> Planes {
        assert_eq!(data.len(), c * h * w, "planes size");
        Planes { c, h, w, data }
    }

    /// The stage shape `[1, c, h, w]`.
    pub fn stage_shape(&self) -> [usize; 4] {
        [1, self.c, self.h, self.w]
    }
}

/// A linear layer `y = x W^T + b`, `W` stored `[out, in]` as in the checkpoint.
pub(crate) struct Linear {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Linear {
    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.bias.len()
    }

    /// `out[rows, out] = x[rows, in] W^T + b` (the bias is written first, the product
    /// accumulated onto it).
    pub fn forward(&self, x: &[f32], out: &mut [f32]) {
        let n = self.out_dim();
        let k = self.weight.len() / n;
        let rows = x.len() / k;
        assert_eq!(out.len(), rows * n, "linear output size");
        for row in out.chunks_exact_mut(n) {
            row.copy_from_slice(&self.bias);
        }
        matmul(
            rows,
            n,
            k,
            MatRef::rows(x, k),
            MatRef::transposed(&self.weight, k),
            out,
            n,
            true,
            true,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::testutil::{assert_close, random};
    use super::*;

    #[test]
    fn linear_matches_naive() {
        let (rows, k, n) = (9, 7, 5);
        let x = random(rows * k, 11);
        let lin = Linear {
            weight: random(n * k, 12),
            bias: random(n, 13),
        };
        let mut out = vec![0.0; rows * n];
        lin.forward(&x, &mut out);
        let mut expected = vec![0.0; rows * n];
        for r in 0..rows {
            for o in 0..n {
                let dot: f64 = (0..k)
                    .map(|i| x[r * k + i] as f64 * lin.weight[o * k + i] as f64)
                    .sum();
                expected[r * n + o] = (dot + lin.bias[o] as f64) as f32;
            }
        }
        assert_close(&out, &expected, 1e-6, "linear");
    }
}
