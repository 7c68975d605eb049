//! f32 GEMM on packed operands with an AVX-512 6x64 micro-kernel (runtime-detected, with a
//! portable fallback). Weights are packed once at load; activations are packed per call
//! into thread-local scratch.
//!
//! Layouts: `A` (`m x k`) packed in panels of [`MR`] rows and depth blocks of `KC`, so that
//! the panels one pass streams are contiguous: block `p0` holds, panel after panel, `kc`
//! steps of `MR` values. `B` (`k x n`) packed in panels of [`NR`] columns,
//! `b[(panel k + p) NR + c]`. Both are zero padded to whole panels. `C` is row-major with
//! any row stride.

/// Rows of a micro-tile (A panel height).
pub(crate) const MR: usize = 6;
/// Columns of a micro-tile (B panel width, four AVX-512 vectors).
pub(crate) const NR: usize = 64;
/// Depth of one pass over a tile: a `KC x NR` B panel (32 KB) stays in L1 while the A
/// panels of a row block stream past it.
pub(crate) const KC: usize = 128;
/// A panels per row block: the block's `KC x 48` slice of A (24 KB) stays in L2 while
/// every B panel passes over it.
const MC_PANELS: usize = 8;

/// A read-only strided matrix view: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
pub struct MatRef<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major matrix with row length `cols`.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        MatRef {
            data,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major matrix with row length `cols`.
    pub fn transposed(data: &'a [f32], cols: usize) -> Self {
        MatRef {
            data,
            rs: 1,
            cs: cols,
        }
    }

    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }

    fn at(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.rs + c * self.cs]
    }
}

/// Length of a packed `A` of `m x k`.
pub fn packed_a_len(m: usize, k: usize) -> usize {
    m.div_ceil(MR) * MR * k
}

/// Length of a packed `B` of `k x n`.
pub fn packed_b_len(k: usize, n: usize) -> usize {
    n.div_ceil(NR) * NR * k
}

/// Packs rows `0..m`, columns `0..k` of `a` into MR-row panels, depth-blocked by `KC`.
pub fn pack_a(a: MatRef, m: usize, k: usize, out: &mut [f32]) {
    assert!(
        a.fits(m, k) && out.len() >= packed_a_len(m, k),
        "pack_a sizes"
    );
    let panels = m.div_ceil(MR);
    for p0 in (0..k).step_by(KC) {
        let kc = KC.min(k - p0);
        let block = &mut out[p0 * panels * MR..][..kc * panels * MR];
        for (panel, dst) in block.chunks_exact_mut(kc * MR).enumerate() {
            let r0 = panel * MR;
            let rows = MR.min(m - r0);
            if a.cs == 1 {
                // Row-major source: interleave MR contiguous row runs (missing rows are 0).
                let zeros = [0.0f32; KC];
                let src: [&[f32]; MR] = std::array::from_fn(|r| {
                    if r < rows {
                        &a.data[(r0 + r) * a.rs + p0..][..kc]
                    } else {
                        &zeros[..kc]
                    }
                });
                for (p, step) in dst.chunks_exact_mut(MR).enumerate() {
                    for (v, row) in step.iter_mut().zip(&src) {
                        *v = row[p];
                    }
                }
            } else if a.rs == 1 {
                // Column-major source: the panel's rows of one column are contiguous (a
                // fixed-size copy for whole panels, which compiles to two moves, not a call).
                for (p, step) in dst.chunks_exact_mut(MR).enumerate() {
                    let src = &a.data[r0 + (p0 + p) * a.cs..];
                    if rows == MR {
                        let src: &[f32; MR] = src[..MR].try_into().expect("MR values");
                        step.copy_from_slice(src);
                    } else {
                        step[..rows].copy_from_slice(&src[..rows]);
                        step[rows..].fill(0.0);
                    }
                }
            } else {
                for (p, step) in dst.chunks_exact_mut(MR).enumerate() {
                    for (r, v) in step.iter_mut().enumerate() {
                        *v = if r < rows { a.at(r0 + r, p0 + p) } else { 0.0 };
                    }
                }
            }
        }
    }
}

/// Steps per block when [`pack_b`] transposes: one line of a column-major source.
const TRANSPOSE_STEPS: usize = 16;

/// Packs rows `0..k`, columns `0..n` of `b` into NR-column panels.
pub fn pack_b(b: MatRef, k: usize, n: usize, out: &mut [f32]) {
    assert!(
        b.fits(k, n) && out.len() >= packed_b_len(k, n),
        "pack_b sizes"
    );
    if n == 0 || k == 0 {
        return;
    }
    for (panel, dst) in out
        .chunks_exact_mut(NR * k)
        .take(n.div_ceil(NR))
        .enumerate()
    {
        let c0 = panel * NR;
        let cols = NR.min(n - c0);
        if b.cs == 1 {
            // Row-major source: a contiguous copy per row of the panel.
            for (p, step) in dst.chunks_exact_mut(NR).enumerate() {
                step[..cols].copy_from_slice(&b.data[p * b.rs + c0..][..cols]);
                step[cols..].fill(0.0);
            }
        } else {
            // Column by column within blocks of TRANSPOSE_STEPS steps: a column-major source
            // (rs = 1) is read a line at a time, and the block's panel rows (4 KB) stay in L1
            // while every column passes (a whole 384-step panel, 96 KB, did not: the token
            // projections' packing took 1.33 ms per 1813 tokens).
            for p0 in (0..k).step_by(TRANSPOSE_STEPS) {
                let block = &mut dst[p0 * NR..][..TRANSPOSE_STEPS.min(k - p0) * NR];
                for c in 0..NR {
                    let steps = block.chunks_exact_mut(NR);
                    if c < cols {
                        let col = c0 + c;
                        if b.rs == 1 {
                            let src = &b.data[col * b.cs + p0..][..steps.len()];
                            steps.zip(src).for_each(|(step, &v)| step[c] = v);
                        } else {
                            steps
                                .enumerate()
                                .for_each(|(p, step)| step[c] = b.at(p0 + p, col));
                        }
                    } else {
                        steps.for_each(|step| step[c] = 0.0);
                    }
                }
            }
        }
    }
}

/// `C[m x n] = A B` (or `+=` when `accumulate`) from packed operands, on this thread.
#[allow(clippy::too_many_arguments)]
pub fn gemm_packed(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    b: &[f32],
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    gemm_packed_bias(m, n, k, a, b, None, c, ldc, accumulate)
}

/// [`gemm_packed`] plus `bias[j]` on every row's column `j`, added by the micro-kernel with
/// the first depth block (as `(C + bias) + A B` when accumulating, `bias + A B` otherwise:
/// the same sums as filling or adding the bias first, without that pass over `C`).
#[allow(clippy::too_many_arguments)]
pub fn gemm_packed_bias(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    b: &[f32],
    bias: Option<&[f32]>,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    assert!(
        m == 0 || n == 0 || (m - 1) * ldc + n <= c.len(),
        "gemm output too small"
    );
    // SAFETY: the output extent is checked above; operand extents inside.
    unsafe { gemm_packed_raw(m, n, k, a, b, bias, c.as_mut_ptr(), ldc, accumulate) }
}

/// [`gemm_packed_bias`] writing through a raw pointer, for callers that fill disjoint parts
/// of one output from several threads.
///
/// # Safety
/// Every `c + i * ldc + j` with `i < m`, `j < n` must be valid for reads and writes and not
/// be accessed by anyone else during the call.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn gemm_packed_raw(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    b: &[f32],
    bias: Option<&[f32]>,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
) {
    assert!(
        a.len() >= packed_a_len(m, k)
            && b.len() >= packed_b_len(k, n)
            && bias.is_none_or(|b| b.len() >= n),
        "gemm operands too small"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for i in 0..m {
            let row = std::slice::from_raw_parts_mut(c.add(i * ldc), n);
            match (accumulate, bias) {
                (true, Some(b)) => row.iter_mut().zip(b).for_each(|(v, &b)| *v += b),
                (false, Some(b)) => row.copy_from_slice(&b[..n]),
                (true, None) => {}
                (false, None) => row.fill(0.0),
            }
        }
        return;
    }
    let kernels = select_kernels();
    let panels = m.div_ceil(MR);
    let b_panels = n.div_ceil(NR);
    let (groups, depth_blocks) = (panels.div_ceil(MC_PANELS), k.div_ceil(KC));
    // Step `s` of the loop as (row group, B panel, depth block). With several B panels,
    // group by group and panel by panel, every depth block of a group's tiles in a row:
    // their C tiles (MC_PANELS x 1.5 KB) stay in L1 between depth blocks (fc1 shape +2 %
    // over depth blocks outermost). With one B panel (the attention's P V), depth blocks
    // outermost, so that each depth block of it is loaded once for all row groups.
    let step = |s: usize| {
        if b_panels == 1 {
            (s % groups, 0, s / groups)
        } else {
            (
                s / (b_panels * depth_blocks),
                s / depth_blocks % b_panels,
                s % depth_blocks,
            )
        }
    };
    let steps = groups * b_panels * depth_blocks;
    for s in 0..steps {
        let (g, j, d) = step(s);
        let (i0, p0) = (g * MC_PANELS, d * KC);
        let kc = KC.min(k - p0);
        let add = accumulate || p0 > 0;
        let block_bias = bias.filter(|_| p0 == 0);
        let nr = NR.min(n - j * NR);
        let bp = &b[(j * k + p0) * NR..][..kc * NR];
        // The next step's B panel (weights come from L3: without this, each panel's first
        // call waits for it, -20 % measured) is fetched into L2 while this one is in use,
        // unless it is this one. It is `kc x NR / 16` lines; each call asks for a quarter,
        // `kc` lines.
        let next = (s + 1 < steps)
            .then(|| step(s + 1))
            .filter(|&(_, nj, nd)| (nj, nd) != (j, d))
            .map(|(_, nj, nd)| (nj * k + nd * KC) * NR);
        let pf_kernels = &kernels[next.is_some() as usize];
        let next = b.as_ptr().wrapping_add(next.unwrap_or(0));
        for i in i0..panels.min(i0 + MC_PANELS) {
            let mr = MR.min(m - i * MR);
            let ap = &a[(p0 * panels + i * kc) * MR..][..kc * MR];
            let part = (i - i0) % (NR / 16);
            let pf = next.wrapping_add(part * kc * 16);
            let kernel = pf_kernels[mr - 1];
            let bias = block_bias.map_or(std::ptr::null(), |b| b.as_ptr().add(j * NR));
            kernel(
                kc,
                ap,
                bp,
                bias,
                c.add(i * MR * ldc + j * NR),
                ldc,
                mr,
                nr,
                add,
                pf,
            );
        }
    }
}

/// A micro-kernel: `C[mr x nr] (+)= A_panel B_panel (+ bias)` over `kc` steps (no bias when
/// its pointer, the fourth argument, is null); the prefetching ones also ask for `kc` lines
/// from the last argument on into L2.
type Kernel =
    unsafe fn(usize, &[f32], &[f32], *const f32, *mut f32, usize, usize, usize, bool, *const f32);

/// The micro-kernels for each panel height `1..=MR` (entry `mr - 1`), without and with
/// prefetching: a partial last panel (32 or 64 output channels are 6 panels of 6 rows minus
/// 4 or 2) then costs only its own rows.
fn select_kernels() -> [[Kernel; MR]; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return [avx512_kernels::<false>(), avx512_kernels::<true>()];
        }
    }
    [[kernel_portable; MR]; 2]
}

/// The AVX-512 kernels for each panel height, prefetching or not.
#[cfg(target_arch = "x86_64")]
fn avx512_kernels<const PREFETCH: bool>() -> [Kernel; MR] {
    [
        kernel_avx512::<1, PREFETCH>,
        kernel_avx512::<2, PREFETCH>,
        kernel_avx512::<3, PREFETCH>,
        kernel_avx512::<4, PREFETCH>,
        kernel_avx512::<5, PREFETCH>,
        kernel_avx512::<6, PREFETCH>,
    ]
}

/// Plain-Rust micro-kernel, same contract as the AVX-512 one.
///
/// # Safety
/// `c + r * ldc + q` must be valid for `r < mr`, `q < nr`.
#[allow(clippy::too_many_arguments)]
unsafe fn kernel_portable(
    kc: usize,
    a: &[f32],
    b: &[f32],
    bias: *const f32,
    c: *mut f32,
    ldc: usize,
    mr: usize,
    nr: usize,
    add: bool,
    _prefetch: *const f32,
) {
    let mut acc = [[0.0f32; NR]; MR];
    for (av, bv) in a.chunks_exact(MR).zip(b.chunks_exact(NR)).take(kc) {
        for (row, &x) in acc.iter_mut().zip(av) {
            for (s, &y) in row.iter_mut().zip(bv) {
                *s += x * y;
            }
        }
    }
    for (r, row) in acc.iter().enumerate().take(mr) {
        for (q, &v) in row.iter().enumerate().take(nr) {
            let dst = c.add(r * ldc + q);
            *dst = match (add, bias.is_null()) {
                (true, true) => *dst + v,
                (true, false) => (*dst + *bias.add(q)) + v,
                (false, true) => v,
                (false, false) => *bias.add(q) + v,
            };
        }
    }
}

/// The AVX-512 micro-tile product over the first `R` rows of a panel: `A_panel B_panel` over
/// `kc` steps in 6 x 64 accumulators (24 registers), B rows loaded, A broadcast. With
/// `PREFETCH`, each step also asks for one line from `prefetch` on into L2 (any address:
/// prefetches never fault). Shared by the GEMM kernel and the attention's fused score
/// epilogue; small enough that LLVM inlines it into both.
///
/// # Safety
/// The CPU must support AVX-512F; `a` must hold `kc * MR` and `b` `kc * NR` floats.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn tile_product<const R: usize, const PREFETCH: bool>(
    kc: usize,
    a: *const f32,
    b: *const f32,
    prefetch: *const f32,
) -> [[std::arch::x86_64::__m512; 4]; R] {
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_setzero_ps(); 4]; R];
    for p in 0..kc {
        if PREFETCH {
            _mm_prefetch::<_MM_HINT_T1>(prefetch.wrapping_add(p * 16) as *const i8);
        }
        let bp = b.add(p * NR);
        let bv = [
            _mm512_loadu_ps(bp),
            _mm512_loadu_ps(bp.add(16)),
            _mm512_loadu_ps(bp.add(32)),
            _mm512_loadu_ps(bp.add(48)),
        ];
        let ap = a.add(p * MR);
        for (r, row) in acc.iter_mut().enumerate() {
            let x = _mm512_set1_ps(*ap.add(r));
            for (s, &y) in row.iter_mut().zip(&bv) {
                *s = _mm512_fmadd_ps(x, y, *s);
            }
        }
    }
    acc
}

/// AVX-512 micro-kernel over the first `R` rows of a panel ([`tile_product`]); rows from `R`
/// on are neither computed nor stored.
///
/// # Safety
/// The CPU must support AVX-512F; `c + r * ldc + q` must be valid for `r < mr.min(R)`, `q < nr`,
/// and a non-null `bias` for `q < nr`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel_avx512<const R: usize, const PREFETCH: bool>(
    kc: usize,
    a: &[f32],
    b: &[f32],
    bias: *const f32,
    c: *mut f32,
    ldc: usize,
    mr: usize,
    nr: usize,
    add: bool,
    prefetch: *const f32,
) {
    use std::arch::x86_64::*;
    debug_assert!(a.len() >= kc * MR && b.len() >= kc * NR);
    let masks: [__mmask16; 4] = std::array::from_fn(|q| {
        let valid = nr.saturating_sub(q * 16).min(16);
        ((1u32 << valid) - 1) as __mmask16
    });
    // Masked-off lanes and rows past `mr` are neither read nor written, so addresses may
    // lie past the tile; wrapping arithmetic keeps forming them well-defined.
    let at = |r: usize, q: usize| c.wrapping_add(r * ldc + q * 16);
    let acc = tile_product::<R, PREFETCH>(kc, a.as_ptr(), b.as_ptr(), prefetch);
    let bias: Option<[__m512; 4]> = (!bias.is_null()).then(|| {
        std::array::from_fn(|q| _mm512_maskz_loadu_ps(masks[q], bias.wrapping_add(q * 16)))
    });
    for (r, row) in acc.iter().enumerate() {
        if r >= mr {
            break;
        }
        for (q, &v) in row.iter().enumerate() {
            // The block's products are summed on their own and then added to C: blocked
            // summation, more accurate than accumulating onto C (bias, residual) directly.
            let base = add.then(|| _mm512_maskz_loadu_ps(masks[q], at(r, q)));
            let base = match (base, bias) {
                (Some(c), Some(b)) => Some(_mm512_add_ps(c, b[q])),
                (c, b) => c.or(b.map(|b| b[q])),
            };
            let v = base.map_or(v, |base| _mm512_add_ps(base, v));
            _mm512_mask_storeu_ps(at(r, q), masks[q], v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    fn naive(m: usize, n: usize, k: usize, a: MatRef, b: MatRef) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let s: f64 = (0..k).map(|p| a.at(i, p) as f64 * b.at(p, j) as f64).sum();
                out[i * n + j] = s as f32;
            }
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn run(
        kernel: Option<Kernel>,
        m: usize,
        n: usize,
        k: usize,
        a: MatRef,
        b: MatRef,
        c: &mut [f32],
        ldc: usize,
        add: bool,
    ) {
        let mut pa = vec![f32::NAN; packed_a_len(m, k)];
        let mut pb = vec![f32::NAN; packed_b_len(k, n)];
        pack_a(a, m, k, &mut pa);
        pack_b(b, k, n, &mut pb);
        match kernel {
            None => gemm_packed(m, n, k, &pa, &pb, c, ldc, add),
            // Drive one kernel directly over a single tile (m <= MR, n <= NR).
            Some(kern) => unsafe {
                kern(
                    k,
                    &pa,
                    &pb,
                    std::ptr::null(),
                    c.as_mut_ptr(),
                    ldc,
                    m,
                    n,
                    add,
                    pb.as_ptr(),
                )
            },
        }
    }

    #[test]
    fn packed_gemm_matches_naive_on_odd_shapes() {
        for &(m, n, k) in &[
            (1, 1, 1),
            (7, 13, 5),
            (13, 70, 300),
            (37, 129, 3),
            (6, 64, 128),
        ] {
            let a = random(m * k, 1);
            let bt = random(n * k, 2);
            let b = MatRef::transposed(&bt, k);
            let expected = naive(m, n, k, MatRef::rows(&a, k), b);
            // A column-major and fully strided copy of A pack to the same panels.
            let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
            let strided: Vec<f32> = (0..2 * m * k)
                .map(|i| if i % 2 == 0 { a[i / 2] } else { f32::NAN })
                .collect();
            let mut p1 = vec![0.0; packed_a_len(m, k)];
            let mut p2 = p1.clone();
            let mut p3 = p1.clone();
            pack_a(MatRef::rows(&a, k), m, k, &mut p1);
            pack_a(
                MatRef {
                    data: &at,
                    rs: 1,
                    cs: m,
                },
                m,
                k,
                &mut p2,
            );
            pack_a(
                MatRef {
                    data: &strided,
                    rs: 2 * k,
                    cs: 2,
                },
                m,
                k,
                &mut p3,
            );
            assert!(p1 == p2 && p1 == p3, "pack_a layouts agree");
            let mut c = vec![0.0; m * n];
            run(None, m, n, k, MatRef::rows(&a, k), b, &mut c, n, false);
            assert_close(&c, &expected, 1e-5, &format!("gemm {m}x{n}x{k}"));
            let mut c2 = expected.clone();
            run(None, m, n, k, MatRef::rows(&a, k), b, &mut c2, n, true);
            let doubled: Vec<f32> = expected.iter().map(|v| 2.0 * v).collect();
            assert_close(&c2, &doubled, 1e-5, "gemm accumulate");
        }
    }

    /// The portable kernel and, where the CPU has AVX-512, the full-height AVX-512 ones.
    fn full_height_kernels() -> Vec<Kernel> {
        let mut kernels: Vec<Kernel> = vec![kernel_portable];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            kernels.push(kernel_avx512::<6, false>);
            kernels.push(kernel_avx512::<6, true>);
        }
        kernels
    }

    /// `a` (`m x k`) and `b` (`k x n`), both row-major, packed.
    fn packed(m: usize, n: usize, k: usize, a: &[f32], b: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let (mut pa, mut pb) = (vec![0.0; packed_a_len(m, k)], vec![0.0; packed_b_len(k, n)]);
        pack_a(MatRef::rows(a, k), m, k, &mut pa);
        pack_b(MatRef::rows(b, n), k, n, &mut pb);
        (pa, pb)
    }

    #[test]
    fn both_kernels_agree_on_partial_tiles() {
        for kern in full_height_kernels() {
            for &(m, n, k) in &[(6, 64, 9), (5, 17, 4), (1, 63, 2), (3, 33, 1)] {
                let a = random(m * k, 3);
                let b = random(k * n, 4);
                let expected = naive(m, n, k, MatRef::rows(&a, k), MatRef::rows(&b, n));
                // A strided output: the padding around the tile stays untouched.
                let ldc = n + 5;
                let mut c = vec![7.0; m * ldc];
                run(
                    Some(kern),
                    m,
                    n,
                    k,
                    MatRef::rows(&a, k),
                    MatRef::rows(&b, n),
                    &mut c,
                    ldc,
                    false,
                );
                for i in 0..m {
                    assert_close(
                        &c[i * ldc..i * ldc + n],
                        &expected[i * n..(i + 1) * n],
                        1e-5,
                        "tile row",
                    );
                    assert!(
                        c[i * ldc + n..(i + 1) * ldc].iter().all(|&v| v == 7.0),
                        "padding untouched"
                    );
                }
            }
        }
    }

    #[test]
    fn kernels_add_the_bias_as_if_it_were_filled_first() {
        for kern in full_height_kernels() {
            for &(m, n, k) in &[(6, 64, 9), (4, 17, 4), (1, 63, 2)] {
                let (a, b, bias) = (random(m * k, 71), random(k * n, 72), random(n, 73));
                let (pa, pb) = packed(m, n, k, &a, &b);
                let c0 = random(m * n, 74);
                let tile = |bias: *const f32, add: bool| {
                    let mut c = c0.clone();
                    // SAFETY: one tile of m <= MR rows, n <= NR columns, operands packed above.
                    unsafe { kern(k, &pa, &pb, bias, c.as_mut_ptr(), n, m, n, add, pb.as_ptr()) };
                    c
                };
                let product = tile(std::ptr::null(), false);
                for add in [false, true] {
                    let got = tile(bias.as_ptr(), add);
                    for (i, (&g, &p)) in got.iter().zip(&product).enumerate() {
                        let filled = if add {
                            c0[i] + bias[i % n]
                        } else {
                            bias[i % n]
                        };
                        assert_eq!(g.to_bits(), (filled + p).to_bits(), "add {add}, value {i}");
                    }
                }
            }
        }
    }

    #[test]
    fn biased_gemm_adds_the_bias_once() {
        // Several depth blocks (the bias belongs to the first only), partial tiles, k = 0.
        for &(m, n, k) in &[(13, 70, 2 * KC + 5), (7, 5, 1), (6, 64, 0)] {
            let (a, b, bias) = (random(m * k, 81), random(k * n, 82), random(n, 83));
            let (pa, pb) = packed(m, n, k, &a, &b);
            let c0 = random(m * n, 84);
            for accumulate in [false, true] {
                let mut got = c0.clone();
                gemm_packed_bias(m, n, k, &pa, &pb, Some(&bias), &mut got, n, accumulate);
                let mut want = c0.clone();
                for row in want.chunks_exact_mut(n) {
                    for (v, &b) in row.iter_mut().zip(&bias) {
                        *v = if accumulate { *v + b } else { b };
                    }
                }
                gemm_packed(m, n, k, &pa, &pb, &mut want, n, true);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(g, w)| g.to_bits() == w.to_bits()),
                    "{m}x{n}x{k}, accumulate {accumulate}"
                );
            }
        }
    }

    #[test]
    fn every_panel_height_matches_naive() {
        // m = 7..=12 ends on a last panel of each height 1..=6; the rows below m stay untouched.
        for m in 7..=12 {
            let (n, k) = (70, 19);
            let a = random(m * k, m as u64);
            let b = random(k * n, 5);
            let expected = naive(m, n, k, MatRef::rows(&a, k), MatRef::rows(&b, n));
            let mut c = vec![9.0; (m + 1) * n];
            run(
                None,
                m,
                n,
                k,
                MatRef::rows(&a, k),
                MatRef::rows(&b, n),
                &mut c,
                n,
                false,
            );
            assert_close(&c[..m * n], &expected, 1e-5, &format!("gemm m={m}"));
            assert!(c[m * n..].iter().all(|&v| v == 9.0), "row past m untouched");
        }
    }

    #[test]
    fn pack_b_layouts_agree() {
        // Row-major, column-major and fully strided copies of one B pack to the same panels,
        // with a partial last panel and a partial last block of transposed steps.
        for (k, n) in [(7, 70), (37, 130)] {
            pack_b_sources_agree(k, n);
        }
    }

    fn pack_b_sources_agree(k: usize, n: usize) {
        let b = random(k * n, 8);
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        let strided: Vec<f32> = (0..3 * k * n)
            .map(|i| if i % 3 == 0 { b[i / 3] } else { f32::NAN })
            .collect();
        let pack = |m: MatRef| {
            let mut out = vec![f32::NAN; packed_b_len(k, n)];
            pack_b(m, k, n, &mut out);
            out
        };
        let want = pack(MatRef::rows(&b, n));
        assert!(want.iter().all(|v| v.is_finite()), "padding is zeroed");
        assert!(
            pack(MatRef::transposed(&bt, k)) == want,
            "column-major source"
        );
        let strided = MatRef {
            data: &strided,
            rs: 3 * n,
            cs: 3,
        };
        assert!(pack(strided) == want, "strided source");
    }

    #[test]
    fn k_zero_clears_or_keeps() {
        let mut c = vec![3.0; 6];
        gemm_packed(2, 3, 0, &[], &[], &mut c, 3, true);
        assert_eq!(c, [3.0; 6]);
        gemm_packed(2, 3, 0, &[], &[], &mut c, 3, false);
        assert_eq!(c, [0.0; 6]);
    }
}
