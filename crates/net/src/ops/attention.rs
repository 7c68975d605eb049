//! Multi-head self-attention without a mask (spec 4.5), fused per query block: for every
//! head, scores against one key block at a time with an online softmax, so no `T x T`
//! matrix exists.

use rayon::prelude::*;

use super::gemm::{matmul, MatRef};
use super::math::exp;

/// Queries per task: the unit of parallel work.
const QUERY_BLOCK: usize = 64;
/// Keys per score tile: `QUERY_BLOCK x KEY_BLOCK` scores stay in L2.
const KEY_BLOCK: usize = 512;

/// `qkv`: `[t, 3 d]` (q, k, v column blocks, head `h` owning columns `h d_h..`);
/// `out`: `[t, d]`, heads concatenated. Parallel over query blocks.
pub(crate) fn attention(qkv: &[f32], t: usize, d: usize, heads: usize, out: &mut [f32]) {
    attention_blocked(qkv, t, d, heads, out, QUERY_BLOCK, KEY_BLOCK);
}

/// Per-task scratch, reused across the heads and key blocks of a task.
struct Scratch {
    q: Vec<f32>,
    scores: Vec<f32>,
    acc: Vec<f32>,
    max: Vec<f32>,
    sum: Vec<f32>,
}

fn attention_blocked(
    qkv: &[f32],
    t: usize,
    d: usize,
    heads: usize,
    out: &mut [f32],
    bq: usize,
    bk: usize,
) {
    assert_eq!(qkv.len(), t * 3 * d, "qkv size");
    assert_eq!(out.len(), t * d, "attention output size");
    assert_eq!(d % heads, 0, "heads divide width");
    let dh = d / heads;
    let scale = (dh as f32).powf(-0.5);
    let row = 3 * d;
    out.par_chunks_mut(bq * d).enumerate().for_each_init(
        || Scratch {
            q: vec![0.0; bq * dh],
            scores: vec![0.0; bq * bk],
            acc: vec![0.0; bq * dh],
            max: vec![0.0; bq],
            sum: vec![0.0; bq],
        },
        |s, (block, out)| {
            let q0 = block * bq;
            let nq = out.len() / d;
            for h in 0..heads {
                // The scale is applied to q before the product, as the reference does.
                for i in 0..nq {
                    let src = &qkv[(q0 + i) * row + h * dh..][..dh];
                    s.q[i * dh..(i + 1) * dh]
                        .iter_mut()
                        .zip(src)
                        .for_each(|(q, &v)| *q = v * scale);
                }
                s.max[..nq].fill(f32::NEG_INFINITY);
                s.sum[..nq].fill(0.0);
                s.acc[..nq * dh].fill(0.0);
                for k0 in (0..t).step_by(bk) {
                    let nk = bk.min(t - k0);
                    let keys = MatRef {
                        data: &qkv[k0 * row + d + h * dh..],
                        rs: 1,
                        cs: row,
                    };
                    matmul(
                        nq,
                        nk,
                        dh,
                        MatRef::rows(&s.q, dh),
                        keys,
                        &mut s.scores,
                        nk,
                        false,
                        false,
                    );
                    for i in 0..nq {
                        let scores = &mut s.scores[i * nk..(i + 1) * nk];
                        let block_max = scores.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                        let new_max = s.max[i].max(block_max);
                        let rescale = exp(s.max[i] - new_max);
                        s.max[i] = new_max;
                        let mut total = 0.0;
                        for v in scores.iter_mut() {
                            *v = exp(*v - new_max);
                            total += *v;
                        }
                        s.sum[i] = s.sum[i] * rescale + total;
                        s.acc[i * dh..(i + 1) * dh]
                            .iter_mut()
                            .for_each(|a| *a *= rescale);
                    }
                    let values = MatRef {
                        data: &qkv[k0 * row + 2 * d + h * dh..],
                        rs: row,
                        cs: 1,
                    };
                    matmul(
                        nq,
                        dh,
                        nk,
                        MatRef::rows(&s.scores, nk),
                        values,
                        &mut s.acc,
                        dh,
                        true,
                        false,
                    );
                }
                for i in 0..nq {
                    let inv = 1.0 / s.sum[i];
                    let dst = &mut out[i * d + h * dh..][..dh];
                    dst.iter_mut()
                        .zip(&s.acc[i * dh..])
                        .for_each(|(o, &a)| *o = a * inv);
                }
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    /// Plain attention in f64: full score matrix, max-subtracted softmax per row.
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
        // Odd sizes; small blocks so that queries and keys span several (partial) blocks.
        for &(t, d, heads, bq, bk) in &[(37, 15, 3, 8, 10), (5, 8, 2, 64, 512), (70, 12, 1, 16, 7)]
        {
            // Peaked scores exercise the running-max rescaling.
            let qkv: Vec<f32> = random(t * 3 * d, t as u64)
                .iter()
                .map(|v| v * 4.0)
                .collect();
            let mut out = vec![0.0; t * d];
            attention_blocked(&qkv, t, d, heads, &mut out, bq, bk);
            assert_close(
                &out,
                &naive(&qkv, t, d, heads),
                2e-6,
                &format!("attention t={t}"),
            );
        }
    }

    #[test]
    fn default_blocks_match_naive() {
        let (t, d, heads) = (600, 8, 2);
        let qkv = random(t * 3 * d, 99);
        let mut out = vec![0.0; t * d];
        attention(&qkv, t, d, heads, &mut out);
        assert_close(
            &out,
            &naive(&qkv, t, d, heads),
            2e-6,
            "attention default blocks",
        );
    }
}
