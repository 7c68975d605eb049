//! Convolutions as GEMMs: Conv2d by banded im2col, ConvTranspose2d with kernel = stride as
//! GEMM + scatter, and the patch embedding (conv PxP stride P) as patch gather + GEMM.

use rayon::prelude::*;

use super::gemm::{matmul, matmul_raw, MatRef};
use super::Planes;

/// Output pixels per im2col band: the band's column buffer (`C_in k^2` rows) stays a few
/// MB, and bands are the unit of parallel work.
const BAND_PIXELS: usize = 2048;

/// A Conv2d (cross-correlation) with square kernel, weight `[C_out, C_in * k * k]`.
pub(crate) struct Conv2d {
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
}

/// Output pointer shared by the band tasks; each writes a disjoint set of columns.
#[derive(Clone, Copy)]
struct SharedOut(*mut f32);
// SAFETY: used only to hand disjoint output columns to parallel tasks (see `forward_into`).
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// The pointer (a method, so closures capture the whole `Sync` wrapper).
    fn get(self) -> *mut f32 {
        self.0
    }
}

impl Conv2d {
    /// Output size `floor((n + 2 pad - k) / stride) + 1` per axis.
    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        let f = |n: usize| (n + 2 * self.pad - self.k) / self.stride + 1;
        (f(h), f(w))
    }

    /// Convolves `x`, optionally applying ReLU to the input on the fly.
    pub fn forward(&self, x: &Planes, relu_input: bool) -> Planes {
        let (oh, ow) = self.out_size(x.h, x.w);
        let mut out = vec![0.0; self.cout * oh * ow];
        self.forward_into(x, relu_input, &mut out, false);
        Planes::new(self.cout, oh, ow, out)
    }

    /// Writes (or with `accumulate`, adds) the convolution of `x` into `out`
    /// (`[C_out, oh, ow]`); the bias is added either way.
    pub fn forward_into(&self, x: &Planes, relu_input: bool, out: &mut [f32], accumulate: bool) {
        assert_eq!(x.c, self.cin, "conv input channels");
        let (oh, ow) = self.out_size(x.h, x.w);
        let plane = oh * ow;
        assert_eq!(out.len(), self.cout * plane, "conv output size");
        for (o, row) in out.chunks_exact_mut(plane).enumerate() {
            let b = self.bias.as_ref().map_or(0.0, |b| b[o]);
            if accumulate {
                row.iter_mut().for_each(|v| *v += b);
            } else {
                row.fill(b);
            }
        }
        let kk = self.cin * self.k * self.k;
        let weight = MatRef::rows(&self.weight, kk);
        if self.k == 1 && self.stride == 1 && self.pad == 0 && !relu_input {
            // A 1x1 convolution is a plain GEMM on the input planes.
            matmul(
                self.cout,
                plane,
                kk,
                weight,
                MatRef::rows(&x.data, plane),
                out,
                plane,
                true,
                true,
            );
            return;
        }
        let band_rows = (BAND_PIXELS / ow).clamp(1, oh);
        let bands = oh.div_ceil(band_rows);
        let dst = SharedOut(out.as_mut_ptr());
        (0..bands)
            .into_par_iter()
            .for_each_init(Vec::new, |col, band| {
                let y0 = band * band_rows;
                let y1 = (y0 + band_rows).min(oh);
                let pixels = (y1 - y0) * ow;
                col.resize(kk * pixels, 0.0);
                self.im2col(x, relu_input, y0, y1, ow, col);
                // SAFETY: band `band` writes only columns [y0 * ow, y1 * ow) of each of the
                // `cout` rows of `out`, disjoint from every other band; `out` outlives the loop.
                unsafe {
                    matmul_raw(
                        self.cout,
                        pixels,
                        kk,
                        weight,
                        MatRef::rows(col, pixels),
                        dst.get().add(y0 * ow),
                        plane,
                        true,
                        bands == 1,
                    );
                }
            });
    }

    /// Column matrix `[C_in k k, (y1 - y0) ow]` of output rows `y0..y1`, zero outside `x`.
    fn im2col(&self, x: &Planes, relu: bool, y0: usize, y1: usize, ow: usize, col: &mut [f32]) {
        let pixels = (y1 - y0) * ow;
        let (k, s) = (self.k, self.stride);
        for c in 0..self.cin {
            let src = &x.data[c * x.h * x.w..(c + 1) * x.h * x.w];
            for i in 0..k {
                for j in 0..k {
                    let row = &mut col[((c * k + i) * k + j) * pixels..][..pixels];
                    for (y, dst) in (y0..y1).zip(row.chunks_exact_mut(ow)) {
                        let iy = (y * s + i) as isize - self.pad as isize;
                        if iy < 0 || iy >= x.h as isize {
                            dst.fill(0.0);
                            continue;
                        }
                        let line = &src[iy as usize * x.w..][..x.w];
                        for (xo, d) in dst.iter_mut().enumerate() {
                            let ix = (xo * s + j) as isize - self.pad as isize;
                            let v = if ix >= 0 && (ix as usize) < x.w {
                                line[ix as usize]
                            } else {
                                0.0
                            };
                            *d = if relu { v.max(0.0) } else { v };
                        }
                    }
                }
            }
        }
    }
}

/// ConvTranspose2d with kernel = stride = `k`, no padding. `weight_t` is the checkpoint's
/// `[C_in, C_out, k, k]` transposed to `[C_out k k, C_in]` at load.
pub(crate) struct ConvTranspose {
    pub weight_t: Vec<f32>,
    pub bias: Vec<f32>,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
}

impl ConvTranspose {
    /// Builds from the checkpoint layout `[C_in, C_out, k, k]`.
    pub fn from_checkpoint(weight: &[f32], bias: Vec<f32>, cin: usize, k: usize) -> Self {
        let cout = bias.len();
        let m = cout * k * k;
        let mut weight_t = vec![0.0; m * cin];
        for c in 0..cin {
            for r in 0..m {
                weight_t[r * cin + c] = weight[c * m + r];
            }
        }
        ConvTranspose {
            weight_t,
            bias,
            cin,
            cout,
            k,
        }
    }

    /// `out[o, k y + i, k x + j] = b[o] + sum_c W[c, o, i, j] x[c, y, x]`.
    pub fn forward(&self, x: &Planes) -> Planes {
        assert_eq!(x.c, self.cin, "transposed conv input channels");
        let k = self.k;
        let hw = x.h * x.w;
        let m = self.cout * k * k;
        let mut taps = vec![0.0; m * hw];
        matmul(
            m,
            hw,
            self.cin,
            MatRef::rows(&self.weight_t, self.cin),
            MatRef::rows(&x.data, hw),
            &mut taps,
            hw,
            false,
            true,
        );
        let (oh, ow) = (x.h * k, x.w * k);
        let mut out = vec![0.0; self.cout * oh * ow];
        out.par_chunks_mut(oh * ow)
            .enumerate()
            .for_each(|(o, plane)| {
                for i in 0..k {
                    for j in 0..k {
                        let tap = &taps[((o * k + i) * k + j) * hw..][..hw];
                        for y in 0..x.h {
                            let dst = &mut plane[(k * y + i) * ow..][..ow];
                            for (xx, &v) in tap[y * x.w..(y + 1) * x.w].iter().enumerate() {
                                dst[k * xx + j] = v + self.bias[o];
                            }
                        }
                    }
                }
            });
        Planes::new(self.cout, oh, ow, out)
    }
}

/// The patch embedding: conv `P x P` stride `P` with bias, weight `[D, C_in P P]`.
pub(crate) struct PatchEmbed {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub cin: usize,
    pub patch: usize,
}

impl PatchEmbed {
    /// Token rows `[H_p W_p, D]` of the image `x` (`[C_in, h, w]`, multiples of P) written
    /// into `out` (row-major, row length D).
    pub fn forward(&self, x: &[f32], h: usize, w: usize, out: &mut [f32]) {
        let p = self.patch;
        let (hp, wp) = (h / p, w / p);
        let kk = self.cin * p * p;
        let d = self.bias.len();
        let mut patches = vec![0.0; hp * wp * kk];
        patches.par_chunks_mut(kk).enumerate().for_each(|(n, row)| {
            let (r, cc) = (n / wp, n % wp);
            for c in 0..self.cin {
                for i in 0..p {
                    let src = &x[(c * h + r * p + i) * w + cc * p..][..p];
                    row[(c * p + i) * p..][..p].copy_from_slice(src);
                }
            }
        });
        for row in out.chunks_exact_mut(d) {
            row.copy_from_slice(&self.bias);
        }
        matmul(
            hp * wp,
            d,
            kk,
            MatRef::rows(&patches, kk),
            MatRef::transposed(&self.weight, kk),
            out,
            d,
            true,
            true,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    /// Direct evaluation of spec 5's Conv2d formula in f64.
    fn naive_conv(conv: &Conv2d, x: &Planes, relu: bool) -> Vec<f32> {
        let (oh, ow) = conv.out_size(x.h, x.w);
        let k = conv.k;
        let mut out = vec![0.0; conv.cout * oh * ow];
        for o in 0..conv.cout {
            for y in 0..oh {
                for xx in 0..ow {
                    let mut s = conv.bias.as_ref().map_or(0.0, |b| b[o] as f64);
                    for c in 0..conv.cin {
                        for i in 0..k {
                            for j in 0..k {
                                let iy = (conv.stride * y + i) as isize - conv.pad as isize;
                                let ix = (conv.stride * xx + j) as isize - conv.pad as isize;
                                if iy < 0 || ix < 0 || iy >= x.h as isize || ix >= x.w as isize {
                                    continue;
                                }
                                let mut v = x.data[(c * x.h + iy as usize) * x.w + ix as usize];
                                if relu {
                                    v = v.max(0.0);
                                }
                                s += conv.weight[((o * conv.cin + c) * k + i) * k + j] as f64
                                    * v as f64;
                            }
                        }
                    }
                    out[(o * oh + y) * ow + xx] = s as f32;
                }
            }
        }
        out
    }

    #[test]
    fn conv2d_matches_naive_for_every_used_geometry() {
        // (cin, cout, k, stride, pad, h, w, bias)
        let cases = [
            (3, 5, 3, 1, 1, 7, 11, true),
            (4, 6, 3, 2, 1, 9, 13, true),
            (3, 2, 3, 2, 1, 8, 6, false),
            (5, 3, 1, 1, 0, 5, 9, true),
            (2, 4, 3, 1, 1, 70, 41, false), // several bands
        ];
        for (n, &(cin, cout, k, stride, pad, h, w, bias)) in cases.iter().enumerate() {
            let conv = Conv2d {
                weight: random(cout * cin * k * k, 20 + n as u64),
                bias: bias.then(|| random(cout, 40 + n as u64)),
                cin,
                cout,
                k,
                stride,
                pad,
            };
            let x = Planes::new(cin, h, w, random(cin * h * w, 60 + n as u64));
            for relu in [false, true] {
                let got = conv.forward(&x, relu);
                assert_eq!((got.h, got.w), conv.out_size(h, w));
                assert_close(
                    &got.data,
                    &naive_conv(&conv, &x, relu),
                    1e-5,
                    &format!("conv case {n} relu {relu}"),
                );
            }
            // accumulate adds the convolution onto existing values
            let mut acc = vec![1.5; got_len(&conv, h, w)];
            conv.forward_into(&x, false, &mut acc, true);
            let expected: Vec<f32> = naive_conv(&conv, &x, false)
                .iter()
                .map(|v| v + 1.5)
                .collect();
            assert_close(&acc, &expected, 1e-5, "conv accumulate");
        }
    }

    fn got_len(conv: &Conv2d, h: usize, w: usize) -> usize {
        let (oh, ow) = conv.out_size(h, w);
        conv.cout * oh * ow
    }

    #[test]
    fn conv2d_stride2_output_size_rounds_up() {
        let conv = Conv2d {
            weight: vec![0.0; 9],
            bias: None,
            cin: 1,
            cout: 1,
            k: 3,
            stride: 2,
            pad: 1,
        };
        assert_eq!(conv.out_size(37, 49), (19, 25));
        assert_eq!(conv.out_size(5, 7), (3, 4));
    }

    #[test]
    fn conv_transpose_matches_naive() {
        for (n, &(cin, cout, k, h, w)) in [(3, 5, 4, 3, 5), (4, 2, 2, 5, 7)].iter().enumerate() {
            let weight = random(cin * cout * k * k, 80 + n as u64);
            let bias = random(cout, 90 + n as u64);
            let x = Planes::new(cin, h, w, random(cin * h * w, 100 + n as u64));
            let got = ConvTranspose::from_checkpoint(&weight, bias.clone(), cin, k).forward(&x);
            assert_eq!((got.c, got.h, got.w), (cout, k * h, k * w));
            let mut expected = vec![0.0; cout * k * h * k * w];
            for o in 0..cout {
                for y in 0..h {
                    for xx in 0..w {
                        for i in 0..k {
                            for j in 0..k {
                                let mut s = bias[o] as f64;
                                for c in 0..cin {
                                    s += weight[((c * cout + o) * k + i) * k + j] as f64
                                        * x.data[(c * h + y) * w + xx] as f64;
                                }
                                expected[(o * k * h + k * y + i) * k * w + k * xx + j] = s as f32;
                            }
                        }
                    }
                }
            }
            assert_close(&got.data, &expected, 1e-5, "conv transpose");
        }
    }

    #[test]
    fn patch_embed_matches_strided_conv() {
        let (cin, p, d, h, w) = (4, 3, 7, 6, 12);
        let weight = random(d * cin * p * p, 110);
        let bias = random(d, 111);
        let x = random(cin * h * w, 112);
        let pe = PatchEmbed {
            weight: weight.clone(),
            bias: bias.clone(),
            cin,
            patch: p,
        };
        let mut tokens = vec![0.0; (h / p) * (w / p) * d];
        pe.forward(&x, h, w, &mut tokens);
        let conv = Conv2d {
            weight,
            bias: Some(bias),
            cin,
            cout: d,
            k: p,
            stride: p,
            pad: 0,
        };
        let planes = naive_conv(&conv, &Planes::new(cin, h, w, x), false);
        let n_p = (h / p) * (w / p);
        let expected: Vec<f32> = (0..n_p * d)
            .map(|i| planes[(i % d) * n_p + i / d])
            .collect();
        assert_close(&tokens, &expected, 1e-5, "patch embed");
    }
}
