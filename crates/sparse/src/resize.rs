//! OpenCV `INTER_CUBIC` resize of f64 RGB images (pipeline.md 2.3), bit-exact with
//! `cv2.resize(img_f64, (W_in, H_in), interpolation=cv2.INTER_CUBIC)`.
//!
//! The source coordinate is rounded to f32 and the weights are evaluated in f32, as OpenCV
//! does; the sums are in f64. Computing the coordinate in f64 (PyTorch's `bicubic`) differs
//! by up to 8e-5 after normalisation, so the f32 steps below are deliberate.

/// Interleaved channels per pixel (RGB).
pub(crate) const CHANNELS: usize = 3;

/// The four source taps and their weights for every destination index along one axis.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CubicAxis {
    n_src: usize,
    /// Per destination index, i0 - 1: the first tap before the border clamp (may be < 0).
    first: Vec<i64>,
    /// The f32 weights, widened exactly to f64 for the f64 sums.
    weights: Vec<[f64; 4]>,
}

impl CubicAxis {
    /// Taps and weights for resizing `n_src` samples to `n_dst` (both >= 1).
    pub(crate) fn new(n_src: usize, n_dst: usize) -> Self {
        // OpenCV forms the inverse scale m / n first, then the step as its reciprocal.
        let step = 1.0 / (n_dst as f64 / n_src as f64);
        let (first, weights) = (0..n_dst)
            .map(|i| {
                let x = ((i as f64 + 0.5) * step - 0.5) as f32;
                let floor = x.floor();
                let t = x - floor;
                (floor as i64 - 1, cubic_weights(t).map(f64::from))
            })
            .unzip();
        Self {
            n_src,
            first,
            weights,
        }
    }

    /// Number of destination samples.
    fn len(&self) -> usize {
        self.first.len()
    }

    /// The source indices of destination `i`, clamped to `[0, n_src - 1]` (border replicate).
    pub(crate) fn taps(&self, i: usize) -> [usize; 4] {
        let last = self.n_src as i64 - 1;
        [0, 1, 2, 3].map(|k| (self.first[i] + k).clamp(0, last) as usize)
    }

    /// The weights of destination `i`.
    pub(crate) fn weights(&self, i: usize) -> [f64; 4] {
        self.weights[i]
    }

    /// How many replicated samples must precede and follow the source so that every
    /// destination reads its four taps as one contiguous window.
    fn padding(&self) -> (usize, usize) {
        let min = self.first.iter().copied().min().unwrap_or(0);
        let max = self.first.iter().copied().max().unwrap_or(0) + 3;
        let before = usize::try_from(-min).unwrap_or(0);
        let after = usize::try_from(max - (self.n_src as i64 - 1)).unwrap_or(0);
        (before, after)
    }
}

/// Keys' cubic convolution weights (A = -0.75) at distances t + 1, t, 1 - t, 2 - t, in f32
/// in OpenCV's order of operations; w3 makes the four sum to 1.
fn cubic_weights(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let t1 = t + 1.0;
    let w0 = ((A * t1 - 5.0 * A) * t1 + 8.0 * A) * t1 - 4.0 * A;
    let w1 = ((A + 2.0) * t - (A + 3.0)) * t * t + 1.0;
    let u = 1.0 - t;
    let w2 = ((A + 2.0) * u - (A + 3.0)) * u * u + 1.0;
    let w3 = 1.0 - w0 - w1 - w2;
    [w0, w1, w2, w3]
}

/// Horizontally resized source rows kept for the vertical pass. A destination row's four
/// taps are consecutive source rows (before the clamp), so row r can live in slot r % 4
/// without evicting another tap of the same destination row; rows move forward with the
/// destination row, so each source row is resized at most once.
const ROW_SLOTS: usize = 4;

/// Separable cubic resize of an interleaved RGB image: each needed source row is resized
/// horizontally once, then every destination row is a vertical combination of four of them.
#[derive(Debug, Clone)]
pub(crate) struct CubicResize {
    src_width: usize,
    src_height: usize,
    cols: CubicAxis,
    rows: CubicAxis,
}

impl CubicResize {
    /// A resize from `src_width` x `src_height` to `dst_width` x `dst_height` (all >= 1).
    pub(crate) fn new(
        src_width: usize,
        src_height: usize,
        dst_width: usize,
        dst_height: usize,
    ) -> Self {
        Self {
            src_width,
            src_height,
            cols: CubicAxis::new(src_width, dst_width),
            rows: CubicAxis::new(src_height, dst_height),
        }
    }

    /// Resizes `src` (`[src_height][src_width][3]`) and hands every destination row
    /// (`[dst_width][3]`, f64) to `emit` with its index, top to bottom.
    pub(crate) fn for_each_row(&self, src: &[f64], mut emit: impl FnMut(usize, &[f64])) {
        let src_row_len = self.src_width * CHANNELS;
        assert_eq!(
            src.len(),
            src_row_len * self.src_height,
            "source image length"
        );
        let row_len = self.cols.len() * CHANNELS;
        let (before, after) = self.cols.padding();
        let mut padded = vec![[0.0; CHANNELS]; before + self.src_width + after];
        let mut slots = vec![0.0; ROW_SLOTS * row_len];
        let mut slot_rows = [usize::MAX; ROW_SLOTS];
        let mut out = vec![0.0; row_len];
        for y in 0..self.rows.len() {
            let taps = self.rows.taps(y);
            for r in taps {
                let slot = r % ROW_SLOTS;
                if slot_rows[slot] != r {
                    let src_row = &src[r * src_row_len..(r + 1) * src_row_len];
                    let dst = &mut slots[slot * row_len..(slot + 1) * row_len];
                    self.horizontal_row(src_row, &mut padded, before, dst);
                    slot_rows[slot] = r;
                }
            }
            let [r0, r1, r2, r3] = taps.map(|r| &slots[r % ROW_SLOTS * row_len..][..row_len]);
            let w = self.rows.weights(y);
            for ((((o, a), b), c), d) in out.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
                *o = a * w[0] + b * w[1] + c * w[2] + d * w[3];
            }
            emit(y, &out);
        }
    }

    /// Horizontal pass of one source row into `dst`, through `padded`: the row with its
    /// border pixels replicated `before` times on the left and to the end on the right, so
    /// that the clamped taps are plain contiguous windows.
    fn horizontal_row(
        &self,
        src_row: &[f64],
        padded: &mut [[f64; CHANNELS]],
        before: usize,
        dst: &mut [f64],
    ) {
        let (src_px, _) = src_row.as_chunks::<CHANNELS>();
        let (head, rest) = padded.split_at_mut(before);
        let (body, tail) = rest.split_at_mut(src_px.len());
        body.copy_from_slice(src_px);
        head.fill(src_px[0]);
        tail.fill(src_px[src_px.len() - 1]);
        let (dst_px, _) = dst.as_chunks_mut::<CHANNELS>();
        for ((out, &first), w) in dst_px
            .iter_mut()
            .zip(&self.cols.first)
            .zip(&self.cols.weights)
        {
            // padding() makes first + before >= 0 and the window end <= padded.len().
            let start = (first + before as i64) as usize;
            let [p0, p1, p2, p3] = &padded[start..start + 4] else {
                unreachable!("a window of four taps")
            };
            for c in 0..CHANNELS {
                out[c] = p0[c] * w[0] + p1[c] * w[1] + p2[c] * w[2] + p3[c] * w[3];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The worked rows of the 640 -> 686 table in pipeline.md 2.3.
    #[test]
    fn spec_table_640_to_686() {
        let axis = CubicAxis::new(640, 686);
        let rows: [(usize, [usize; 4], [&str; 4]); 3] = [
            (
                0,
                [0, 0, 0, 1],
                [
                    "-0.00081443787",
                    "0.026784837",
                    "0.99751788",
                    "-0.023488283",
                ],
            ),
            (
                343,
                [318, 319, 320, 321],
                [
                    "-0.00081515312",
                    "0.026794255",
                    "0.99751621",
                    "-0.023495317",
                ],
            ),
            (
                685,
                [638, 639, 639, 639],
                [
                    "-0.023475170",
                    "0.99752074",
                    "0.026768327",
                    "-0.00081390142",
                ],
            ),
        ];
        for (i, taps, weights) in rows {
            assert_eq!(axis.taps(i), taps, "taps at i = {i}");
            for (k, printed) in weights.iter().enumerate() {
                let want: f64 = printed.parse().expect("table value");
                // Within half a unit of the last printed digit.
                let decimals = printed.len() - printed.find('.').expect("decimal point") - 1;
                let tol = 0.5 * 10f64.powi(-(decimals as i32)) + 1e-15;
                let got = axis.weights(i)[k];
                assert!(
                    (got - want).abs() <= tol,
                    "w{k} at i = {i}: {got} vs {printed}"
                );
            }
        }
    }

    #[test]
    fn source_coordinate_is_rounded_to_f32() {
        // At i = 343 the exact f64 coordinate is 319.9664723...; f32 rounding gives
        // 319.96646118, so t = 0.96646118 rather than 0.9664723.
        let step = 1.0 / (686.0_f64 / 640.0);
        let x = ((343.0 + 0.5) * step - 0.5) as f32;
        assert!((f64::from(x) - 319.966_461_18).abs() < 1e-8, "{x}");
        let axis = CubicAxis::new(640, 686);
        let weights_at = |t: f32| cubic_weights(t).map(f64::from);
        assert_eq!(axis.weights(343), weights_at(x - 319.0));
        assert_ne!(
            axis.weights(343),
            weights_at((319.966_472_3_f64 - 319.0) as f32)
        );
    }

    #[test]
    fn same_size_is_identity_weights() {
        let axis = CubicAxis::new(7, 7);
        for i in 0..7 {
            assert_eq!(axis.weights(i), [0.0, 1.0, 0.0, 0.0], "i = {i}");
            assert_eq!(axis.taps(i)[1], i);
        }
    }

    #[test]
    fn weights_match_the_cubic_kernel() {
        // Keys' kernel with a = -0.75, evaluated in f64, as an independent check of the
        // f32 polynomials (they agree to f32 precision).
        fn kernel(x: f64) -> f64 {
            let (a, x) = (-0.75, x.abs());
            if x <= 1.0 {
                (a + 2.0) * x.powi(3) - (a + 3.0) * x * x + 1.0
            } else if x < 2.0 {
                a * x.powi(3) - 5.0 * a * x * x + 8.0 * a * x - 4.0 * a
            } else {
                0.0
            }
        }
        for step in 0..=64 {
            let t = step as f32 / 64.0 * 0.999;
            let w = cubic_weights(t);
            let t = f64::from(t);
            let want = [kernel(t + 1.0), kernel(t), kernel(1.0 - t), kernel(2.0 - t)];
            for k in 0..4 {
                assert!(
                    (f64::from(w[k]) - want[k]).abs() < 1e-6,
                    "t = {t}, w{k}: {} vs {}",
                    w[k],
                    want[k]
                );
            }
        }
    }

    #[test]
    fn single_source_row_and_column_replicate() {
        // A 1x1 source: every tap clamps to 0, the weights sum to 1 (w3 is defined so).
        let resize = CubicResize::new(1, 1, 5, 3);
        let src = [0.25, 0.5, 0.75];
        let mut rows = 0;
        resize.for_each_row(&src, |y, row| {
            rows += 1;
            assert_eq!(row.len(), 5 * CHANNELS);
            for px in row.chunks_exact(CHANNELS) {
                for c in 0..CHANNELS {
                    assert!((px[c] - src[c]).abs() < 1e-7, "row {y}: {px:?}");
                }
            }
        });
        assert_eq!(rows, 3);
    }

    /// Naive reference: every destination sample straight from the formulas of 2.3, with no
    /// precomputed taps, compared for odd up- and downscales.
    #[test]
    fn matches_naive_formulas() {
        fn axis_point(i: usize, n_src: usize, n_dst: usize) -> ([usize; 4], [f64; 4]) {
            let x = ((i as f64 + 0.5) * (1.0 / (n_dst as f64 / n_src as f64)) - 0.5) as f32;
            let i0 = x.floor() as i64;
            let t = x - x.floor();
            let taps = [0, 1, 2, 3].map(|k| (i0 - 1 + k).clamp(0, n_src as i64 - 1) as usize);
            (taps, cubic_weights(t).map(f64::from))
        }
        for (sw, sh, dw, dh) in [(5, 3, 11, 7), (13, 9, 4, 3), (1, 6, 3, 2), (8, 1, 8, 5)] {
            let src: Vec<f64> = (0..sw * sh * CHANNELS)
                .map(|k| ((k * 37 % 101) as f64) / 100.0)
                .collect();
            let resize = CubicResize::new(sw, sh, dw, dh);
            let mut rows = 0;
            resize.for_each_row(&src, |y, row| {
                rows += 1;
                let (ry, wy) = axis_point(y, sh, dh);
                for x in 0..dw {
                    let (rx, wx) = axis_point(x, sw, dw);
                    for c in 0..CHANNELS {
                        let mut sum = 0.0;
                        for ky in 0..4 {
                            let mut h = 0.0;
                            for kx in 0..4 {
                                h += src[(ry[ky] * sw + rx[kx]) * CHANNELS + c] * wx[kx];
                            }
                            sum += h * wy[ky];
                        }
                        assert_eq!(
                            row[x * CHANNELS + c],
                            sum,
                            "{sw}x{sh} -> {dw}x{dh} at ({x}, {y}, {c})"
                        );
                    }
                }
            });
            assert_eq!(rows, dh);
        }
    }
}
