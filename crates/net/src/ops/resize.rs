//! Resampling: bilinear with `align_corners=True` (spec 5 `Up`) and the exact bicubic
//! positional-embedding resampling of spec 4.4.

use rayon::prelude::*;

use super::scratch::with_scratch;
use super::{Buf, Planes};

/// Per output sample of one axis: the two source indices and their weights.
#[derive(Clone, Copy)]
struct LinearTap {
    i0: usize,
    i1: usize,
    w0: f32,
    w1: f32,
}

/// `align_corners=True` taps from `n_in` to `n_out` samples (coordinates in f64).
fn linear_taps(n_in: usize, n_out: usize) -> Vec<LinearTap> {
    let r = if n_out > 1 {
        (n_in - 1) as f64 / (n_out - 1) as f64
    } else {
        0.0
    };
    (0..n_out)
        .map(|o| {
            let s = r * o as f64;
            let i0 = (s.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            let lam = s - i0 as f64;
            LinearTap {
                i0,
                i1,
                w0: (1.0 - lam) as f32,
                w1: lam as f32,
            }
        })
        .collect()
}

/// Bilinear resize of one `h x w` plane to `out_h x out_w` with `align_corners=True`
/// (spec 5 `Up`), f32 values. Empty when any size is 0.
pub fn upsample_bilinear_align_corners(
    src: &[f32],
    h: usize,
    w: usize,
    out_h: usize,
    out_w: usize,
) -> Vec<f32> {
    assert_eq!(src.len(), h * w, "plane size");
    let mut out = vec![0.0; out_h * out_w];
    if h == 0 || w == 0 {
        return out;
    }
    let (ty, tx) = (linear_taps(h, out_h), RowTaps::new(w, out_w));
    resize_rows(src, &ty, &tx, &mut out);
    out
}

/// The resize of the plane `src` to the consecutive output rows whose y taps are `ty` (all
/// of them for the whole plane) into `out`. Separable: every source row those rows read is
/// interpolated along x once (an output row pair shares its source rows with its neighbours
/// when upsampling), then each output row blends two of them with contiguous, vectorisable
/// loads. The arithmetic per output value is the direct formula's, in the same order, so
/// the result is bit for bit the same.
fn resize_rows(src: &[f32], ty: &[LinearTap], tx: &RowTaps, out: &mut [f32]) {
    let ow = tx.taps.len();
    let (Some(first), Some(last)) = (ty.first(), ty.last()) else {
        return;
    };
    let (s0, s1) = (first.i0, last.i1 + 1);
    with_scratch((s1 - s0) * ow, 0, |rows, _| {
        tx.interpolate_rows(&src[s0 * tx.w..s1 * tx.w], rows);
        for (row, t) in out.chunks_exact_mut(ow).zip(ty) {
            let at = |i: usize| &rows[(i - s0) * ow..][..ow];
            let (top, bottom) = (at(t.i0), at(t.i1));
            for ((o, &a), &b) in row.iter_mut().zip(top).zip(bottom) {
                *o = t.w0 * a + t.w1 * b;
            }
        }
    });
}

/// Outputs per vector of [`RowTaps::interpolate_rows`].
#[cfg(target_arch = "x86_64")]
const LANES: usize = 16;

/// A group of [`LANES`] outputs whose taps all lie in the `2 LANES` source values from
/// `base` on: the taps' offsets from `base` and their weights, lane by lane.
#[cfg(target_arch = "x86_64")]
struct Window {
    base: usize,
    i0: [i32; LANES],
    i1: [i32; LANES],
    w0: [f32; LANES],
    w1: [f32; LANES],
}

/// The x taps of a resize from rows of `w` values, prepared once for all its rows and
/// planes.
struct RowTaps {
    w: usize,
    taps: Vec<LinearTap>,
    /// Per whole group of [`LANES`] outputs, its window when every tap fits one inside
    /// the row (any upsampling).
    #[cfg(target_arch = "x86_64")]
    windows: Vec<Option<Window>>,
}

impl RowTaps {
    /// `align_corners=True` taps from `w` to `ow` values per row.
    fn new(w: usize, ow: usize) -> RowTaps {
        let taps = linear_taps(w, ow);
        #[cfg(target_arch = "x86_64")]
        let windows = taps
            .chunks_exact(LANES)
            .map(|g| {
                let base = g[0].i0.min(w.checked_sub(2 * LANES)?);
                let offset = |i: usize| (i - base < 2 * LANES).then_some((i - base) as i32);
                let mut win = Window {
                    base,
                    i0: [0; LANES],
                    i1: [0; LANES],
                    w0: [0.0; LANES],
                    w1: [0.0; LANES],
                };
                for (l, t) in g.iter().enumerate() {
                    (win.i0[l], win.i1[l]) = (offset(t.i0)?, offset(t.i1)?);
                    (win.w0[l], win.w1[l]) = (t.w0, t.w1);
                }
                Some(win)
            })
            .collect();
        RowTaps {
            w,
            taps,
            #[cfg(target_arch = "x86_64")]
            windows,
        }
    }

    /// Interpolates every row of `src` along x into `rows` (rows of `taps.len()`).
    fn interpolate_rows(&self, src: &[f32], rows: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F is present.
            return unsafe { self.interpolate_rows_avx512(src, rows) };
        }
        self.interpolate_rows_portable(src, rows)
    }

    /// [`RowTaps::interpolate_rows`] one output at a time.
    fn interpolate_rows_portable(&self, src: &[f32], rows: &mut [f32]) {
        for (dst, line) in rows
            .chunks_exact_mut(self.taps.len())
            .zip(src.chunks_exact(self.w))
        {
            interpolate_taps(line, &self.taps, dst);
        }
    }

    /// [`RowTaps::interpolate_rows`] a vector of outputs at a time wherever a group has a
    /// [`Window`]: both halves loaded once, the taps picked by two permutes. The products
    /// and their sum are the portable loop's (no FMA), so the result is bit-identical.
    /// refinenet2's 64 planes of 148x196 to 296x392 took 4.2 ms instead of 2.4 on one
    /// thread with the scalar gather (the head's 45 MB upsampling is bound by its stores).
    ///
    /// # Safety
    /// AVX-512F must be present.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn interpolate_rows_avx512(&self, src: &[f32], rows: &mut [f32]) {
        use std::arch::x86_64::*;
        let ow = self.taps.len();
        for (dst, line) in rows.chunks_exact_mut(ow).zip(src.chunks_exact(self.w)) {
            for (g, window) in self.windows.iter().enumerate() {
                let o = g * LANES;
                let Some(win) = window else {
                    interpolate_taps(line, &self.taps[o..o + LANES], &mut dst[o..o + LANES]);
                    continue;
                };
                // base + 2 LANES <= w (checked when the window was made).
                let lo = _mm512_loadu_ps(line.as_ptr().add(win.base));
                let hi = _mm512_loadu_ps(line.as_ptr().add(win.base + LANES));
                let pick = |idx: &[i32; LANES]| {
                    _mm512_permutex2var_ps(lo, _mm512_loadu_si512(idx.as_ptr().cast()), hi)
                };
                let (w0, w1) = (
                    _mm512_loadu_ps(win.w0.as_ptr()),
                    _mm512_loadu_ps(win.w1.as_ptr()),
                );
                let v = _mm512_add_ps(
                    _mm512_mul_ps(w0, pick(&win.i0)),
                    _mm512_mul_ps(w1, pick(&win.i1)),
                );
                _mm512_storeu_ps(dst[o..o + LANES].as_mut_ptr(), v);
            }
            let tail = self.windows.len() * LANES;
            interpolate_taps(line, &self.taps[tail..], &mut dst[tail..]);
        }
    }
}

/// `dst[o] = w0 line[i0] + w1 line[i1]` for the taps of each output.
#[inline(always)]
fn interpolate_taps(line: &[f32], taps: &[LinearTap], dst: &mut [f32]) {
    for (o, s) in dst.iter_mut().zip(taps) {
        *o = s.w0 * line[s.i0] + s.w1 * line[s.i1];
    }
}

/// [`upsample_bilinear_align_corners`] of every plane, parallel over planes.
pub(crate) fn upsample_planes(x: &Planes, out_h: usize, out_w: usize) -> Planes {
    let (ty, tx) = (linear_taps(x.h, out_h), RowTaps::new(x.w, out_w));
    let mut out = Buf::overwritten(x.c * out_h * out_w);
    out.par_chunks_mut(out_h * out_w)
        .zip(x.data.par_chunks(x.h * x.w))
        .for_each(|(dst, src)| resize_rows(src, &ty, &tx, dst));
    Planes::new(x.c, out_h, out_w, out)
}

/// [`upsample_planes`] a band of output rows at a time, for a consumer that reads each band
/// while it is in cache instead of a whole resized map from memory.
pub(crate) struct PlaneUpsampler {
    ty: Vec<LinearTap>,
    tx: RowTaps,
    h: usize,
}

impl PlaneUpsampler {
    /// Resizes `h x w` planes to `out_h x out_w` (`align_corners=True`).
    pub fn new(h: usize, w: usize, out_h: usize, out_w: usize) -> PlaneUpsampler {
        PlaneUpsampler {
            ty: linear_taps(h, out_h),
            tx: RowTaps::new(w, out_w),
            h,
        }
    }

    /// Output rows `r0 .. r1` of every plane of `x` into `out` (`[x.c][r1 - r0][out_w]`), the
    /// values [`upsample_planes`] gives them.
    pub fn rows(&self, x: &Planes, r0: usize, r1: usize, out: &mut [f32]) {
        assert!(
            x.h == self.h && x.w == self.tx.w && r0 <= r1 && r1 <= self.ty.len(),
            "upsampler input and rows"
        );
        let len = (r1 - r0) * self.tx.taps.len();
        assert_eq!(out.len(), x.c * len, "upsampled rows size");
        if len == 0 {
            return;
        }
        for (dst, src) in out
            .chunks_exact_mut(len)
            .zip(x.data.chunks_exact(x.h * x.w))
        {
            resize_rows(src, &self.ty[r0..r1], &self.tx, dst);
        }
    }
}

/// PyTorch's bicubic kernel with `A = -0.75`, at distance `s`.
fn cubic(s: f64) -> f64 {
    const A: f64 = -0.75;
    let s = s.abs();
    if s <= 1.0 {
        ((A + 2.0) * s - (A + 3.0)) * s * s + 1.0
    } else if s < 2.0 {
        ((A * s - 5.0 * A) * s + 8.0 * A) * s - 4.0 * A
    } else {
        0.0
    }
}

/// Bicubic taps of one axis from `g` to `n_out` samples in PyTorch's scale-factor form with
/// the DINOv2 offset: scale `(n_out + 0.1) / g`, unclamped coordinate, clamped indices.
fn cubic_taps(g: usize, n_out: usize) -> Vec<([usize; 4], [f64; 4])> {
    let scale = (n_out as f64 + 0.1) / g as f64;
    let r = 1.0 / scale;
    (0..n_out)
        .map(|o| {
            let y = (o as f64 + 0.5) * r - 0.5;
            let i0 = y.floor();
            let t = y - i0;
            let idx = |a: f64| (i0 + a).clamp(0.0, (g - 1) as f64) as usize;
            (
                [idx(-1.0), idx(0.0), idx(1.0), idx(2.0)],
                [cubic(t + 1.0), cubic(t), cubic(1.0 - t), cubic(2.0 - t)],
            )
        })
        .collect()
}

/// Resamples a positional embedding `[1 + g g, d]` (class row, then the `g x g` grid
/// row-major) to `[1 + hp wp, d]` (spec 4.4). Unchanged when `hp = wp = g`.
pub(crate) fn bicubic_pos_embed(pos: &[f32], g: usize, d: usize, hp: usize, wp: usize) -> Vec<f32> {
    assert_eq!(pos.len(), (1 + g * g) * d, "pos_embed size");
    if hp == g && wp == g {
        return pos.to_vec();
    }
    let (ty, tx) = (cubic_taps(g, hp), cubic_taps(g, wp));
    let mut out = vec![0.0; (1 + hp * wp) * d];
    out[..d].copy_from_slice(&pos[..d]);
    out[d..].par_chunks_mut(d).enumerate().for_each_init(
        || vec![0.0f64; d],
        |acc, (n, row)| {
            let ((iy, wy), (ix, wx)) = (ty[n / wp], tx[n % wp]);
            acc.fill(0.0);
            for a in 0..4 {
                for b in 0..4 {
                    let w = wy[a] * wx[b];
                    let src = &pos[(1 + iy[a] * g + ix[b]) * d..][..d];
                    acc.iter_mut()
                        .zip(src)
                        .for_each(|(s, &v)| *s += w * v as f64);
                }
            }
            row.iter_mut()
                .zip(acc.iter())
                .for_each(|(o, &s)| *o = s as f32);
        },
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    #[test]
    fn bilinear_matches_spec_formula() {
        for &(h, w, oh, ow) in &[
            (3, 5, 7, 11),
            (5, 7, 2, 3),
            (4, 4, 4, 4),
            (1, 3, 5, 1),
            (6, 2, 1, 9),
        ] {
            let src = random(h * w, (h * 31 + w) as u64);
            let got = upsample_bilinear_align_corners(&src, h, w, oh, ow);
            let axis = |n_in: usize, n_out: usize, o: usize| {
                let r = if n_out > 1 {
                    (n_in - 1) as f64 / (n_out - 1) as f64
                } else {
                    0.0
                };
                let s = r * o as f64;
                let i0 = (s.floor() as usize).min(n_in - 1);
                (i0, (i0 + 1).min(n_in - 1), s - i0 as f64)
            };
            let mut expected = vec![0.0; oh * ow];
            for y in 0..oh {
                let (y0, y1, ly) = axis(h, oh, y);
                for x in 0..ow {
                    let (x0, x1, lx) = axis(w, ow, x);
                    let v = |yy: usize, xx: usize| src[yy * w + xx] as f64;
                    let e = (1.0 - ly) * ((1.0 - lx) * v(y0, x0) + lx * v(y0, x1))
                        + ly * ((1.0 - lx) * v(y1, x0) + lx * v(y1, x1));
                    expected[y * ow + x] = e as f32;
                }
            }
            assert_close(
                &got,
                &expected,
                1e-6,
                &format!("bilinear {h}x{w}->{oh}x{ow}"),
            );
            if (h, w) == (oh, ow) {
                assert_eq!(got, src, "same size is the identity");
            }
        }
    }

    #[test]
    fn vector_rows_are_bit_identical_to_the_portable_loop() {
        // The decoder's upsamplings, odd ones, a downsampling (no group fits its window)
        // and rows narrower than a window.
        for &(w, ow) in &[
            (392, 686),
            (49, 98),
            (37, 74),
            (40, 77),
            (33, 200),
            (100, 40),
            (20, 47),
        ] {
            let h = 3;
            let src = random(h * w, (w * 7 + ow) as u64);
            let tx = RowTaps::new(w, ow);
            let mut want = vec![0.0; h * ow];
            tx.interpolate_rows_portable(&src, &mut want);
            let mut got = vec![f32::NAN; h * ow];
            tx.interpolate_rows(&src, &mut got);
            assert!(
                got.iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w} -> {ow}"
            );
        }
    }

    #[test]
    fn upsample_planes_resizes_each_plane() {
        let x = Planes::new(3, 4, 5, random(60, 9));
        let got = upsample_planes(&x, 7, 9);
        for c in 0..3 {
            let one = upsample_bilinear_align_corners(&x.data[c * 20..(c + 1) * 20], 4, 5, 7, 9);
            assert_eq!(&got.data[c * 63..(c + 1) * 63], &one[..]);
        }
    }

    #[test]
    fn row_bands_are_the_whole_resize_bit_for_bit() {
        // Upsampling (rows read by two bands each) and downsampling, bands of every size.
        for (h, w, oh, ow) in [(5, 37, 19, 70), (23, 40, 9, 17)] {
            let x = Planes::new(2, h, w, random(2 * h * w, 17));
            let want = upsample_planes(&x, oh, ow);
            let up = PlaneUpsampler::new(h, w, oh, ow);
            for (r0, r1) in [(0, oh), (0, 1), (3, 8), (oh - 2, oh), (4, 4)] {
                let mut got = vec![f32::NAN; 2 * (r1 - r0) * ow];
                up.rows(&x, r0, r1, &mut got);
                for c in 0..2 {
                    let rows = &want.data[(c * oh + r0) * ow..(c * oh + r1) * ow];
                    let band = &got[c * (r1 - r0) * ow..(c + 1) * (r1 - r0) * ow];
                    assert!(
                        rows.iter()
                            .zip(band)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{h}x{w} -> {oh}x{ow}, rows {r0}..{r1}, plane {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn cubic_kernel_partitions_unity() {
        for t in [0.0, 0.1, 0.5, 0.77] {
            let sum = cubic(t + 1.0) + cubic(t) + cubic(1.0 - t) + cubic(2.0 - t);
            assert!((sum - 1.0).abs() < 1e-15);
        }
        assert_eq!(cubic(0.0), 1.0);
        assert_eq!(cubic(1.0), 0.0);
        assert_eq!(cubic(2.0), 0.0);
    }

    /// Independent evaluation of spec 4.4, written from its formulas term by term.
    fn reference(pos: &[f32], g: usize, d: usize, hp: usize, wp: usize) -> Vec<f32> {
        let k = |s: f64| {
            let a = -0.75;
            let s = s.abs();
            if s <= 1.0 {
                (a + 2.0) * s.powi(3) - (a + 3.0) * s * s + 1.0
            } else if s < 2.0 {
                a * s.powi(3) - 5.0 * a * s * s + 8.0 * a * s - 4.0 * a
            } else {
                0.0
            }
        };
        let coord = |o: usize, n: usize| (o as f64 + 0.5) * (g as f64 / (n as f64 + 0.1)) - 0.5;
        let mut out = pos[..d].to_vec();
        for oy in 0..hp {
            for ox in 0..wp {
                let (y, x) = (coord(oy, hp), coord(ox, wp));
                for c in 0..d {
                    let mut s = 0.0;
                    for a in -1i64..=2 {
                        for b in -1i64..=2 {
                            let iy = (y.floor() as i64 + a).clamp(0, g as i64 - 1) as usize;
                            let ix = (x.floor() as i64 + b).clamp(0, g as i64 - 1) as usize;
                            let wy = k(y - (y.floor() + a as f64));
                            let wx = k(x - (x.floor() + b as f64));
                            s += wy * wx * pos[(1 + iy * g + ix) * d + c] as f64;
                        }
                    }
                    out.push(s as f32);
                }
            }
        }
        out
    }

    #[test]
    fn bicubic_matches_reference_when_shrinking_growing_and_keeping_size() {
        let (g, d) = (6, 5);
        let pos = random((1 + g * g) * d, 17);
        for &(hp, wp) in &[(5, 7), (6, 9), (3, 6), (1, 2), (11, 4)] {
            let got = bicubic_pos_embed(&pos, g, d, hp, wp);
            assert_close(
                &got,
                &reference(&pos, g, d, hp, wp),
                1e-6,
                &format!("bicubic {hp}x{wp}"),
            );
        }
        // An axis of unchanged size is still resampled (R = g / (g + 0.1)).
        let same_rows = bicubic_pos_embed(&pos, g, d, 6, 7);
        assert_ne!(&same_rows[d..2 * d], &pos[d..2 * d]);
        assert_eq!(bicubic_pos_embed(&pos, g, d, g, g), pos);
    }
}
