//! 3x3 convolutions with stride 1 and padding 1 by Winograd F(4x4, 3x3) (Lavin and Gray,
//! 2016) on the points 0, 1, -1, 1/2, -2 and infinity: each 4x4 output tile takes 36 products of
//! transformed 6x6 input and weight tiles instead of 144, computed as 36 GEMMs (one per
//! transform point) over the tiles of a band. The DPT decoder's 3x3 convolutions are most
//! of its work; F(2x2, 3x3) took 16 products per 4 outputs where this takes 36 per 16
//! (1 thread: a 64-channel 148x196 map 9.4 -> 6.0 ms, 64 to 32 channels at 296x392
//! 23.6 -> 15.9 ms), at about six times its rounding error. Of
//! the point sets with small coefficients, this one rounds least (Barabasz et al., 2020;
//! measured in f32: max error 1.0e-5 on 8 channels of values in [-1, 1], against 2.8e-5
//! for 0, +-1, +-2 and 1.9e-6 for F(2x2, 3x3)).
//!
//! The transforms run 16 horizontally adjacent tiles per AVX-512 vector, so this path
//! exists only on CPUs with AVX-512F; [`super::conv::Conv2d`] keeps im2col elsewhere.

use std::arch::x86_64::*;

use super::gemm::{gemm_packed, pack_a, packed_a_len, packed_b_len, MatRef, NR};
use super::scratch::with_scratch;
use super::Planes;

/// Transform points of a 6x6 tile.
const POINTS: usize = 36;
/// Output rows and columns of a tile.
pub(crate) const TILE: usize = 4;
/// Tiles per vector.
const LANES: usize = 16;
/// Floats of transformed inputs and products per band (1 MB): with the band's input rows
/// they stay within a 2 MB L2 (64-channel bands of 384 tiles, 3 MB, made the fusion blocks
/// 15-20 % slower).
const BAND_FLOATS: usize = 256 * 1024;

/// `B^T` of F(4x4, 3x3): the input transform `B^T d B`.
#[cfg(test)]
const BT: [[f64; 6]; 6] = [
    [1.0, -1.5, -2.0, 1.5, 1.0, 0.0],
    [0.0, -1.0, 0.5, 2.5, 1.0, 0.0],
    [0.0, 1.0, -2.5, 0.5, 1.0, 0.0],
    [0.0, -2.0, -1.0, 2.0, 1.0, 0.0],
    [0.0, 0.5, -1.0, -0.5, 1.0, 0.0],
    [0.0, 1.0, -1.5, -2.0, 1.5, 1.0],
];

/// `G` of F(4x4, 3x3): the weight transform `G g G^T`.
const G: [[f64; 3]; 6] = [
    [1.0, 0.0, 0.0],
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [-1.0 / 3.0, 1.0 / 3.0, -1.0 / 3.0],
    [-16.0 / 15.0, -8.0 / 15.0, -4.0 / 15.0],
    [1.0 / 15.0, -2.0 / 15.0, 4.0 / 15.0],
    [0.0, 0.0, 1.0],
];

/// `A^T` of F(4x4, 3x3): the output transform `A^T m A`.
#[cfg(test)]
const AT: [[f64; 6]; 4] = [
    [1.0, 1.0, 1.0, 1.0, 1.0, 0.0],
    [0.0, 1.0, -1.0, 0.5, -2.0, 0.0],
    [0.0, 1.0, 1.0, 0.25, 4.0, 0.0],
    [0.0, 1.0, -1.0, 0.125, -8.0, 1.0],
];

/// The weight of a 3x3 convolution, transformed (`G g G^T`) and packed once at load as the
/// left operands of the 36 GEMMs.
pub(crate) struct Winograd {
    u: Vec<f32>,
    cin: usize,
    cout: usize,
}

/// Rows `row0 ..` of every channel of a `c x h x w` map, channel after channel: the whole
/// map, or only the rows a band reads ([`band_input_rows`]).
pub(crate) struct MapRows<'a> {
    pub data: &'a [f32],
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub row0: usize,
}

impl<'a> MapRows<'a> {
    /// All of `x`.
    pub fn whole(x: &'a Planes) -> MapRows<'a> {
        MapRows {
            data: &x.data,
            c: x.c,
            h: x.h,
            w: x.w,
            row0: 0,
        }
    }

    /// Rows held per channel.
    fn rows(&self) -> usize {
        self.data.len() / (self.c * self.w)
    }
}

/// The input rows (of an `h x w` map) that tiles `first .. first + len` read.
pub(crate) fn band_input_rows(h: usize, w: usize, first: usize, len: usize) -> (usize, usize) {
    let (ty_first, ty_last) = Tiles {
        first,
        len,
        row_tiles: w.div_ceil(TILE),
    }
    .rows();
    (
        (TILE * ty_first).saturating_sub(1),
        (TILE * ty_last + TILE + 1).min(h),
    )
}

/// Where a band's output goes: pixel `(y, x)` of channel `o` at `ptr + o plane + (y - row0) w
/// + x`, added to what is there when `accumulate`.
pub(crate) struct BandOut {
    pub ptr: *mut f32,
    pub row0: usize,
    pub plane: usize,
    pub accumulate: bool,
}

impl Winograd {
    /// Whether this CPU runs the Winograd path.
    pub fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
    }

    /// Transforms the checkpoint weight `[cout, cin, 3, 3]` (in f64, rounded once).
    pub fn new(weight: &[f32], cin: usize, cout: usize) -> Winograd {
        assert_eq!(weight.len(), cout * cin * 9, "3x3 weight size");
        let mut points = vec![0.0f32; POINTS * cout * cin];
        for (oc, g) in weight.chunks_exact(9).enumerate() {
            for a in 0..6 {
                for b in 0..6 {
                    let mut s = 0.0f64;
                    for i in 0..3 {
                        for j in 0..3 {
                            s += G[a][i] * g[i * 3 + j] as f64 * G[b][j];
                        }
                    }
                    points[(a * 6 + b) * cout * cin + oc] = s as f32;
                }
            }
        }
        let len = packed_a_len(cout, cin);
        let mut u = vec![0.0; POINTS * len];
        for (p, dst) in u.chunks_exact_mut(len).enumerate() {
            pack_a(MatRef::rows(&points[p * cout * cin..], cin), cout, cin, dst);
        }
        Winograd { u, cin, cout }
    }

    /// Tiles per band whose transformed inputs and products fit in [`BAND_FLOATS`].
    pub fn band_tiles(&self) -> usize {
        (BAND_FLOATS / (POINTS * (self.cin + self.cout))).max(1)
    }

    /// Tiles `first .. first + len` of the convolution of `x` (tiles in row-major order,
    /// `w.div_ceil(4)` per row; ReLU'd on the fly when `relu`), plus `bias`, into `out`.
    ///
    /// # Safety
    /// AVX-512F must be present ([`Winograd::available`]); every output address of the
    /// band's pixels must be valid for reads and writes and not accessed by anyone else
    /// during the call.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn band(
        &self,
        x: &MapRows,
        relu: bool,
        first: usize,
        len: usize,
        bias: Option<&[f32]>,
        out: &BandOut,
    ) {
        assert_eq!(x.c, self.cin, "conv input channels");
        let row_tiles = x.w.div_ceil(TILE);
        assert!(
            len > 0 && first + len <= x.h.div_ceil(TILE) * row_tiles,
            "band inside the map"
        );
        let (r0, r1) = band_input_rows(x.h, x.w, first, len);
        assert!(
            x.data.len() == x.c * x.rows() * x.w && x.row0 <= r0 && r1 <= x.row0 + x.rows(),
            "the band's input rows at hand"
        );
        let band = Tiles {
            first,
            len,
            row_tiles,
        };
        let (v_len, m_len) = (packed_b_len(self.cin, len), self.cout * len);
        let (v_step, m_step) = (point_stride(v_len), point_stride(m_len));
        with_scratch(POINTS * v_step, POINTS * m_step, |v, m| {
            // The ReLU as a constant: tested once, not at every load of the inner loop.
            if relu {
                self.input_transform::<true>(x, &band, v, v_step);
            } else {
                self.input_transform::<false>(x, &band, v, v_step);
            }
            let u_len = packed_a_len(self.cout, self.cin);
            for p in 0..POINTS {
                let (u, v) = (&self.u[p * u_len..][..u_len], &v[p * v_step..][..v_len]);
                let m = &mut m[p * m_step..][..m_len];
                gemm_packed(self.cout, len, self.cin, u, v, m, len, false);
            }
            self.output_transform(x, &band, m, m_step, bias, out);
        });
    }

    /// `B^T d B` of every tile of the band and channel into the 36 packed right operands
    /// (`v_step` apart), of the input ReLU'd when `RELU`: channel `c` is row `c`, tile `n` of
    /// the band column `n`.
    #[target_feature(enable = "avx512f")]
    // Compiled on its own, like the output transform, so that how LLVM inlines them into
    // the band (and their speed) does not move with unrelated changes.
    #[inline(never)]
    unsafe fn input_transform<const RELU: bool>(
        &self,
        x: &MapRows,
        band: &Tiles,
        v: &mut [f32],
        v_step: usize,
    ) {
        let (h, w) = (x.h as isize, x.w as isize);
        let cin = self.cin;
        let zero = _mm512_setzero_ps();
        // The band's input rows of a plane are one contiguous run; the next channel's run is
        // fetched into L2 while this channel is transformed, a share per vector of tiles. A
        // band reads only a few rows of each of many planes that come from memory, runs too
        // short for the hardware prefetcher.
        let (ty_first, ty_last) = band.rows();
        let (first_row, end_row) = band_input_rows(x.h, x.w, band.first, band.len);
        let run_lines = ((end_row - first_row) * x.w).div_ceil(LANES);
        let vectors: usize = (ty_first..=ty_last)
            .map(|ty| band.columns(ty).len().div_ceil(LANES))
            .sum();
        let lines_per_vector = run_lines.div_ceil(vectors);
        for c in 0..cin {
            // Row r of the channel at `plane + r w` (rows below `row0` are never read).
            let plane = x
                .data
                .as_ptr()
                .add(c * x.rows() * x.w)
                .wrapping_sub(x.row0 * x.w);
            let next_run = plane.wrapping_add((x.rows() + first_row) * x.w);
            let mut vector = 0;
            for ty in ty_first..=ty_last {
                let columns = band.columns(ty);
                for tx0 in columns.clone().step_by(LANES) {
                    if c + 1 < cin {
                        let first = vector * lines_per_vector;
                        for line in first..(first + lines_per_vector).min(run_lines) {
                            // Prefetches never fault; the address is inside the next plane.
                            _mm_prefetch::<_MM_HINT_T1>(
                                next_run.wrapping_add(line * LANES) as *const i8
                            );
                        }
                    }
                    vector += 1;
                    // d[i][j] of tile (ty, tx) is row 4 ty - 1 + i, column 4 tx - 1 + j.
                    let base = (TILE * tx0) as isize - 1;
                    // Built row by row, not zeroed first: a zeroed 6x6 array of vectors was a
                    // memset call per vector of tiles (6 % of the convolution).
                    let rows: [[__m512; 6]; 6] = std::array::from_fn(|i| {
                        let r = (TILE * ty) as isize - 1 + i as isize;
                        if (0..h).contains(&r) {
                            transform6(phases::<RELU>(plane.wrapping_offset(r * w), base, w))
                        } else {
                            [zero; 6]
                        }
                    });
                    let n = band.column(ty, tx0);
                    let valid = (columns.end - tx0).min(LANES);
                    for k in 0..6 {
                        for (a, value) in transform6(col(&rows, k)).iter().enumerate() {
                            let point = v.as_mut_ptr().add((a * 6 + k) * v_step);
                            store_packed(point, cin, c, n, valid, *value);
                        }
                    }
                }
            }
        }
        // Columns past the band in its last weight panel are read by the GEMM (and not
        // stored): zeros, not whatever the scratch held (a subnormal costs an assist).
        let (tail, pad) = (band.len % NR, NR - band.len % NR);
        if tail != 0 {
            let last = (band.len / NR) * cin * NR;
            for p in 0..POINTS {
                for c in 0..cin {
                    v[p * v_step + last + c * NR + tail..][..pad].fill(0.0);
                }
            }
        }
    }

    /// `A^T m A` of every tile and output channel (the 36 products `m_step` apart), plus the
    /// bias, into the output.
    #[target_feature(enable = "avx512f")]
    #[inline(never)]
    unsafe fn output_transform(
        &self,
        x: &MapRows,
        band: &Tiles,
        m: &[f32],
        m_step: usize,
        bias: Option<&[f32]>,
        out: &BandOut,
    ) {
        let (h, w) = (x.h, x.w);
        let (ty_first, ty_last) = band.rows();
        for o in 0..self.cout {
            let b = _mm512_set1_ps(bias.map_or(0.0, |b| b[o]));
            for ty in ty_first..=ty_last {
                let columns = band.columns(ty);
                for tx0 in columns.clone().step_by(LANES) {
                    let n = band.column(ty, tx0);
                    let valid = (columns.end - tx0).min(LANES);
                    let mask = lanes_below(valid);
                    let at = m.as_ptr().add(o * band.len + n);
                    let q: [[__m512; 6]; 6] = std::array::from_fn(|a| {
                        std::array::from_fn(|k| {
                            _mm512_maskz_loadu_ps(mask, at.add((a * 6 + k) * m_step))
                        })
                    });
                    // A^T along the tile's columns, then along its rows.
                    let cols: [[__m512; 4]; 6] = std::array::from_fn(|k| inverse6(col(&q, k)));
                    let t: [[__m512; 6]; 4] = std::array::from_fn(|i| cols.map(|c| c[i]));
                    for (i, ti) in t.iter().enumerate() {
                        let y = TILE * ty + i;
                        if y >= h {
                            break;
                        }
                        let row = out.ptr.add(o * out.plane + (y - out.row0) * w);
                        let values = inverse6(*ti).map(|v| _mm512_add_ps(v, b));
                        let (x0, x1) = (TILE * tx0, (TILE * (tx0 + valid)).min(w));
                        for (s, v) in interleave4(values).into_iter().enumerate() {
                            let col = x0 + 16 * s;
                            if col >= x1 {
                                break;
                            }
                            let mask = lanes_below(x1 - col);
                            let dst = row.add(col);
                            let v = if out.accumulate {
                                _mm512_add_ps(_mm512_maskz_loadu_ps(mask, dst), v)
                            } else {
                                v
                            };
                            _mm512_mask_storeu_ps(dst, mask, v);
                        }
                    }
                }
            }
        }
    }
}

/// Column `k` of a 6x6 tile of vectors.
#[inline(always)]
fn col(q: &[[__m512; 6]; 6], k: usize) -> [__m512; 6] {
    std::array::from_fn(|i| q[i][k])
}

/// A band's tiles: `first .. first + len` in row-major order, `row_tiles` per row.
struct Tiles {
    first: usize,
    len: usize,
    row_tiles: usize,
}

impl Tiles {
    /// The first and last tile rows the band touches.
    fn rows(&self) -> (usize, usize) {
        (
            self.first / self.row_tiles,
            (self.first + self.len - 1) / self.row_tiles,
        )
    }

    /// The band's tile columns in tile row `ty`.
    fn columns(&self, ty: usize) -> std::ops::Range<usize> {
        let start = ty * self.row_tiles;
        let from = self.first.max(start) - start;
        let to = (self.first + self.len).min(start + self.row_tiles) - start;
        from..to
    }

    /// The band's column (GEMM column) of tile `(ty, tx)`.
    fn column(&self, ty: usize, tx: usize) -> usize {
        ty * self.row_tiles + tx - self.first
    }
}

/// The mask of lanes `0 .. n` (`n <= 16`).
fn lanes_below(n: usize) -> __mmask16 {
    ((1u32 << n.min(16)) - 1) as __mmask16
}

/// Stores the `valid` lanes of `value` as columns `n ..` of row `c` of a packed right operand
/// with `rows` rows (panels of `NR` columns, row-major inside): two masked stores where the
/// columns cross into the next panel.
///
/// # Safety
/// AVX-512F must be present; the columns must lie inside the operand at `point`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn store_packed(
    point: *mut f32,
    rows: usize,
    c: usize,
    n: usize,
    valid: usize,
    value: __m512,
) {
    let (panel, lane) = (n / NR, n % NR);
    let split = (NR - lane).min(valid);
    let at = point.add(panel * rows * NR + c * NR + lane);
    _mm512_mask_storeu_ps(at, lanes_below(split), value);
    if split < valid {
        // Lanes `split ..` go to the next panel's row from its start: the base lies `split`
        // floats before it, and the masked-off lanes below are never written.
        let next = point
            .add((panel + 1) * rows * NR + c * NR)
            .wrapping_sub(split);
        let mask = lanes_below(valid) & !lanes_below(split);
        _mm512_mask_storeu_ps(next, mask, value);
    }
}

/// The six columns `d[.][j]` of 16 tiles in one input row: lane `l` of entry `j` is
/// `line[base + 4 l + j]` (ReLU'd when `RELU`), 0 outside `0 .. w`.
///
/// # Safety
/// AVX-512F must be present; `line` must hold `w` floats.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn phases<const RELU: bool>(line: *const f32, base: isize, w: isize) -> [__m512; 6] {
    let inside = base >= 0 && base + 66 <= w;
    let zero = _mm512_setzero_ps();
    let relu = |v: __m512| if RELU { _mm512_max_ps(v, zero) } else { v };
    // 16 input columns from `from`, zero outside the row.
    let load = |from: isize| {
        let v = if inside {
            _mm512_loadu_ps(line.offset(from))
        } else {
            let lo = (-from).clamp(0, 16);
            let hi = (w - from).clamp(0, 16);
            let mask = ((1u32 << hi) - 1) & !((1u32 << lo) - 1);
            // Masked-off lanes are never accessed, so the address may lie outside the line
            // (wrapping arithmetic keeps it defined).
            _mm512_maskz_loadu_ps(mask as __mmask16, line.wrapping_offset(from))
        };
        relu(v)
    };
    let scalar = |at: isize| {
        let v = if (0..w).contains(&at) {
            *line.offset(at)
        } else {
            0.0
        };
        relu(_mm512_set1_ps(v))
    };
    let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let l: [__m512; 4] = std::array::from_fn(|q| load(base + 16 * q as isize));
    // Columns base + 2 i (e) and base + 2 i + 1 (o), then every fourth.
    let (e0, o0) = two_picks(l[0], l[1], even, odd);
    let (e1, o1) = two_picks(l[2], l[3], even, odd);
    let (x0, x2) = two_picks(e0, e1, even, odd);
    let (x1, x3) = two_picks(o0, o1, even, odd);
    // Columns 4 and 5 of tile l are columns 0 and 1 of tile l + 1; the last lane's come
    // from past the 64 loaded columns.
    let next = |v: __m512, at: isize| {
        _mm512_castsi512_ps(_mm512_alignr_epi32::<1>(
            _mm512_castps_si512(scalar(at)),
            _mm512_castps_si512(v),
        ))
    };
    let x4 = next(x0, base + 64);
    let x5 = next(x1, base + 65);
    [x0, x1, x2, x3, x4, x5]
}

/// `B^T x` for one 6-vector of the input transform (rows of `B^T` in [`BT`]).
#[target_feature(enable = "avx512f")]
#[inline]
fn transform6([x0, x1, x2, x3, x4, x5]: [__m512; 6]) -> [__m512; 6] {
    let c = _mm512_set1_ps;
    let (a, b) = (_mm512_sub_ps(x4, x2), _mm512_sub_ps(x3, x1));
    [
        _mm512_fmadd_ps(
            c(1.5),
            b,
            _mm512_fmadd_ps(c(-2.0), x2, _mm512_add_ps(x4, x0)),
        ),
        _mm512_fmadd_ps(
            c(2.5),
            x3,
            _mm512_fmadd_ps(c(0.5), x2, _mm512_sub_ps(x4, x1)),
        ),
        _mm512_fmadd_ps(
            c(0.5),
            x3,
            _mm512_fmadd_ps(c(-2.5), x2, _mm512_add_ps(x4, x1)),
        ),
        _mm512_fmadd_ps(c(2.0), b, a),
        _mm512_fmadd_ps(c(-0.5), b, a),
        _mm512_fmadd_ps(
            c(1.5),
            a,
            _mm512_fmadd_ps(c(-2.0), x3, _mm512_add_ps(x5, x1)),
        ),
    ]
}

/// `A^T m` for one 6-vector of the output transform (rows of `A^T` in [`AT`]).
#[target_feature(enable = "avx512f")]
#[inline]
fn inverse6([m0, m1, m2, m3, m4, m5]: [__m512; 6]) -> [__m512; 4] {
    let c = _mm512_set1_ps;
    let (s12, d12) = (_mm512_add_ps(m1, m2), _mm512_sub_ps(m1, m2));
    [
        _mm512_add_ps(_mm512_add_ps(m0, s12), _mm512_add_ps(m3, m4)),
        _mm512_fmadd_ps(c(0.5), m3, _mm512_fmadd_ps(c(-2.0), m4, d12)),
        _mm512_fmadd_ps(c(0.25), m3, _mm512_fmadd_ps(c(4.0), m4, s12)),
        _mm512_fmadd_ps(
            c(0.125),
            m3,
            _mm512_fmadd_ps(c(-8.0), m4, _mm512_add_ps(d12, m5)),
        ),
    ]
}

/// The lanes of `u` and `v` (as 32 values) that `first` and `second` index.
#[target_feature(enable = "avx512f")]
#[inline]
fn two_picks(u: __m512, v: __m512, first: __m512i, second: __m512i) -> (__m512, __m512) {
    (
        _mm512_permutex2var_ps(u, first, v),
        _mm512_permutex2var_ps(u, second, v),
    )
}

/// Output columns of 16 tiles: `y[j]` lane `l` is column `4 l + j`; returned as the 64
/// columns in order, 16 per vector.
#[target_feature(enable = "avx512f")]
#[inline]
fn interleave4(y: [__m512; 4]) -> [__m512; 4] {
    let lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    let hi = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    // Pairs (y0, y1) and (y2, y3) of each lane, then the two pairs of a lane side by side.
    let (a, b) = two_picks(y[0], y[1], lo, hi);
    let (c, d) = two_picks(y[2], y[3], lo, hi);
    let pd = |u: __m512, idx: __m512i, v: __m512| {
        _mm512_castpd_ps(_mm512_permutex2var_pd(
            _mm512_castps_pd(u),
            idx,
            _mm512_castps_pd(v),
        ))
    };
    let lo2 = _mm512_setr_epi64(0, 8, 1, 9, 2, 10, 3, 11);
    let hi2 = _mm512_setr_epi64(4, 12, 5, 13, 6, 14, 7, 15);
    [pd(a, lo2, c), pd(a, hi2, c), pd(b, lo2, d), pd(b, hi2, d)]
}

/// Distance between the 36 per-point matrices of `len` floats: one cache line past a whole
/// number of 4 KB pages. The transforms touch all 36 at the same offset at once, and at
/// multiples of 4 KB apart the lines fall into one set of the 12-way L1 and evict each
/// other: the F(2x2, 3x3) input transform of a 64-channel 296x392 map, its data in cache,
/// took 10.2 ms instead of 7.2.
fn point_stride(len: usize) -> usize {
    const PAGE_FLOATS: usize = 1024;
    len.next_multiple_of(PAGE_FLOATS) + super::pool::LINE_FLOATS
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y = M x` in f64 for a matrix of 6 columns.
    fn apply<const R: usize>(m: &[[f64; 6]; R], x: [f64; 6]) -> [f64; R] {
        std::array::from_fn(|r| (0..6).map(|j| m[r][j] * x[j]).sum())
    }

    fn lanes(v: __m512) -> [f32; 16] {
        // SAFETY: a plain store of one vector into 16 floats.
        let mut out = [0.0; 16];
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), v) };
        out
    }

    #[test]
    fn matrices_give_the_3x3_correlation() {
        // A^T [(G g G^T) (.) (B^T d B)] A is the correlation of d with g, for all 4x4 outputs.
        let d: Vec<f64> = (0..36).map(|i| ((i * 37 % 11) as f64) - 5.0).collect();
        let g: Vec<f64> = (0..9).map(|i| ((i * 7 % 5) as f64) - 2.0).collect();
        let gt = |a: usize, b: usize| -> f64 {
            (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| G[a][i] * g[i * 3 + j] * G[b][j])
                .sum()
        };
        let bt = |a: usize, b: usize| -> f64 {
            (0..6)
                .flat_map(|i| (0..6).map(move |j| (i, j)))
                .map(|(i, j)| BT[a][i] * d[i * 6 + j] * BT[b][j])
                .sum()
        };
        let m: Vec<f64> = (0..36)
            .map(|p| gt(p / 6, p % 6) * bt(p / 6, p % 6))
            .collect();
        for y in 0..4 {
            for x in 0..4 {
                let got: f64 = (0..36).map(|p| AT[y][p / 6] * m[p] * AT[x][p % 6]).sum();
                let want: f64 = (0..9).map(|k| d[(y + k / 3) * 6 + x + k % 3] * g[k]).sum();
                assert!(
                    (got - want).abs() < 1e-9,
                    "output ({y}, {x}): {got} vs {want}"
                );
            }
        }
    }

    /// Whether the vector tests can run on this CPU (saying so when not).
    fn vectors_here() -> bool {
        let here = Winograd::available();
        if !here {
            eprintln!("skipped: no AVX-512F on this CPU");
        }
        here
    }

    #[test]
    fn vector_transforms_match_the_matrices() {
        if !vectors_here() {
            return;
        }
        let x: [[f32; 16]; 6] =
            std::array::from_fn(|j| std::array::from_fn(|l| (j * 16 + l) as f32 * 0.37 - 11.0));
        // SAFETY: AVX-512F is present.
        let (fwd, inv) = unsafe {
            let v = x.map(|row| _mm512_loadu_ps(row.as_ptr()));
            (transform6(v).map(lanes), inverse6(v).map(lanes))
        };
        for l in 0..16 {
            let column: [f64; 6] = std::array::from_fn(|j| x[j][l] as f64);
            let (want_fwd, want_inv) = (apply(&BT, column), apply(&AT, column));
            for (r, want) in want_fwd.iter().enumerate() {
                assert!(
                    (fwd[r][l] as f64 - want).abs() < 1e-4,
                    "B^T row {r} lane {l}"
                );
            }
            for (r, want) in want_inv.iter().enumerate() {
                assert!(
                    (inv[r][l] as f64 - want).abs() < 1e-4,
                    "A^T row {r} lane {l}"
                );
            }
        }
    }

    #[test]
    fn phases_and_interleave_are_each_others_layouts() {
        if !vectors_here() {
            return;
        }
        // A row whose columns 0 .. w hold their index minus 39 (negative on the left, for the
        // ReLU); 16 tiles read from base on, at the left edge (base -1), inside and past the
        // right edge.
        let w = 90isize;
        let line: Vec<f32> = (0..w).map(|i| (1 + i) as f32 - 40.0).collect();
        for base in [-1isize, 7, 23, 60] {
            for relu in [false, true] {
                // SAFETY: AVX-512F is present; the line holds w floats.
                let got = unsafe {
                    if relu {
                        phases::<true>(line.as_ptr(), base, w)
                    } else {
                        phases::<false>(line.as_ptr(), base, w)
                    }
                };
                for (j, v) in got.into_iter().enumerate() {
                    for (l, value) in lanes(v).into_iter().enumerate() {
                        let at = base + 4 * l as isize + j as isize;
                        let mut want = if (0..w).contains(&at) {
                            line[at as usize]
                        } else {
                            0.0
                        };
                        if relu {
                            want = want.max(0.0);
                        }
                        assert_eq!(value, want, "base {base} column {j} lane {l}");
                    }
                }
            }
        }
        let y: [__m512; 4] = std::array::from_fn(|j| {
            let v: [f32; 16] = std::array::from_fn(|l| (4 * l + j) as f32);
            // SAFETY: AVX-512F is present.
            unsafe { _mm512_loadu_ps(v.as_ptr()) }
        });
        // SAFETY: AVX-512F is present.
        let columns = unsafe { interleave4(y) };
        for (s, v) in columns.into_iter().enumerate() {
            let want: [f32; 16] = std::array::from_fn(|i| (16 * s + i) as f32);
            assert_eq!(lanes(v), want, "output vector {s}");
        }
    }
}
