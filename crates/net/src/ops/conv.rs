//! Convolutions as GEMMs on packed operands: Conv2d with its weight packed at load and the
//! im2col of each pixel band written straight into the packed GEMM layout; ConvTranspose2d
//! (kernel = stride) as a 1x1 GEMM plus scatter; the patch embedding as patch gather + GEMM.

use rayon::prelude::*;

use super::gemm::{
    gemm_packed, gemm_packed_raw, pack_a, pack_b, packed_a_len, packed_b_len, MatRef, NR,
};
#[cfg(target_arch = "x86_64")]
use super::resize::PlaneUpsampler;
use super::scratch::with_scratch;
#[cfg(target_arch = "x86_64")]
use super::winograd::{band_input_rows, BandOut, MapRows, Winograd, TILE};
use super::{upsample_planes, Buf, Epilogue, Linear, Planes, SharedOut};

/// Output pixels per parallel band at most (a multiple of the micro-tile width).
const BAND_PIXELS: usize = 8 * NR;

/// Pixels per band for `n` output pixels: [`BAND_PIXELS`], or fewer (whole panels) so that
/// a small map still gives every thread of the pool two bands.
fn band_pixels(n: usize) -> usize {
    let per_thread = n.div_ceil(2 * rayon::current_num_threads());
    BAND_PIXELS.min(per_thread.div_ceil(NR) * NR).max(NR)
}

/// A weight `[m, k]` packed once as the GEMM's left operand.
pub(crate) struct PackedWeight {
    data: Vec<f32>,
    m: usize,
    k: usize,
}

impl PackedWeight {
    fn new(weight: &[f32], m: usize, k: usize) -> Self {
        let mut data = vec![0.0; packed_a_len(m, k)];
        pack_a(MatRef::rows(weight, k), m, k, &mut data);
        PackedWeight { data, m, k }
    }

    /// `out[m, n] (+)= W B + bias` where `fill(first column, columns, packed)` writes
    /// columns of `B` (`k x n`) in the packed layout; parallel over column bands.
    pub fn band_gemm<F>(
        &self,
        n: usize,
        bias: Option<&[f32]>,
        out: &mut [f32],
        accumulate: bool,
        fill: F,
    ) where
        F: Fn(usize, usize, &mut [f32]) + Sync,
    {
        assert_eq!(out.len(), self.m * n, "band gemm output size");
        let dst = SharedOut(out.as_mut_ptr());
        let band_len = band_pixels(n);
        (0..n.div_ceil(band_len)).into_par_iter().for_each(|band| {
            let c0 = band * band_len;
            let cols = band_len.min(n - c0);
            with_scratch(packed_b_len(self.k, cols), 0, |packed, _| {
                fill(c0, cols, packed);
                // SAFETY: band `band` touches only columns [c0, c0 + cols) of the `m` rows of
                // `out`, disjoint from every other band; `out` outlives the loop.
                unsafe {
                    let base = dst.get().add(c0);
                    for o in 0..self.m {
                        let row = std::slice::from_raw_parts_mut(base.add(o * n), cols);
                        let b = bias.map_or(0.0, |b| b[o]);
                        if accumulate {
                            row.iter_mut().for_each(|v| *v += b);
                        } else {
                            row.fill(b);
                        }
                    }
                    gemm_packed_raw(
                        self.m, cols, self.k, &self.data, packed, None, base, n, true,
                    );
                }
            });
        });
    }
}

/// How a [`Conv2d`] computes: a GEMM over im2col (or over the input itself for 1x1), or
/// Winograd F(4x4, 3x3) for 3x3 stride 1 padding 1 where the CPU has AVX-512.
enum Method {
    Gemm(PackedWeight),
    #[cfg(target_arch = "x86_64")]
    Winograd(Winograd),
}

/// A Conv2d (cross-correlation) with square kernel; checkpoint weight `[C_out, C_in, k, k]`.
pub(crate) struct Conv2d {
    method: Method,
    bias: Option<Vec<f32>>,
    pub cin: usize,
    pub cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Conv2d {
    /// Packs (or for Winograd, transforms) the checkpoint weight.
    pub fn new(
        weight: &[f32],
        bias: Option<Vec<f32>>,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Self {
        #[cfg(target_arch = "x86_64")]
        let method = if (k, stride, pad) == (3, 1, 1) && Winograd::available() {
            Method::Winograd(Winograd::new(weight, cin, cout))
        } else {
            Method::Gemm(PackedWeight::new(weight, cout, cin * k * k))
        };
        #[cfg(not(target_arch = "x86_64"))]
        let method = Method::Gemm(PackedWeight::new(weight, cout, cin * k * k));
        Conv2d {
            method,
            bias,
            cin,
            cout,
            k,
            stride,
            pad,
        }
    }

    /// Output size `floor((n + 2 pad - k) / stride) + 1` per axis.
    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        let f = |n: usize| (n + 2 * self.pad - self.k) / self.stride + 1;
        (f(h), f(w))
    }

    /// Convolves `x`, optionally applying ReLU to the input on the fly.
    pub fn forward(&self, x: &Planes, relu_input: bool) -> Planes {
        let (oh, ow) = self.out_size(x.h, x.w);
        let mut out = Buf::overwritten(self.cout * oh * ow);
        self.forward_into(x, relu_input, &mut out, false);
        Planes::new(self.cout, oh, ow, out)
    }

    /// Writes (or with `accumulate`, adds) the convolution of `x` into `out`
    /// (`[C_out, oh, ow]`); the bias is added either way.
    pub fn forward_into(&self, x: &Planes, relu_input: bool, out: &mut [f32], accumulate: bool) {
        assert_eq!(x.c, self.cin, "conv input channels");
        let (oh, ow) = self.out_size(x.h, x.w);
        assert_eq!(out.len(), self.cout * oh * ow, "conv output size");
        let bias = self.bias.as_deref();
        let weight = match &self.method {
            Method::Gemm(weight) => weight,
            #[cfg(target_arch = "x86_64")]
            Method::Winograd(wg) => {
                let dst = SharedOut(out.as_mut_ptr());
                let tiles = wg.band_tiles().max(NR) / NR * NR;
                return winograd_bands((x.h, x.w), tiles, NR, |first, len| {
                    let out = BandOut {
                        ptr: dst.get(),
                        row0: 0,
                        plane: oh * ow,
                        accumulate,
                    };
                    // SAFETY: AVX-512F was detected when `wg` was built; the band writes
                    // the pixels of its tiles in each output plane, inside `out` (size
                    // checked above) and disjoint from every other band's.
                    unsafe { wg.band(&MapRows::whole(x), relu_input, first, len, bias, &out) }
                });
            }
        };
        if self.k == 1 && self.stride == 1 && self.pad == 0 && !relu_input {
            // A 1x1 convolution is a plain GEMM on the input planes.
            let hw = x.h * x.w;
            weight.band_gemm(hw, bias, out, accumulate, |c0, cols, packed| {
                pack_b(MatRef::rows(&x.data[c0..], hw), self.cin, cols, packed)
            });
            return;
        }
        weight.band_gemm(oh * ow, bias, out, accumulate, |c0, cols, packed| {
            self.im2col_packed(x, relu_input, ow, c0, cols, packed)
        });
    }

    /// The convolution of `x` resized to `size` (bilinear, `align_corners=True`; as it is
    /// when `size` is its own) band by band, without a full output: `finish(first pixel,
    /// pixels, tile)` receives each band's `[C_out, pixels]` tile, bias included. On the
    /// Winograd path the resized map does not exist either: each band resamples the input
    /// rows it reads (writing the head's 32 x 518 x 686 map, 45 MB, and reading it back
    /// cost the head about 10 ms on one thread).
    pub fn forward_tiles<F>(&self, x: &Planes, size: (usize, usize), finish: F)
    where
        F: Fn(usize, usize, &[f32]) + Sync,
    {
        assert_eq!(x.c, self.cin, "conv input channels");
        let resized = size != (x.h, x.w);
        #[cfg(target_arch = "x86_64")]
        if let Method::Winograd(wg) = &self.method {
            let up = resized.then(|| PlaneUpsampler::new(x.h, x.w, size.0, size.1));
            return self.winograd_tiles(wg, x, size, up.as_ref(), finish);
        }
        if resized {
            return self.forward_tiles(&upsample_planes(x, size.0, size.1), size, finish);
        }
        let Method::Gemm(weight) = &self.method else {
            unreachable!("Winograd convolutions returned above")
        };
        let (oh, ow) = self.out_size(x.h, x.w);
        let n = oh * ow;
        let (m, kk) = (self.cout, weight.k);
        let band_len = band_pixels(n);
        (0..n.div_ceil(band_len)).into_par_iter().for_each(|band| {
            let c0 = band * band_len;
            let cols = band_len.min(n - c0);
            with_scratch(packed_b_len(kk, cols), m * cols, |packed, tile| {
                self.im2col_packed(x, false, ow, c0, cols, packed);
                for (o, row) in tile.chunks_exact_mut(cols).enumerate() {
                    row.fill(self.bias.as_ref().map_or(0.0, |b| b[o]));
                }
                gemm_packed(m, cols, kk, &weight.data, packed, tile, cols, true);
                finish(c0, cols, tile);
            });
        });
    }

    /// [`Conv2d::forward_tiles`] on the Winograd path, of `x` resampled by `up` to `(h, w)`
    /// (`x` itself without it): bands of whole tile rows, so that each band's pixels are
    /// one run.
    #[cfg(target_arch = "x86_64")]
    fn winograd_tiles<F>(
        &self,
        wg: &Winograd,
        x: &Planes,
        (h, w): (usize, usize),
        up: Option<&PlaneUpsampler>,
        finish: F,
    ) where
        F: Fn(usize, usize, &[f32]) + Sync,
    {
        let bias = self.bias.as_deref();
        let row_tiles = w.div_ceil(TILE);
        let tiles = (wg.band_tiles() / row_tiles).max(1) * row_tiles;
        winograd_bands((h, w), tiles, row_tiles, |first, len| {
            let row0 = first / row_tiles * TILE;
            let rows = ((first + len) / row_tiles * TILE).min(h) - row0;
            let resampled = up.map(|up| {
                let (r0, r1) = band_input_rows(h, w, first, len);
                let mut data = Buf::overwritten(x.c * (r1 - r0) * w);
                up.rows(x, r0, r1, &mut data);
                (r0, data)
            });
            let input = match &resampled {
                Some((r0, data)) => MapRows {
                    data,
                    c: x.c,
                    h,
                    w,
                    row0: *r0,
                },
                None => MapRows::whole(x),
            };
            // The band's tile; `with_scratch` is taken by the band itself.
            let mut tile = Buf::overwritten(self.cout * rows * w);
            let out = BandOut {
                ptr: tile.as_mut_ptr(),
                row0,
                plane: rows * w,
                accumulate: false,
            };
            // SAFETY: AVX-512F was detected when `wg` was built; the band writes `cout`
            // planes of its `rows * w` pixels, exactly `tile`.
            unsafe { wg.band(&input, false, first, len, bias, &out) };
            finish(row0 * w, rows * w, &tile);
        });
    }

    /// A 1x1 convolution of token-major features `[n, C_in]` (read transposed, no copy)
    /// to planes `[C_out, n]`.
    pub fn forward_tokens(&self, tokens: &[f32], n: usize) -> Buf {
        let Method::Gemm(weight) = &self.method else {
            unreachable!("token projections are 1x1 convolutions, always GEMMs")
        };
        assert_eq!(self.k, 1, "token projection is a 1x1 convolution");
        let mut out = Buf::overwritten(self.cout * n);
        weight.band_gemm(
            n,
            self.bias.as_deref(),
            &mut out,
            false,
            |c0, cols, packed| {
                pack_b(
                    MatRef::transposed(&tokens[c0 * self.cin..], self.cin),
                    self.cin,
                    cols,
                    packed,
                )
            },
        );
        out
    }

    /// The im2col columns `c0..c0 + cols` (output pixels in row-major order) in the packed
    /// GEMM layout: row `(c, i, j)` of panel `q / NR` at lane `q % NR`; zero outside `x`.
    fn im2col_packed(
        &self,
        x: &Planes,
        relu: bool,
        ow: usize,
        c0: usize,
        cols: usize,
        packed: &mut [f32],
    ) {
        let kk = self.cin * self.k * self.k;
        // Runs of pixels within one output row and one panel: contiguous in the packed
        // layout and (for stride 1) in the source row.
        let mut runs = Vec::with_capacity(cols / ow + cols / NR + 2);
        let mut q = 0;
        while q < cols {
            let (y, xo) = ((c0 + q) / ow, (c0 + q) % ow);
            let len = (ow - xo).min(NR - q % NR).min(cols - q);
            runs.push((q, y, xo, len));
            q += len;
        }
        let (s, pad) = (self.stride as isize, self.pad as isize);
        for c in 0..self.cin {
            let src = &x.data[c * x.h * x.w..(c + 1) * x.h * x.w];
            for i in 0..self.k {
                for j in 0..self.k {
                    let p = (c * self.k + i) * self.k + j;
                    for &(q, y, xo, len) in &runs {
                        let at = ((q / NR) * kk + p) * NR + q % NR;
                        let dst = &mut packed[at..at + len];
                        let iy = y as isize * s + i as isize - pad;
                        if iy < 0 || iy >= x.h as isize {
                            dst.fill(0.0);
                            continue;
                        }
                        let line = &src[iy as usize * x.w..][..x.w];
                        let x0 = xo as isize * s + j as isize - pad;
                        copy_row(line, x0, s, relu, dst);
                    }
                }
            }
        }
    }
}

/// Runs `band(first, len)` in parallel over the tiles of a Winograd convolution of an
/// `h x w` map (in row-major order), in bands of at most `tiles` tiles, a multiple of
/// `unit`; smaller bands on small maps, so that every thread gets at least two.
#[cfg(target_arch = "x86_64")]
fn winograd_bands(
    (h, w): (usize, usize),
    tiles: usize,
    unit: usize,
    band: impl Fn(usize, usize) + Sync,
) {
    let total = h.div_ceil(TILE) * w.div_ceil(TILE);
    let share = total
        .div_ceil(2 * rayon::current_num_threads())
        .next_multiple_of(unit);
    let len = tiles.min(share).max(unit);
    (0..total.div_ceil(len))
        .into_par_iter()
        .for_each(|b| band(b * len, len.min(total - b * len)));
}

/// `dst[t] = line[x0 + t s]` (ReLU'd when `relu`), 0 where that index is outside `line`:
/// zero edges and a contiguous copy in between for stride 1.
fn copy_row(line: &[f32], x0: isize, s: isize, relu: bool, dst: &mut [f32]) {
    let w = line.len() as isize;
    // First and one-past-last t whose source index lies inside the line.
    let lo = if x0 < 0 {
        ((-x0 + s - 1) / s) as usize
    } else {
        0
    }
    .min(dst.len());
    let hi = if x0 >= w {
        0
    } else {
        ((w - x0 + s - 1) / s) as usize
    }
    .clamp(lo, dst.len());
    dst[..lo].fill(0.0);
    dst[hi..].fill(0.0);
    let inner = &mut dst[lo..hi];
    let start = (x0 + lo as isize * s) as usize;
    match (s, relu) {
        (1, false) => inner.copy_from_slice(&line[start..start + inner.len()]),
        (1, true) => inner
            .iter_mut()
            .zip(&line[start..])
            .for_each(|(d, &v)| *d = v.max(0.0)),
        _ => {
            for (d, &v) in inner
                .iter_mut()
                .zip(line[start..].iter().step_by(s as usize))
            {
                *d = if relu { v.max(0.0) } else { v };
            }
        }
    }
}

/// ConvTranspose2d with kernel = stride = `k`, no padding, as a 1x1 GEMM to the `C_out k k`
/// taps of every input pixel, then a scatter that adds the bias.
pub(crate) struct ConvTranspose {
    taps: Conv2d,
    bias: Vec<f32>,
    k: usize,
}

impl ConvTranspose {
    /// Builds from the checkpoint layout `[C_in, C_out, k, k]`.
    pub fn from_checkpoint(weight: &[f32], bias: Vec<f32>, cin: usize, k: usize) -> Self {
        let m = bias.len() * k * k;
        // Taps-major `[C_out k k, C_in]` is the transpose of the checkpoint's `[C_in, C_out k k]`.
        let mut weight_t = vec![0.0; m * cin];
        for c in 0..cin {
            for r in 0..m {
                weight_t[r * cin + c] = weight[c * m + r];
            }
        }
        ConvTranspose {
            taps: Conv2d::new(&weight_t, None, cin, m, 1, 1, 0),
            bias,
            k,
        }
    }

    /// `out[o, k y + i, k x + j] = b[o] + sum_c W[c, o, i, j] x[c, y, x]`.
    pub fn forward(&self, x: &Planes) -> Planes {
        let k = self.k;
        let taps = self.taps.forward(x, false);
        let hw = x.h * x.w;
        let (oh, ow) = (x.h * k, x.w * k);
        let mut out = Buf::overwritten(self.bias.len() * oh * ow);
        out.par_chunks_mut(oh * ow)
            .enumerate()
            .for_each(|(o, plane)| {
                for i in 0..k {
                    for j in 0..k {
                        let tap = &taps.data[((o * k + i) * k + j) * hw..][..hw];
                        for y in 0..x.h {
                            let dst = &mut plane[(k * y + i) * ow..][..ow];
                            for (xx, &v) in tap[y * x.w..(y + 1) * x.w].iter().enumerate() {
                                dst[k * xx + j] = v + self.bias[o];
                            }
                        }
                    }
                }
            });
        Planes::new(self.bias.len(), oh, ow, out)
    }
}

/// The patch embedding: conv `P x P` stride `P` with bias, as a linear layer on patches.
pub(crate) struct PatchEmbed {
    linear: Linear,
    pub cin: usize,
    pub patch: usize,
}

impl PatchEmbed {
    /// From the checkpoint weight `[D, C_in, P, P]`.
    pub fn new(weight: &[f32], bias: Vec<f32>, cin: usize, patch: usize) -> Self {
        PatchEmbed {
            linear: Linear::new(weight, bias),
            cin,
            patch,
        }
    }

    /// Token rows `[H_p W_p, D]` of the image `x` (`[C_in, h, w]`, multiples of P) written
    /// into `out` (row-major, row length D).
    pub fn forward(&self, x: &[f32], h: usize, w: usize, out: &mut [f32]) {
        let p = self.patch;
        let (hp, wp) = (h / p, w / p);
        let kk = self.cin * p * p;
        let mut patches = Buf::zeroed(hp * wp * kk);
        patches.par_chunks_mut(kk).enumerate().for_each(|(n, row)| {
            let (r, cc) = (n / wp, n % wp);
            for c in 0..self.cin {
                for i in 0..p {
                    let src = &x[(c * h + r * p + i) * w + cc * p..][..p];
                    row[(c * p + i) * p..][..p].copy_from_slice(src);
                }
            }
        });
        self.linear.forward(&patches, out, Epilogue::Store);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    /// A convolution's parameters in the checkpoint layout, evaluated term by term.
    struct Naive {
        weight: Vec<f32>,
        bias: Option<Vec<f32>>,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
    }

    impl Naive {
        /// Spec 5's Conv2d formula in f64.
        fn conv(&self, x: &Planes, relu: bool) -> Vec<f32> {
            let k = self.k;
            let (oh, ow) = (
                (x.h + 2 * self.pad - k) / self.stride + 1,
                (x.w + 2 * self.pad - k) / self.stride + 1,
            );
            let mut out = vec![0.0; self.cout * oh * ow];
            for o in 0..self.cout {
                for y in 0..oh {
                    for xx in 0..ow {
                        let mut s = self.bias.as_ref().map_or(0.0, |b| b[o] as f64);
                        for c in 0..self.cin {
                            for i in 0..k {
                                for j in 0..k {
                                    let iy = (self.stride * y + i) as isize - self.pad as isize;
                                    let ix = (self.stride * xx + j) as isize - self.pad as isize;
                                    if iy < 0 || ix < 0 || iy >= x.h as isize || ix >= x.w as isize
                                    {
                                        continue;
                                    }
                                    let mut v = x.data[(c * x.h + iy as usize) * x.w + ix as usize];
                                    if relu {
                                        v = v.max(0.0);
                                    }
                                    s += self.weight[((o * self.cin + c) * k + i) * k + j] as f64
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
    }

    #[test]
    fn conv2d_matches_naive_for_every_used_geometry() {
        // (cin, cout, k, stride, pad, h, w, bias)
        let cases = [
            (3, 5, 3, 1, 1, 7, 11, true),
            (4, 6, 3, 2, 1, 9, 13, true),
            (3, 2, 3, 2, 1, 8, 6, false),
            (5, 3, 1, 1, 0, 5, 9, true),
            (2, 7, 3, 1, 1, 70, 41, false), // several bands, partial panels
            (3, 13, 1, 1, 0, 33, 37, true), // 1x1 over several bands
        ];
        for (n, &(cin, cout, k, stride, pad, h, w, bias)) in cases.iter().enumerate() {
            let weight = random(cout * cin * k * k, 20 + n as u64);
            let bias = bias.then(|| random(cout, 40 + n as u64));
            let conv = Conv2d::new(&weight, bias.clone(), cin, cout, k, stride, pad);
            let spec = Naive {
                weight,
                bias,
                cin,
                cout,
                k,
                stride,
                pad,
            };
            let x = Planes::new(cin, h, w, random(cin * h * w, 60 + n as u64));
            let tol = if matches!(conv.method, Method::Gemm(_)) {
                1e-5
            } else {
                WINOGRAD_TOL
            };
            for relu in [false, true] {
                let got = conv.forward(&x, relu);
                assert_eq!((got.h, got.w), conv.out_size(h, w));
                assert_close(
                    &got.data,
                    &spec.conv(&x, relu),
                    tol,
                    &format!("conv case {n} relu {relu}"),
                );
            }
            // accumulate adds the convolution onto existing values
            let expected: Vec<f32> = spec.conv(&x, false).iter().map(|v| v + 1.5).collect();
            let mut acc = vec![1.5; expected.len()];
            conv.forward_into(&x, false, &mut acc, true);
            assert_close(&acc, &expected, tol, "conv accumulate");
        }
    }

    /// Winograd F(4x4, 3x3) rounds differently from a direct sum: its transforms add 6x6
    /// terms with coefficients up to 8 first (errors up to 1.2e-5 seen on these inputs).
    const WINOGRAD_TOL: f32 = 3e-5;

    #[test]
    fn winograd_and_gemm_paths_agree_on_odd_maps() {
        // (cin, cout, h, w): single pixels, odd sides (partial tiles), rows spanning several
        // vectors of tiles, several bands, output channels that are not whole panels.
        for (n, &(cin, cout, h, w)) in [
            (1, 1, 1, 1),
            (3, 5, 2, 3),
            (5, 7, 9, 37),
            (16, 13, 33, 70),
            (4, 32, 64, 801),
        ]
        .iter()
        .enumerate()
        {
            let weight = random(cout * cin * 9, 70 + n as u64);
            let bias = Some(random(cout, 80 + n as u64));
            let fast = Conv2d::new(&weight, bias.clone(), cin, cout, 3, 1, 1);
            let mut gemm = Conv2d::new(&weight, bias, cin, cout, 3, 1, 1);
            gemm.method = Method::Gemm(PackedWeight::new(&weight, cout, cin * 9));
            let x = Planes::new(cin, h, w, random(cin * h * w, 90 + n as u64));
            for relu in [false, true] {
                let what = format!("winograd {cin}->{cout} {h}x{w} relu {relu}");
                assert_close(
                    &fast.forward(&x, relu).data,
                    &gemm.forward(&x, relu).data,
                    WINOGRAD_TOL,
                    &what,
                );
            }
            let mut acc = vec![0.25; cout * h * w];
            let mut want = acc.clone();
            fast.forward_into(&x, true, &mut acc, true);
            gemm.forward_into(&x, true, &mut want, true);
            assert_close(&acc, &want, WINOGRAD_TOL, "winograd accumulate");
            let tiled = std::sync::Mutex::new(vec![f32::NAN; cout * h * w]);
            fast.forward_tiles(&x, (h, w), |c0, cols, tile| {
                let mut out = tiled.lock().unwrap();
                for (o, row) in tile.chunks_exact(cols).enumerate() {
                    out[o * h * w + c0..][..cols].copy_from_slice(row);
                }
            });
            let want = gemm.forward(&x, false);
            assert_close(
                &tiled.into_inner().unwrap(),
                &want.data,
                WINOGRAD_TOL,
                "winograd tiles",
            );
            // Of the map resized on the fly, against the resized map.
            let (h2, w2) = (2 * h + 3, w + 5);
            let tiled = std::sync::Mutex::new(vec![f32::NAN; cout * h2 * w2]);
            fast.forward_tiles(&x, (h2, w2), |c0, cols, tile| {
                let mut out = tiled.lock().unwrap();
                for (o, row) in tile.chunks_exact(cols).enumerate() {
                    out[o * h2 * w2 + c0..][..cols].copy_from_slice(row);
                }
            });
            let resized = gemm.forward(&upsample_planes(&x, h2, w2), false);
            assert_close(
                &tiled.into_inner().unwrap(),
                &resized.data,
                WINOGRAD_TOL,
                "winograd tiles of the resized map",
            );
            // The whole map as one band: rows of tiles that start anywhere in a weight panel,
            // so vectors of tiles cross from one panel into the next.
            #[cfg(target_arch = "x86_64")]
            if let Method::Winograd(wg) = &fast.method {
                let mut one = vec![f32::NAN; cout * h * w];
                let out = BandOut {
                    ptr: one.as_mut_ptr(),
                    row0: 0,
                    plane: h * w,
                    accumulate: false,
                };
                let tiles = h.div_ceil(TILE) * w.div_ceil(TILE);
                // SAFETY: AVX-512F was detected when `wg` was built; `one` holds the map.
                let input = MapRows::whole(&x);
                unsafe { wg.band(&input, false, 0, tiles, fast.bias.as_deref(), &out) };
                assert_close(&one, &want.data, WINOGRAD_TOL, "winograd single band");
            }
        }
    }

    #[test]
    fn conv2d_stride2_output_size_rounds_up() {
        let conv = Conv2d::new(&[0.0; 9], None, 1, 1, 3, 2, 1);
        assert_eq!(conv.out_size(37, 49), (19, 25));
        assert_eq!(conv.out_size(5, 7), (3, 4));
    }

    #[test]
    fn conv_transpose_matches_naive() {
        for (n, &(cin, cout, k, h, w)) in [(3, 5, 4, 3, 5), (4, 2, 2, 5, 7), (2, 3, 4, 9, 31)]
            .iter()
            .enumerate()
        {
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
        let pe = PatchEmbed::new(&weight, bias.clone(), cin, p);
        let mut tokens = vec![0.0; (h / p) * (w / p) * d];
        pe.forward(&x, h, w, &mut tokens);
        let spec = Naive {
            weight,
            bias: Some(bias),
            cin,
            cout: d,
            k: p,
            stride: p,
            pad: 0,
        };
        let planes = spec.conv(&Planes::new(cin, h, w, x), false);
        let n_p = (h / p) * (w / p);
        let expected: Vec<f32> = (0..n_p * d)
            .map(|i| planes[(i % d) * n_p + i / d])
            .collect();
        assert_close(&tokens, &expected, 1e-5, "patch embed");
    }
}
