//! Multi-head self-attention without a mask (spec 4.5), fused per head and query block with
//! an online softmax, so no `T x T` matrix exists.
//!
//! Everything is computed transposed: for a block of [`NR`] queries, the score tile is
//! `S^T = K Q^T` (`keys x queries`), which is at once the natural GEMM output and the packed
//! right operand of `O^T += V^T P^T`, and the softmax statistics run along rows, 16 queries
//! per vector. K and V^T of each head are packed once per call and shared by all blocks.
//! The first key block sets each query's maximum exactly; later blocks raise their scores
//! against it inside the micro-kernel's epilogue and rescale nothing, unless a score lies
//! more than [`LAZY_MAX`] above it (lazy rescaling: the maximum only has to keep the terms
//! in range, and any reference cancels in the normalisation).

use rayon::prelude::*;

use super::gemm::{gemm_packed, pack_a, packed_a_len, MatRef, MR, NR};
#[cfg(target_arch = "x86_64")]
use super::gemm::{tile_product, KC};
use super::math::exp2;
use super::scratch::with_scratch;
use super::{Buf, SharedOut};

/// Keys per score tile (whole A panels): `KEY_BLOCK x NR` scores stay in L2.
const KEY_BLOCK: usize = 85 * MR;

/// `qkv`: q, k and v of every head as contiguous `[t, d_h]` matrices, `[3][heads][t][d_h]`
/// (what [`super::Linear::forward_parts`] writes with parts of `d_h`: read from a `[t, 3 d]`
/// matrix, a head's values are `3 d` floats apart, a stride no hardware prefetcher follows,
/// and packing and query loads waited on every line: splitting it first already took the
/// attention phase from 674 to 653 ms on 1 thread, 343 to 327 on 2); `out`: `[t, d]`, heads concatenated. Parallel over heads
/// (packing) and query blocks.
pub(crate) fn attention(qkv: &[f32], t: usize, d: usize, heads: usize, out: &mut [f32]) {
    attention_blocked(qkv, t, d, heads, out, KEY_BLOCK);
}

fn attention_blocked(qkv: &[f32], t: usize, d: usize, heads: usize, out: &mut [f32], bk: usize) {
    assert_eq!(qkv.len(), t * 3 * d, "qkv size");
    assert_eq!(out.len(), t * d, "attention output size");
    assert!(
        d.is_multiple_of(heads) && bk.is_multiple_of(MR),
        "heads divide width; key block of whole panels"
    );
    let dh = d / heads;
    let at = |part: usize, h: usize, i: usize| ((part * heads + h) * t + i) * dh;
    // Per head and key block: K (`nk x dh`) then V^T (`dh x nk`), as packed left operands.
    let half = |k0: usize| packed_a_len(bk.min(t - k0), dh).max(packed_a_len(dh, bk.min(t - k0)));
    let head_len: usize = (0..t).step_by(bk).map(|k0| 2 * half(k0)).sum();
    let mut packed = Buf::overwritten(heads * head_len);
    packed
        .par_chunks_mut(head_len)
        .enumerate()
        .for_each(|(h, mut buf)| {
            for k0 in (0..t).step_by(bk) {
                let nk = bk.min(t - k0);
                let (block, rest) = buf.split_at_mut(2 * half(k0));
                let (k, vt) = block.split_at_mut(half(k0));
                pack_a(
                    MatRef {
                        data: &qkv[at(1, h, k0)..],
                        rs: dh,
                        cs: 1,
                    },
                    nk,
                    dh,
                    k,
                );
                pack_a(
                    MatRef {
                        data: &qkv[at(2, h, k0)..],
                        rs: 1,
                        cs: dh,
                    },
                    dh,
                    nk,
                    vt,
                );
                buf = rest;
            }
        });
    // Scores in base 2: softmax(s) = 2^(s log2 e - max) / sum, and 2^x costs a third
    // fewer instructions than e^x.
    let scale = (dh as f32).powf(-0.5) * std::f32::consts::LOG2_E;
    let q_len = dh * NR;
    // One task per head and query block, head by head: 2 threads balance to within one
    // task of 174 (instead of one of 29 blocks), and one head's packed K and V^T (about
    // 1 MB at 1814 tokens) stay in L2 while its query blocks pass over them.
    let blocks = t.div_ceil(NR);
    let dst = SharedOut(out.as_mut_ptr());
    (0..heads * blocks).into_par_iter().for_each(|task| {
        let (h, q0) = (task / blocks, task % blocks * NR);
        let nq = NR.min(t - q0);
        with_scratch(q_len + bk * NR + dh * NR + 3 * NR, 0, |s, _| {
            let (q, s) = s.split_at_mut(q_len);
            let (scores, s) = s.split_at_mut(bk * NR);
            let (acc, s) = s.split_at_mut(dh * NR);
            let (max, s) = s.split_at_mut(NR);
            let (sum, rescale) = s.split_at_mut(NR);
            let mut head = &packed[h * head_len..][..head_len];
            // The scale is applied to q before the product, as the reference does (with
            // log2 e folded in).
            query_panel(&qkv[at(0, h, q0)..][..nq * dh], dh, scale, q);
            max.fill(f32::NEG_INFINITY);
            sum.fill(0.0);
            acc.fill(0.0);
            for k0 in (0..t).step_by(bk) {
                let nk = bk.min(t - k0);
                let (block, rest) = head.split_at(2 * half(k0));
                head = rest;
                let (k, vt) = block.split_at(half(k0));
                let tile = &mut scores[..nk * NR];
                // After the first block, the scores' powers are taken against the maxima so
                // far while the products are in registers; a block with a score more than
                // LAZY_MAX above them goes the exact way instead.
                if k0 > 0 && lazy_scores(k, q, dh, nk, tile, max, rescale) {
                    sum.iter_mut()
                        .zip(rescale.iter())
                        .for_each(|(s, &b)| *s += b);
                } else {
                    // S^T = K Q^T, then the online softmax down its columns.
                    gemm_packed(nk, NR, dh, k, q, tile, NR, false);
                    online_softmax(tile, max, sum, rescale);
                    scale_columns(acc, rescale);
                }
                // O^T += V^T P^T: the probability tile is already a packed right operand.
                gemm_packed(dh, NR, nk, vt, tile, acc, NR, true);
            }
            // SAFETY: task (h, q0) writes columns [h dh, (h + 1) dh) of rows [q0, q0 + nq)
            // of `out` (`t x d`, checked above), disjoint from every other task's; `out`
            // outlives the parallel loop.
            unsafe { normalized_rows(acc, &sum[..nq], dh, dst.get().add(q0 * d + h * dh), d) };
        });
    });
}

/// Q^T of a query block as the packed right operand: `q[e NR + c] = scale x[c dh + e]` for
/// the `x.len() / dh` queries of `x` (rows of `dh`), 0 in the columns after them.
fn query_panel(x: &[f32], dh: usize, scale: f32, q: &mut [f32]) {
    let nq = x.len() / dh;
    assert!(nq <= NR && q.len() == dh * NR, "query panel sizes");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is present; the sizes are checked above.
        return unsafe { query_panel_avx512(x, dh, scale, q) };
    }
    query_panel_portable(x, dh, scale, q)
}

/// [`query_panel`] in plain Rust.
fn query_panel_portable(x: &[f32], dh: usize, scale: f32, q: &mut [f32]) {
    let nq = x.len() / dh;
    for c in 0..NR {
        let steps = q.chunks_exact_mut(NR);
        if c < nq {
            let src = &x[c * dh..][..dh];
            steps.zip(src).for_each(|(step, &v)| step[c] = v * scale);
        } else {
            steps.for_each(|step| step[c] = 0.0);
        }
    }
}

/// [`query_panel`] 16 columns at a time, each a gather of one value from 16 query rows
/// (the scalar transpose's strided stores were half of the attention's own work outside
/// the micro-kernels).
///
/// # Safety
/// AVX-512F must be present; the sizes as checked by [`query_panel`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn query_panel_avx512(x: &[f32], dh: usize, scale: f32, q: &mut [f32]) {
    use std::arch::x86_64::*;
    let nq = x.len() / dh;
    let rows = lane_offsets(dh);
    let scale = _mm512_set1_ps(scale);
    for c0 in (0..NR).step_by(16) {
        let valid = nq.saturating_sub(c0).min(16);
        let mask = ((1u32 << valid) - 1) as __mmask16;
        // Masked-off lanes are not read, so the base may lie past `x` (wrapping keeps
        // forming it defined).
        let base = x.as_ptr().wrapping_add(c0 * dh);
        for e in 0..dh {
            let v = _mm512_mask_i32gather_ps::<4>(
                _mm512_setzero_ps(),
                mask,
                rows,
                base.wrapping_add(e),
            );
            _mm512_storeu_ps(q.as_mut_ptr().add(e * NR + c0), _mm512_mul_ps(v, scale));
        }
    }
}

/// Gather offsets `lane * stride` (in floats) for the 16 lanes: one value from each of 16
/// rows `stride` apart.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn lane_offsets(stride: usize) -> std::arch::x86_64::__m512i {
    use std::arch::x86_64::*;
    let lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    _mm512_mullo_epi32(lanes, _mm512_set1_epi32(stride as i32))
}

/// The finished output rows of a query block: `out[qi ld + e] = acc[e NR + qi] (1 / sum[qi])`
/// for `qi < sum.len()`, `e < dh` (`acc` is O^T, `dh x NR`).
///
/// # Safety
/// `out + qi ld + e` must be valid for writes for those `qi`, `e`, and not accessed by anyone
/// else during the call.
unsafe fn normalized_rows(acc: &[f32], sum: &[f32], dh: usize, out: *mut f32, ld: usize) {
    assert!(sum.len() <= NR && acc.len() >= dh * NR, "output sizes");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is present; the rest is the caller's.
        return normalized_rows_avx512(acc, sum, dh, out, ld);
    }
    normalized_rows_portable(acc, sum, dh, out, ld)
}

/// [`normalized_rows`] in plain Rust.
///
/// # Safety
/// As [`normalized_rows`].
unsafe fn normalized_rows_portable(acc: &[f32], sum: &[f32], dh: usize, out: *mut f32, ld: usize) {
    for (qi, &s) in sum.iter().enumerate() {
        let inv = 1.0 / s;
        let dst = std::slice::from_raw_parts_mut(out.add(qi * ld), dh);
        for (e, o) in dst.iter_mut().enumerate() {
            *o = acc[e * NR + qi] * inv;
        }
    }
}

/// [`normalized_rows`] 16 values of a row at a time, gathered from 16 rows of O^T.
///
/// # Safety
/// AVX-512F must be present; as [`normalized_rows`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn normalized_rows_avx512(acc: &[f32], sum: &[f32], dh: usize, out: *mut f32, ld: usize) {
    use std::arch::x86_64::*;
    let rows = lane_offsets(NR);
    for (qi, &s) in sum.iter().enumerate() {
        let inv = _mm512_set1_ps(1.0 / s);
        for e0 in (0..dh).step_by(16) {
            let mask = ((1u32 << (dh - e0).min(16)) - 1) as __mmask16;
            let src = acc.as_ptr().add(e0 * NR + qi);
            let v = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), mask, rows, src);
            _mm512_mask_storeu_ps(out.add(qi * ld + e0), mask, _mm512_mul_ps(v, inv));
        }
    }
}

/// How far (base 2) a score may lie above its query's maximum over earlier key blocks and
/// still be raised against that maximum: terms up to 2^16 and sums up to 2^16 t stay far
/// from f32's range, and a block only goes the exact way (a second product, the softmax
/// pass, the rescaling of the accumulator) when a query's maximum jumps by more.
const LAZY_MAX: f32 = 16.0;

/// `tile = 2^(K Q^T - max)` for the `nk` keys of a packed `K` (one depth block of `dh`)
/// against the running column maxima `max`, with the tile's column sums in `block_sum`,
/// fused per micro-tile: the products never leave registers before their power is taken.
/// False (and tile and sums unspecified) where the fused path does not exist (no AVX-512,
/// `dh` above one depth block) or when a score exceeds its maximum by more than
/// [`LAZY_MAX`]; `max` is left unchanged either way.
fn lazy_scores(
    k: &[f32],
    q: &[f32],
    dh: usize,
    nk: usize,
    tile: &mut [f32],
    max: &[f32],
    block_sum: &mut [f32],
) -> bool {
    assert!(
        k.len() >= packed_a_len(nk, dh)
            && q.len() >= dh * NR
            && tile.len() == nk * NR
            && [max.len(), block_sum.len()] == [NR; 2],
        "lazy score operands"
    );
    #[cfg(target_arch = "x86_64")]
    if dh <= KC && super::math::has_exp2_16() {
        // SAFETY: AVX-512F and DQ are present; the extents are checked above, and with `dh <= KC`
        // packed K holds its panels one after another, `dh MR` floats each.
        return unsafe { lazy_scores_avx512(k, q, dh, nk, tile, max, block_sum) };
    }
    false
}

/// [`lazy_scores`] on AVX-512, panel by panel (a kernel per panel height).
///
/// # Safety
/// AVX-512F and DQ must be present; the operands as checked by [`lazy_scores`], `dh <= KC`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn lazy_scores_avx512(
    k: &[f32],
    q: &[f32],
    dh: usize,
    nk: usize,
    tile: &mut [f32],
    max: &[f32],
    block_sum: &mut [f32],
) -> bool {
    use std::arch::x86_64::*;
    let reference: [__m512; NR / 16] =
        std::array::from_fn(|v| _mm512_loadu_ps(max.as_ptr().add(16 * v)));
    let mut sums = [_mm512_setzero_ps(); NR / 16];
    let mut highest = [_mm512_set1_ps(f32::NEG_INFINITY); NR / 16];
    for i in 0..nk.div_ceil(MR) {
        let (a, dst) = (
            k.as_ptr().add(i * dh * MR),
            tile.as_mut_ptr().add(i * MR * NR),
        );
        let args = (dh, a, q.as_ptr(), dst, &reference, &mut sums, &mut highest);
        match MR.min(nk - i * MR) {
            6 => powers_rows::<6>(args),
            5 => powers_rows::<5>(args),
            4 => powers_rows::<4>(args),
            3 => powers_rows::<3>(args),
            2 => powers_rows::<2>(args),
            _ => powers_rows::<1>(args),
        }
    }
    for (v, s) in sums.iter().enumerate() {
        _mm512_storeu_ps(block_sum.as_mut_ptr().add(16 * v), *s);
    }
    let limit = _mm512_set1_ps(LAZY_MAX);
    highest
        .iter()
        .all(|&h| _mm512_cmp_ps_mask::<_CMP_GT_OQ>(h, limit) == 0)
}

/// Arguments of [`powers_rows`]: depth, K panel, Q^T, tile rows, reference maxima, running
/// column sums, the columns' highest `s - max` so far (NaN ignored).
#[cfg(target_arch = "x86_64")]
type PowersArgs<'a> = (
    usize,
    *const f32,
    *const f32,
    *mut f32,
    &'a [std::arch::x86_64::__m512; NR / 16],
    &'a mut [std::arch::x86_64::__m512; NR / 16],
    &'a mut [std::arch::x86_64::__m512; NR / 16],
);

/// `R` rows of a score tile: the micro-tile product, then `2^(s - max)` stored and summed
/// row by row (the exact path's order of summation).
///
/// # Safety
/// AVX-512F and DQ must be present; the panel holds `dh MR` floats, Q^T `dh NR`, and `R` rows of
/// `NR` floats from the tile pointer are writable.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
unsafe fn powers_rows<const R: usize>((dh, a, b, dst, reference, sums, highest): PowersArgs) {
    use super::math::exp2_16;
    use std::arch::x86_64::*;
    let acc = tile_product::<R, false>(dh, a, b, std::ptr::null());
    for (r, row) in acc.iter().enumerate() {
        for (v, &s) in row.iter().enumerate() {
            let x = _mm512_sub_ps(s, reference[v]);
            // One max instead of a compare and a mask-or per vector (the check against
            // LAZY_MAX waits for the block's end); max's second operand wins over NaN.
            highest[v] = _mm512_max_ps(x, highest[v]);
            let e = exp2_16(x);
            _mm512_storeu_ps(dst.add(r * NR + 16 * v), e);
            sums[v] = _mm512_add_ps(sums[v], e);
        }
    }
}

super::math::multiversion! {
    /// Multiplies every row of an `rows x NR` tile by `factor` elementwise.
    fn scale_columns(tile: &mut [f32], factor: &[f32]) {
        for row in tile.chunks_exact_mut(NR) {
            row.iter_mut().zip(factor).for_each(|(v, &f)| *v *= f);
        }
    }
}

/// One key block of the online softmax on a `keys x NR` score tile: updates the running
/// column maxima and sums, replaces the (base-2) scores by `2^(s - max)` and leaves in `rescale`
/// the factor that earlier blocks' accumulators must be multiplied by.
fn online_softmax(tile: &mut [f32], max: &mut [f32], sum: &mut [f32], rescale: &mut [f32]) {
    assert!(
        tile.len().is_multiple_of(NR) && [max.len(), sum.len(), rescale.len()] == [NR; 3],
        "softmax tile of whole rows, statistics of one row"
    );
    #[cfg(target_arch = "x86_64")]
    if super::math::has_exp2_16() {
        // SAFETY: AVX-512F and DQ are present; the lengths are checked above.
        return unsafe { online_softmax_avx512(tile, max, sum, rescale) };
    }
    online_softmax_portable(tile, max, sum, rescale)
}

/// [`online_softmax`] in plain Rust, for CPUs without AVX-512.
fn online_softmax_portable(
    tile: &mut [f32],
    max: &mut [f32],
    sum: &mut [f32],
    rescale: &mut [f32],
) {
    let mut block_max = [f32::NEG_INFINITY; NR];
    for row in tile.chunks_exact(NR) {
        block_max
            .iter_mut()
            .zip(row)
            .for_each(|(m, &v)| *m = m.max(v));
    }
    for (((m, s), r), &b) in max
        .iter_mut()
        .zip(sum.iter_mut())
        .zip(rescale.iter_mut())
        .zip(&block_max)
    {
        let new_max = m.max(b);
        *r = exp2(*m - new_max);
        *s *= *r;
        *m = new_max;
    }
    let mut block_sum = [0.0f32; NR];
    for row in tile.chunks_exact_mut(NR) {
        for ((v, &m), s) in row.iter_mut().zip(max.iter()).zip(block_sum.iter_mut()) {
            *v = exp2(*v - m);
            *s += *v;
        }
    }
    sum.iter_mut().zip(&block_sum).for_each(|(s, &b)| *s += b);
}

/// [`online_softmax`] with the tile's 4 vectors of a row and the statistics in registers:
/// one pass for the maxima, one for `2^x` and the sums, both row by row (the same order of
/// summation as the portable version).
///
/// # Safety
/// AVX-512F and DQ must be present; `tile` holds whole rows of `NR`, the statistics `NR` each.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn online_softmax_avx512(
    tile: &mut [f32],
    max: &mut [f32],
    sum: &mut [f32],
    rescale: &mut [f32],
) {
    use super::math::exp2_16;
    use std::arch::x86_64::*;
    const V: usize = NR / 16;
    let lanes = |q: usize| q * 16;
    let mut block_max = [_mm512_set1_ps(f32::NEG_INFINITY); V];
    for row in tile.chunks_exact(NR) {
        for (q, m) in block_max.iter_mut().enumerate() {
            *m = _mm512_max_ps(*m, _mm512_loadu_ps(row.as_ptr().add(lanes(q))));
        }
    }
    let mut new_max = [_mm512_setzero_ps(); V];
    for (q, (m, b)) in new_max.iter_mut().zip(&block_max).enumerate() {
        let old = _mm512_loadu_ps(max.as_ptr().add(lanes(q)));
        *m = _mm512_max_ps(old, *b);
        let r = exp2_16(_mm512_sub_ps(old, *m));
        _mm512_storeu_ps(rescale.as_mut_ptr().add(lanes(q)), r);
        _mm512_storeu_ps(max.as_mut_ptr().add(lanes(q)), *m);
        let s = _mm512_loadu_ps(sum.as_ptr().add(lanes(q)));
        _mm512_storeu_ps(sum.as_mut_ptr().add(lanes(q)), _mm512_mul_ps(s, r));
    }
    let mut block_sum = [_mm512_setzero_ps(); V];
    for row in tile.chunks_exact_mut(NR) {
        for (q, (s, m)) in block_sum.iter_mut().zip(&new_max).enumerate() {
            let at = row.as_mut_ptr().add(lanes(q));
            let e = exp2_16(_mm512_sub_ps(_mm512_loadu_ps(at), *m));
            _mm512_storeu_ps(at, e);
            *s = _mm512_add_ps(*s, e);
        }
    }
    for (q, b) in block_sum.iter().enumerate() {
        let at = sum.as_mut_ptr().add(lanes(q));
        _mm512_storeu_ps(at, _mm512_add_ps(_mm512_loadu_ps(at), *b));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    /// `[t, 3 d]` rows to the `[3][heads][t][d_h]` layout the attention takes.
    fn parts(qkv: &[f32], t: usize, d: usize, heads: usize) -> Vec<f32> {
        let dh = d / heads;
        let mut out = vec![0.0; qkv.len()];
        for (i, row) in qkv.chunks_exact(3 * d).enumerate() {
            for (j, values) in row.chunks_exact(dh).enumerate() {
                out[(j * t + i) * dh..][..dh].copy_from_slice(values);
            }
        }
        out
    }

    /// Plain attention in f64 on `[t, 3 d]` rows: full score matrix, max-subtracted softmax
    /// per row.
    fn naive(qkv: &[f32], t: usize, d: usize, heads: usize) -> Vec<f32> {
        let dh = d / heads;
        let at = |r: usize, c: usize| qkv[r * 3 * d + c] as f64;
        let mut out = vec![0.0; t * d];
        for h in 0..heads {
            for i in 0..t {
                let scores: Vec<f64> = (0..t)
                    .map(|j| {
                        (0..dh)
                            .map(|e| at(i, h * dh + e) / (dh as f64).sqrt() * at(j, d + h * dh + e))
                            .sum()
                    })
                    .collect();
                let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let p: Vec<f64> = scores.iter().map(|s| (s - m).exp()).collect();
                let z: f64 = p.iter().sum();
                for e in 0..dh {
                    let v: f64 = (0..t).map(|j| p[j] * at(j, 2 * d + h * dh + e)).sum();
                    out[i * d + h * dh + e] = (v / z) as f32;
                }
            }
        }
        out
    }

    #[test]
    fn blocked_online_softmax_matches_naive() {
        // Odd sizes; small key blocks so that keys span several (partial) blocks, queries
        // several (partial) query blocks; a head width that is not a multiple of MR.
        for &(t, d, heads, bk) in &[
            (137, 15, 3, 12),
            (5, 8, 2, 510),
            (200, 12, 1, 126),
            (70, 260, 2, 6),
        ] {
            // Peaked scores (up to ~50) exercise the running-max rescaling.
            let spread = 4.0 * (8.0 / (d / heads) as f32).sqrt().min(1.0);
            let qkv: Vec<f32> = random(t * 3 * d, t as u64)
                .iter()
                .map(|v| v * spread)
                .collect();
            let mut out = vec![0.0; t * d];
            attention_blocked(&parts(&qkv, t, d, heads), t, d, heads, &mut out, bk);
            // Scores reach ~50 here, so exp carries ~50 ulp of relative error.
            assert_close(
                &out,
                &naive(&qkv, t, d, heads),
                5e-6,
                &format!("attention t={t}"),
            );
        }
    }

    #[test]
    fn softmax_paths_agree() {
        // Two key blocks of 7 rows, a first block from the initial state; peaked scores, and
        // scores spread so widely that most terms fall below the flush to exact zeros.
        for spread in [30.0, 400.0] {
            let scores: Vec<f32> = random(2 * 7 * NR, 21).iter().map(|v| spread * v).collect();
            type Softmax = fn(&mut [f32], &mut [f32], &mut [f32], &mut [f32]);
            let run = |f: Softmax| {
                let (mut max, mut sum, mut rescale) =
                    ([f32::NEG_INFINITY; NR], [0.0; NR], [0.0; NR]);
                let mut tile = scores.clone();
                let mut seen = Vec::new();
                for block in tile.chunks_exact_mut(7 * NR) {
                    f(block, &mut max, &mut sum, &mut rescale);
                    seen.extend_from_slice(&rescale);
                }
                seen.extend_from_slice(&sum);
                (tile, seen)
            };
            let (want_tile, want_stats) = run(online_softmax_portable);
            let (tile, stats) = run(online_softmax);
            assert_close(&tile, &want_tile, 3e-7, "softmax probabilities");
            assert_close(&stats, &want_stats, 3e-7, "softmax rescale and sums");
            // No subnormal probability reaches the AV product.
            assert!(tile
                .iter()
                .all(|p| *p == 0.0 || p.abs() >= f32::MIN_POSITIVE));
            if spread > 100.0 {
                assert!(tile.iter().filter(|&&p| p == 0.0).count() > tile.len() / 2);
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn lazy_scores_are_powers_against_the_given_maxima() {
        use super::super::gemm::{pack_b, packed_b_len};
        use super::super::math::exp2;
        // Two whole panels and a partial one; a depth that is not a multiple of anything.
        let (nk, dh) = (15, 5);
        let keys = random(nk * dh, 61);
        let queries = random(dh * NR, 62);
        let mut k = vec![0.0; packed_a_len(nk, dh)];
        pack_a(MatRef::rows(&keys, dh), nk, dh, &mut k);
        let mut q = vec![0.0; packed_b_len(dh, NR)];
        pack_b(MatRef::rows(&queries, NR), dh, NR, &mut q);
        let score = |r: usize, c: usize| -> f32 {
            (0..dh)
                .map(|e| keys[r * dh + e] as f64 * queries[e * NR + c] as f64)
                .sum::<f64>() as f32
        };
        // Maxima below and above the block's scores, so terms are both above and below 1.
        let max: Vec<f32> = (0..NR).map(|c| 0.25 * (c % 5) as f32 - 0.5).collect();
        let (mut tile, mut sums) = (vec![f32::NAN; nk * NR], vec![f32::NAN; NR]);
        let fused = lazy_scores(&k, &q, dh, nk, &mut tile, &max, &mut sums);
        if !std::arch::is_x86_feature_detected!("avx512f") {
            assert!(!fused, "no fused path without AVX-512");
            return;
        }
        assert!(fused, "scores within LAZY_MAX of the maxima");
        let want: Vec<f32> = (0..nk * NR)
            .map(|i| exp2(score(i / NR, i % NR) - max[i % NR]))
            .collect();
        assert_close(&tile, &want, 3e-7, "lazy powers");
        let want_sums: Vec<f32> = (0..NR)
            .map(|c| (0..nk).map(|r| want[r * NR + c]).sum())
            .collect();
        assert_close(&sums, &want_sums, 3e-7, "lazy sums");
        // One column whose maximum lies more than LAZY_MAX below one of its scores.
        let mut low = max.clone();
        low[37] = score(14, 37) - LAZY_MAX - 0.5;
        assert!(!lazy_scores(&k, &q, dh, nk, &mut tile, &low, &mut sums));
    }

    #[test]
    fn query_panels_and_output_rows_match_the_portable_transposes() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: no AVX-512F on this CPU");
            return;
        }
        // A partial query block and a head width that is not a multiple of 16.
        for (nq, dh) in [(37, 20), (NR, 64), (1, 3)] {
            let x = random(nq * dh, 91);
            let (mut want, mut got) = (vec![f32::NAN; dh * NR], vec![f32::NAN; dh * NR]);
            query_panel_portable(&x, dh, 0.37, &mut want);
            // SAFETY: AVX-512F is present; the sizes are those query_panel checks.
            unsafe { query_panel_avx512(&x, dh, 0.37, &mut got) };
            assert!(want
                .iter()
                .zip(&got)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            let (acc, sum) = (random(dh * NR, 92), random(nq, 93));
            let ld = dh + 3;
            let (mut want, mut got) = (vec![7.0f32; nq * ld], vec![7.0f32; nq * ld]);
            // SAFETY: nq rows of ld >= dh values; AVX-512F is present.
            unsafe {
                normalized_rows_portable(&acc, &sum, dh, want.as_mut_ptr(), ld);
                normalized_rows_avx512(&acc, &sum, dh, got.as_mut_ptr(), ld);
            }
            assert!(want
                .iter()
                .zip(&got)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(got
                .chunks_exact(ld)
                .all(|row| row[dh..].iter().all(|&v| v == 7.0)));
        }
    }

    #[test]
    fn jumping_maxima_match_naive() {
        // Keys of later blocks score ever higher along one direction the queries share: by
        // about 5 (base 2) per block, within LAZY_MAX (terms above 1), and by about 30, past
        // it (the exact path and its rescaling).
        let (t, d, heads, bk) = (45, 8, 1, 12);
        for jump in [10.0f32, 60.0] {
            let mut qkv = random(t * 3 * d, 71);
            for (i, row) in qkv.chunks_exact_mut(3 * d).enumerate() {
                row[0] = 1.0 + 0.1 * row[0];
                row[d] += (i / bk) as f32 * jump;
            }
            let mut out = vec![0.0; t * d];
            attention_blocked(&parts(&qkv, t, d, heads), t, d, heads, &mut out, bk);
            assert_close(
                &out,
                &naive(&qkv, t, d, heads),
                5e-6,
                &format!("attention with maxima jumping by {jump}"),
            );
        }
    }

    #[test]
    fn default_blocks_match_naive() {
        let (t, d, heads) = (600, 8, 2);
        let qkv = random(t * 3 * d, 99);
        let mut out = vec![0.0; t * d];
        attention(&parts(&qkv, t, d, heads), t, d, heads, &mut out);
        assert_close(
            &out,
            &naive(&qkv, t, d, heads),
            2e-6,
            "attention default blocks",
        );
    }
}
