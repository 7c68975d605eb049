//! The primitive ops of the network (spec section 5) on contiguous f32 buffers.

pub(crate) mod attention;
pub(crate) mod conv;
pub(crate) mod gemm;
pub(crate) mod math;
pub(crate) mod norm;
mod pool;
mod resize;
mod scratch;
#[cfg(test)]
pub(crate) mod testutil;
#[cfg(target_arch = "x86_64")]
mod winograd;

pub(crate) use pool::Buf;
pub use resize::upsample_bilinear_align_corners;
pub(crate) use resize::{bicubic_pos_embed, upsample_planes};

use gemm::MatRef;
use rayon::prelude::*;

/// Output pointer shared by parallel tasks that each write a disjoint part of one buffer.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut(pub *mut f32);
// SAFETY: only used to hand disjoint parts of an output to parallel tasks; every user
// states why its parts are disjoint.
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// The pointer (a method, so closures capture the whole `Sync` wrapper).
    pub fn get(self) -> *mut f32 {
        self.0
    }
}

/// A channel-first feature map `[c, h, w]`, row-major.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Planes {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub data: Buf,
}

impl Planes {
    /// Wraps `data`, which must hold `c * h * w` values.
    pub fn new(c: usize, h: usize, w: usize, data: impl Into<Buf>) -> Planes {
        let data = data.into();
        assert_eq!(data.len(), c * h * w, "planes size");
        Planes { c, h, w, data }
    }

    /// The stage shape `[1, c, h, w]`.
    pub fn stage_shape(&self) -> [usize; 4] {
        [1, self.c, self.h, self.w]
    }
}

/// What a [`Linear`] does with `x W^T + b`.
#[derive(Clone, Copy)]
pub(crate) enum Epilogue {
    /// Store it.
    Store,
    /// Store GELU of it.
    Gelu,
    /// Add it to the output (a residual; with [`Linear::with_layer_scale`], LayerScale's).
    Add,
}

/// Most rows per parallel task of a [`Linear`] (a multiple of the micro-tile height).
const ROW_BLOCK: usize = 16 * gemm::MR;

/// Runs `f(r0, r1)` in parallel on row ranges of `rows` rows: whole micro-panels, at most
/// [`ROW_BLOCK`] rows each, in a number of ranges that is a multiple of the pool's threads,
/// so that every thread gets the same rows (1814 tokens are 19 blocks of 96 rows, 10 and 9
/// on 2 threads; as 20 blocks of about 91 rows they split evenly). The grouping of rows
/// does not change any row's arithmetic.
fn for_each_row_range(rows: usize, f: impl Fn(usize, usize) + Sync) {
    if rows == 0 {
        return;
    }
    let panels = rows.div_ceil(gemm::MR);
    let threads = rayon::current_num_threads();
    let blocks = (panels.div_ceil(ROW_BLOCK / gemm::MR).div_ceil(threads) * threads).min(panels);
    (0..blocks).into_par_iter().for_each(|b| {
        let r0 = b * panels / blocks * gemm::MR;
        let r1 = ((b + 1) * panels / blocks * gemm::MR).min(rows);
        f(r0, r1);
    });
}

/// [`for_each_row_range`] handing `f(first_row, block)` the block's rows of `out` (rows of
/// `width`).
fn for_each_row_block(out: &mut [f32], width: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    let rows = out.len() / width;
    assert_eq!(rows * width, out.len(), "whole rows");
    let dst = SharedOut(out.as_mut_ptr());
    for_each_row_range(rows, |r0, r1| {
        // SAFETY: the ranges [r0, r1) partition 0..rows, so every task gets a disjoint part
        // of `out`, which outlives the parallel loop.
        let block =
            unsafe { std::slice::from_raw_parts_mut(dst.get().add(r0 * width), (r1 - r0) * width) };
        f(r0, block);
    });
}

/// A linear layer `y = x W^T + b`; `W` (`[out, in]` in the checkpoint) is packed at load.
pub(crate) struct Linear {
    weight: Buf,
    bias: Vec<f32>,
    k: usize,
}

impl Linear {
    /// Packs the checkpoint weight `[out, in]` (`out = bias.len()`).
    pub fn new(weight: &[f32], bias: Vec<f32>) -> Linear {
        let n = bias.len();
        let k = weight.len() / n;
        // A Buf: packed B is the operand the kernel loads in full vectors, so it starts on a
        // line; pack_b writes every value, padding included.
        let mut packed = Buf::overwritten(gemm::packed_b_len(k, n));
        gemm::pack_b(MatRef::transposed(weight, k), k, n, &mut packed);
        Linear {
            weight: packed,
            bias,
            k,
        }
    }

    /// The layer `gamma (.) (x W^T + b)` (LayerScale, `gamma` per output), folded into the
    /// weights and bias at load as `x (gamma (.) W)^T + gamma (.) b`: the residual add then
    /// needs no product buffer and no pass of its own ([`Epilogue::Add`]). The same
    /// products, rounded once more each (the vits depth moved by 1e-7, tolerance 7e-5).
    pub fn with_layer_scale(weight: &[f32], bias: &[f32], gamma: &[f32]) -> Linear {
        let k = weight.len() / gamma.len();
        let weight: Vec<f32> = weight
            .chunks_exact(k)
            .zip(gamma)
            .flat_map(|(row, &g)| row.iter().map(move |&w| g * w))
            .collect();
        let bias = bias.iter().zip(gamma).map(|(&b, &g)| g * b).collect();
        Linear::new(&weight, bias)
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.bias.len()
    }

    /// `x[rows, in] W^T + b`, handled per `epilogue`, into `out[rows, out]`; parallel over
    /// row blocks, each finished (bias, product, epilogue) while in cache.
    pub fn forward(&self, x: &[f32], out: &mut [f32], epilogue: Epilogue) {
        let n = self.out_dim();
        assert_eq!(out.len(), x.len() / self.k * n, "linear output size");
        for_each_row_block(out, n, |r0, out| {
            let m = out.len() / n;
            let x = &x[r0 * self.k..][..m * self.k];
            scratch::with_scratch(self.block_scratch(m), 0, |s, _| {
                self.block(x, out, epilogue, s)
            });
        });
    }

    /// `x[rows, in] W^T + b` with its output columns split into matrices of `part` columns:
    /// `out` is `[out / part][rows][part]`, column `j part + c` of row `r` at
    /// `(j rows + r) part + c`. The attention reads each head's q, k and v in this layout
    /// as contiguous matrices. When a part is whole weight panels (a head of 64 = the
    /// micro-tile width), each part's product is written into its matrix directly (row
    /// stride `part`); otherwise each row block is rearranged while it is in cache.
    pub fn forward_parts(&self, x: &[f32], out: &mut [f32], part: usize) {
        let n = self.out_dim();
        let rows = x.len() / self.k;
        assert!(
            part > 0 && n.is_multiple_of(part) && out.len() == rows * n,
            "linear parts output size"
        );
        let dst = SharedOut(out.as_mut_ptr());
        // Rows [r0, r0 + m) of part matrix j: `m part` values inside `out` (checked above).
        let part_rows = |j: usize, r0: usize, m: usize| {
            // SAFETY: each caller asks for rows of its own task only, disjoint from every
            // other task's; `out` outlives the parallel loop.
            unsafe {
                std::slice::from_raw_parts_mut(dst.get().add((j * rows + r0) * part), m * part)
            }
        };
        for_each_row_range(rows, |r0, r1| {
            let m = r1 - r0;
            let x = &x[r0 * self.k..][..m * self.k];
            if part.is_multiple_of(gemm::NR) {
                scratch::with_scratch(self.block_scratch(m), 0, |s, _| {
                    let packed = self.pack_rows(x, s);
                    for j in 0..n / part {
                        let out = part_rows(j, r0, m);
                        self.product(packed, j * part, part, out, Epilogue::Store);
                    }
                });
                return;
            }
            scratch::with_scratch(m * n, self.block_scratch(m), |product, s| {
                self.block(x, product, Epilogue::Store, s);
                for (r, row) in product.chunks_exact(n).enumerate() {
                    for (j, values) in row.chunks_exact(part).enumerate() {
                        part_rows(j, r0 + r, 1).copy_from_slice(values);
                    }
                }
            });
        });
    }

    /// Scratch floats [`Linear::block`] needs for `m` rows.
    fn block_scratch(&self, m: usize) -> usize {
        gemm::packed_a_len(m, self.k)
    }

    /// One row block: `x[m, in]` to `out[m, out]` per `epilogue`, in `scratch`.
    fn block(&self, x: &[f32], out: &mut [f32], epilogue: Epilogue, scratch: &mut [f32]) {
        let packed = self.pack_rows(x, scratch);
        self.product(packed, 0, self.out_dim(), out, epilogue);
    }

    /// Packs the row block `x[m, in]` as the left operand, into the front of `scratch`.
    fn pack_rows<'s>(&self, x: &[f32], scratch: &'s mut [f32]) -> &'s [f32] {
        let m = x.len() / self.k;
        let packed = &mut scratch[..gemm::packed_a_len(m, self.k)];
        gemm::pack_a(MatRef::rows(x, self.k), m, self.k, packed);
        packed
    }

    /// Output columns `c0 .. c0 + w` of a packed row block per `epilogue`, into `out`
    /// (`[m, w]`); `c0` starts a weight panel.
    fn product(&self, packed: &[f32], c0: usize, w: usize, out: &mut [f32], epilogue: Epilogue) {
        let bias = Some(&self.bias[c0..c0 + w]);
        let add = matches!(epilogue, Epilogue::Add);
        // Panel c0 / NR of the packed weight starts at (c0 / NR) k NR = c0 k.
        let weight = &self.weight[c0 * self.k..];
        gemm::gemm_packed_bias(out.len() / w, w, self.k, packed, weight, bias, out, w, add);
        if let Epilogue::Gelu = epilogue {
            math::gelu_inplace(out);
        }
    }
}

/// The transformer MLP with its residual, `z += fc2(GELU(fc1(x)))` (`fc2` carrying the
/// LayerScale, see [`Linear::with_layer_scale`]),
/// fused per row block: the block's hidden activations (`ROW_BLOCK x 4 D`) go from fc1 to
/// fc2 through L2 instead of a `T x 4 D` buffer written to and read back from memory. The
/// same row blocks and operations as two [`Linear::forward`] calls, so bit-identical.
pub(crate) fn mlp_residual(fc1: &Linear, fc2: &Linear, x: &[f32], z: &mut [f32]) {
    let (d, hidden) = (fc1.k, fc1.out_dim());
    assert!(
        fc2.k == hidden && fc2.out_dim() == d && x.len() == z.len(),
        "MLP shapes"
    );
    for_each_row_block(z, d, |r0, z| {
        let m = z.len() / d;
        let x = &x[r0 * d..][..m * d];
        let work = fc1.block_scratch(m).max(fc2.block_scratch(m));
        scratch::with_scratch(m * hidden, work, |h, s| {
            fc1.block(x, h, Epilogue::Gelu, s);
            fc2.block(h, z, Epilogue::Add, s);
        });
    });
}

#[cfg(test)]
mod tests {
    use super::testutil::{assert_close, random};
    use super::*;

    #[test]
    fn fused_mlp_is_bit_identical_to_two_linears() {
        // Rows spanning several row blocks and a partial one.
        let (rows, d, hidden) = (2 * ROW_BLOCK + 17, 24, 40);
        let x = random(rows * d, 31);
        let fc1 = Linear::new(&random(hidden * d, 32), random(hidden, 33));
        let fc2 = Linear::new(&random(d * hidden, 34), random(d, 35));
        let z0 = random(rows * d, 37);
        let mut h = vec![0.0; rows * hidden];
        fc1.forward(&x, &mut h, Epilogue::Gelu);
        let mut want = z0.clone();
        fc2.forward(&h, &mut want, Epilogue::Add);
        let mut got = z0;
        mlp_residual(&fc1, &fc2, &x, &mut got);
        assert!(got
            .iter()
            .zip(&want)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn row_blocks_split_evenly_over_threads() {
        for &(rows, threads) in &[(1814, 2), (1814, 1), (1814, 3), (5, 2), (97, 4), (1, 1)] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let seen = std::sync::Mutex::new(Vec::new());
            let mut out = vec![0.0f32; rows * 3];
            pool.install(|| {
                for_each_row_block(&mut out, 3, |r0, block| {
                    block.fill(1.0);
                    seen.lock().unwrap().push((r0, block.len() / 3));
                })
            });
            let mut seen = seen.into_inner().unwrap();
            seen.sort();
            let panels = rows.div_ceil(gemm::MR);
            let expect_blocks = (panels.div_ceil(16).div_ceil(threads) * threads).min(panels);
            assert_eq!(
                seen.len(),
                expect_blocks,
                "{rows} rows on {threads} threads"
            );
            let mut next = 0;
            for &(r0, m) in &seen {
                assert!(r0 == next && r0 % gemm::MR == 0 && m > 0 && m <= ROW_BLOCK);
                next = r0 + m;
            }
            assert_eq!(next, rows, "blocks cover every row");
            assert!(out.iter().all(|&v| v == 1.0));
        }
        // Any thread count gives the same bits.
        let (rows, k, n) = (300, 9, 20);
        let x = random(rows * k, 41);
        let lin = Linear::new(&random(n * k, 42), random(n, 43));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut out = vec![0.0; rows * n];
            pool.install(|| lin.forward(&x, &mut out, Epilogue::Gelu));
            out
        };
        let one = run(1);
        assert!([2, 3].iter().all(|&t| run(t)
            .iter()
            .zip(&one)
            .all(|(a, b)| a.to_bits() == b.to_bits())));
    }

    #[test]
    fn linear_parts_rearrange_the_plain_output() {
        // Parts narrower than a weight panel (rearranged) and of whole panels (direct).
        for (n, part) in [
            (12, 4),
            (3 * gemm::NR, gemm::NR),
            (4 * gemm::NR, 2 * gemm::NR),
        ] {
            linear_parts_case(n, part);
        }
    }

    fn linear_parts_case(n: usize, part: usize) {
        let (rows, k) = (2 * ROW_BLOCK + 5, 9);
        let x = random(rows * k, 51);
        let lin = Linear::new(&random(n * k, 52), random(n, 53));
        let mut plain = vec![0.0; rows * n];
        lin.forward(&x, &mut plain, Epilogue::Store);
        let mut parts = vec![f32::NAN; rows * n];
        lin.forward_parts(&x, &mut parts, part);
        for r in 0..rows {
            for c in 0..n {
                let (j, e) = (c / part, c % part);
                assert_eq!(
                    parts[(j * rows + r) * part + e].to_bits(),
                    plain[r * n + c].to_bits(),
                    "row {r} column {c}"
                );
            }
        }
    }

    #[test]
    fn linear_matches_naive_with_every_epilogue() {
        let (rows, k, n) = (200, 7, 69);
        let x = random(rows * k, 11);
        let (weight, bias) = (random(n * k, 12), random(n, 13));
        let lin = Linear::new(&weight, bias.clone());
        let mut expected = vec![0.0; rows * n];
        for r in 0..rows {
            for o in 0..n {
                let dot: f64 = (0..k)
                    .map(|i| x[r * k + i] as f64 * weight[o * k + i] as f64)
                    .sum();
                expected[r * n + o] = (dot + bias[o] as f64) as f32;
            }
        }
        let mut out = vec![0.0; rows * n];
        lin.forward(&x, &mut out, Epilogue::Store);
        assert_close(&out, &expected, 1e-6, "linear");
        lin.forward(&x, &mut out, Epilogue::Gelu);
        let gelu: Vec<f32> = expected.iter().map(|&v| math::gelu(v)).collect();
        assert_close(&out, &gelu, 1e-6, "linear + gelu");
        let mut acc = vec![0.5; rows * n];
        lin.forward(&x, &mut acc, Epilogue::Add);
        let residual: Vec<f32> = expected.iter().map(|&v| 0.5 + v).collect();
        assert_close(&acc, &residual, 1e-6, "linear + residual");
        let gamma = random(n, 14);
        let scaled_lin = Linear::with_layer_scale(&weight, &bias, &gamma);
        let mut acc = vec![0.5; rows * n];
        scaled_lin.forward(&x, &mut acc, Epilogue::Add);
        let scaled: Vec<f32> = expected
            .iter()
            .enumerate()
            .map(|(i, &v)| 0.5 + gamma[i % n] * v)
            .collect();
        assert_close(&acc, &scaled, 1e-6, "linear + layerscale residual");
    }
}
