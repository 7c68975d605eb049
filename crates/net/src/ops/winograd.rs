//! 3x3 convolutions with stride 1 and padding 1 by Winograd F(2x2, 3x3) (Lavin and Gray,
//! 2016): each 2x2 output tile takes 16 products of transformed 4x4 input and weight tiles
//! instead of 36, computed as 16 GEMMs (one per transform point) over all tiles of a band
//! of tile rows. The DPT decoder's 3x3 convolutions are most of its work, and im2col cost
//! them a 9x copy of their input besides.
//!
//! The transforms run 16 horizontally adjacent tiles per AVX-512 vector, so this path
//! exists only on CPUs with AVX-512F; [`super::conv::Conv2d`] keeps im2col elsewhere.

use std::arch::x86_64::*;

use super::gemm::{gemm_packed, pack_a, packed_a_len, packed_b_len, MatRef, NR};
use super::scratch::with_scratch;
use super::Planes;

/// Transform points of a 4x4 tile.
const POINTS: usize = 16;
/// Tiles per vector.
const LANES: usize = 16;
/// Floats of transformed inputs and products per band (1 MB): with the band's input rows
/// they stay within a 2 MB L2 (64-channel bands of 384 tiles, 3 MB, made the fusion blocks
/// 15-20 % slower).
const BAND_FLOATS: usize = 256 * 1024;

/// The weight of a 3x3 convolution, transformed (`G g G^T`) and packed once at load as the
/// left operands of the 16 GEMMs.
pub(crate) struct Winograd {
    u: Vec<f32>,
    cin: usize,
    cout: usize,
}

impl Winograd {
    /// Whether this CPU runs the Winograd path.
    pub fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
    }

    /// Transforms the checkpoint weight `[cout, cin, 3, 3]` (in f64, rounded once).
    pub fn new(weight: &[f32], cin: usize, cout: usize) -> Winograd {
        assert_eq!(weight.len(), cout * cin * 9, "3x3 weight size");
        const G: [[f64; 3]; 4] = [
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ];
        let mut points = vec![0.0f32; POINTS * cout * cin];
        for (oc, g) in weight.chunks_exact(9).enumerate() {
            for a in 0..4 {
                for b in 0..4 {
                    let mut s = 0.0f64;
                    for i in 0..3 {
                        for j in 0..3 {
                            s += G[a][i] * g[i * 3 + j] as f64 * G[b][j];
                        }
                    }
                    points[(a * 4 + b) * cout * cin + oc] = s as f32;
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

    /// Tile rows per band for an input of width `w`, and the tiles per row (rounded up to
    /// whole vectors; the extra tiles read zeros and are not stored).
    pub fn band_geometry(&self, w: usize) -> (usize, usize) {
        let row_tiles = w.div_ceil(2).div_ceil(LANES) * LANES;
        let tiles = BAND_FLOATS / (POINTS * (self.cin + self.cout));
        ((tiles / row_tiles).max(1), row_tiles)
    }

    /// Output rows `2 ty0 .. min(2 ty1, h)` of the convolution of `x` (ReLU'd on the fly
    /// when `relu`), plus `bias`, written to (or with `accumulate`, added to) `dst`: row
    /// `2 ty0 + r`, column `c` of channel `o` at `dst + o cs + r w + c`.
    ///
    /// # Safety
    /// AVX-512F must be present ([`Winograd::available`]); every such address must be valid
    /// for reads and writes and not accessed by anyone else during the call.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub unsafe fn band(
        &self,
        x: &Planes,
        relu: bool,
        ty0: usize,
        ty1: usize,
        bias: Option<&[f32]>,
        dst: *mut f32,
        cs: usize,
        accumulate: bool,
    ) {
        assert_eq!(x.c, self.cin, "conv input channels");
        assert!(ty0 < ty1 && 2 * ty0 < x.h, "band inside the output");
        let (_, row_tiles) = self.band_geometry(x.w);
        let nt = (ty1 - ty0) * row_tiles;
        let (v_len, m_len) = (packed_b_len(self.cin, nt), self.cout * nt);
        let (v_step, m_step) = (point_stride(v_len), point_stride(m_len));
        with_scratch(POINTS * v_step, POINTS * m_step, |v, m| {
            // The ReLU as a constant: tested once, not at every load of the inner loop.
            if relu {
                self.input_transform::<true>(x, ty0, ty1, row_tiles, v, v_step);
            } else {
                self.input_transform::<false>(x, ty0, ty1, row_tiles, v, v_step);
            }
            let u_len = packed_a_len(self.cout, self.cin);
            for p in 0..POINTS {
                let (u, v) = (&self.u[p * u_len..][..u_len], &v[p * v_step..][..v_len]);
                gemm_packed(
                    self.cout,
                    nt,
                    self.cin,
                    u,
                    v,
                    &mut m[p * m_step..][..m_len],
                    nt,
                    false,
                );
            }
            self.output_transform(x, ty0, ty1, row_tiles, m, m_step, bias, dst, cs, accumulate);
        });
    }

    /// `B^T d B` of every tile of the band and channel into the 16 packed right operands
    /// (`v_step` apart), of the input ReLU'd when `RELU`: channel `c` is row `c`, tile `(ty, tx)`
    /// is column `(ty - ty0) row_tiles + tx`.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    // Compiled on its own, like the output transform, so that how LLVM inlines them into
    // the band (and their speed) does not move with unrelated changes.
    #[inline(never)]
    unsafe fn input_transform<const RELU: bool>(
        &self,
        x: &Planes,
        ty0: usize,
        ty1: usize,
        row_tiles: usize,
        v: &mut [f32],
        v_step: usize,
    ) {
        let (h, w) = (x.h as isize, x.w as isize);
        let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        let zero = _mm512_setzero_ps();
        // The band's input rows of a plane are one contiguous run; the next channel's run is
        // fetched into L2 while this channel is transformed, a share per vector of tiles. A
        // band reads only a few rows of each of many planes that come from memory, runs too
        // short for the hardware prefetcher.
        let (first_row, end_row) = ((2 * ty0).saturating_sub(1), (2 * ty1 + 1).min(x.h));
        let run_lines = ((end_row - first_row) * x.w).div_ceil(LANES);
        let lines_per_vector = run_lines.div_ceil(row_tiles / LANES);
        for c in 0..self.cin {
            let plane = x.data.as_ptr().add(c * x.h * x.w);
            let next_run = plane.wrapping_add((x.h + first_row) * x.w);
            for tx0 in (0..row_tiles).step_by(LANES) {
                if c + 1 < self.cin {
                    let first = tx0 / LANES * lines_per_vector;
                    for line in first..(first + lines_per_vector).min(run_lines) {
                        // Prefetches never fault; the address is inside the next plane.
                        _mm_prefetch::<_MM_HINT_T1>(
                            next_run.wrapping_add(line * LANES) as *const i8
                        );
                    }
                }
                // The 16 tiles read columns `base .. base + 34`; inside the row, no masks.
                let base = 2 * tx0 as isize - 1;
                let inside = base >= 0 && base + 34 <= w;
                // 16 input columns from `from`, zero outside the row.
                let load = |line: *const f32, from: isize| {
                    let v = if inside {
                        _mm512_loadu_ps(line.offset(from))
                    } else {
                        let lo = (-from).clamp(0, 16);
                        let hi = (w - from).clamp(0, 16);
                        let mask = ((1u32 << hi) - 1) & !((1u32 << lo) - 1);
                        // Masked-off lanes are never accessed, so the address may lie
                        // outside the plane (wrapping arithmetic keeps it defined).
                        _mm512_maskz_loadu_ps(mask as __mmask16, line.wrapping_offset(from))
                    };
                    if RELU {
                        _mm512_max_ps(v, zero)
                    } else {
                        v
                    }
                };
                // Input row `r` as the tiles' columns 0..4: d[i][j] of a tile is row
                // 2 ty - 1 + i, column 2 tx - 1 + j.
                let row = |r: isize| {
                    if r < 0 || r >= h {
                        return [zero; 4];
                    }
                    let line = plane.wrapping_offset(r * w);
                    let (a, b) = (load(line, base), load(line, base + 16));
                    let (a2, b2) = (load(line, base + 2), load(line, base + 18));
                    [
                        _mm512_permutex2var_ps(a, even, b),
                        _mm512_permutex2var_ps(a, odd, b),
                        _mm512_permutex2var_ps(a2, even, b2),
                        _mm512_permutex2var_ps(a2, odd, b2),
                    ]
                };
                // Tile rows overlap by two input rows: each row is loaded once per column
                // of tiles, not twice.
                let top = 2 * ty0 as isize - 1;
                let mut d = [row(top), row(top + 1), [zero; 4], [zero; 4]];
                for ty in ty0..ty1 {
                    let r = 2 * ty as isize + 1;
                    (d[2], d[3]) = (row(r), row(r + 1));
                    let t = transform_rows(&d);
                    let n = (ty - ty0) * row_tiles + tx0;
                    let at = (n / NR) * self.cin * NR + c * NR + n % NR;
                    for (i, ti) in t.iter().enumerate() {
                        let col = transform_row(ti);
                        for (j, value) in col.iter().enumerate() {
                            let p = i * 4 + j;
                            _mm512_storeu_ps(v.as_mut_ptr().add(p * v_step + at), *value);
                        }
                    }
                    (d[0], d[1]) = (d[2], d[3]);
                }
            }
        }
    }

    /// `A^T m A` of every tile and output channel (the 16 products `m_step` apart), plus the
    /// bias, into `dst`.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    #[inline(never)]
    unsafe fn output_transform(
        &self,
        x: &Planes,
        ty0: usize,
        ty1: usize,
        row_tiles: usize,
        m: &[f32],
        m_step: usize,
        bias: Option<&[f32]>,
        dst: *mut f32,
        cs: usize,
        accumulate: bool,
    ) {
        let (h, w) = (x.h, x.w);
        let nt = (ty1 - ty0) * row_tiles;
        let lo_idx = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
        let hi_idx =
            _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
        for o in 0..self.cout {
            let b = _mm512_set1_ps(bias.map_or(0.0, |b| b[o]));
            for ty in ty0..ty1 {
                for tx0 in (0..row_tiles).step_by(LANES) {
                    let n = (ty - ty0) * row_tiles + tx0;
                    let mut q = [[_mm512_setzero_ps(); 4]; 4];
                    for (p, v) in q.iter_mut().flatten().enumerate() {
                        *v = _mm512_loadu_ps(m.as_ptr().add(p * m_step + o * nt + n));
                    }
                    // Rows of A^T: [1 1 1 0], [0 1 -1 -1].
                    let (mut t0, mut t1) = ([_mm512_setzero_ps(); 4], [_mm512_setzero_ps(); 4]);
                    for j in 0..4 {
                        t0[j] = _mm512_add_ps(_mm512_add_ps(q[0][j], q[1][j]), q[2][j]);
                        t1[j] = _mm512_sub_ps(_mm512_sub_ps(q[1][j], q[2][j]), q[3][j]);
                    }
                    for (r, t) in [t0, t1].iter().enumerate() {
                        let y = 2 * ty + r;
                        if y >= h {
                            break;
                        }
                        let left = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(t[0], t[1]), t[2]), b);
                        let right =
                            _mm512_add_ps(_mm512_sub_ps(_mm512_sub_ps(t[1], t[2]), t[3]), b);
                        let row = dst.add(o * cs + (y - 2 * ty0) * w);
                        for (half, idx) in [lo_idx, hi_idx].into_iter().enumerate() {
                            let col = 2 * tx0 + 16 * half;
                            if col >= w {
                                break;
                            }
                            let mask = (((1u32 << (w - col).min(16)) - 1) & 0xffff) as __mmask16;
                            let mut v = _mm512_permutex2var_ps(left, idx, right);
                            if accumulate {
                                v = _mm512_add_ps(_mm512_maskz_loadu_ps(mask, row.add(col)), v);
                            }
                            _mm512_mask_storeu_ps(row.add(col), mask, v);
                        }
                    }
                }
            }
        }
    }
}

/// Distance between the 16 per-point matrices of `len` floats: one cache line past a whole
/// number of 4 KB pages. The transforms touch all 16 at the same offset at once, and at
/// multiples of 4 KB apart (as the transformed inputs always are) the 16 lines fall into one
/// set of the 12-way L1 and evict each other: the input transform of a 64-channel 296x392
/// map, its data in cache, took 10.2 ms instead of 7.2.
fn point_stride(len: usize) -> usize {
    const PAGE_FLOATS: usize = 1024;
    len.next_multiple_of(PAGE_FLOATS) + super::pool::LINE_FLOATS
}

/// Rows of `B^T d` for `B^T` = [1 0 -1 0], [0 1 1 0], [0 -1 1 0], [0 1 0 -1]. A plain loop,
/// not `array::from_fn` closures: LLVM once left such a closure out of line here (a call per
/// vector), which made the fusion and head phases 5-10 % slower after an unrelated change.
#[target_feature(enable = "avx512f")]
#[inline]
fn transform_rows(d: &[[__m512; 4]; 4]) -> [[__m512; 4]; 4] {
    let mut t = [[_mm512_setzero_ps(); 4]; 4];
    for j in 0..4 {
        t[0][j] = _mm512_sub_ps(d[0][j], d[2][j]);
        t[1][j] = _mm512_add_ps(d[1][j], d[2][j]);
        t[2][j] = _mm512_sub_ps(d[2][j], d[1][j]);
        t[3][j] = _mm512_sub_ps(d[1][j], d[3][j]);
    }
    t
}

/// One row of `(B^T d) B`: the same combination along the columns.
#[target_feature(enable = "avx512f")]
#[inline]
fn transform_row(t: &[__m512; 4]) -> [__m512; 4] {
    [
        _mm512_sub_ps(t[0], t[2]),
        _mm512_add_ps(t[1], t[2]),
        _mm512_sub_ps(t[2], t[1]),
        _mm512_sub_ps(t[1], t[3]),
    ]
}
