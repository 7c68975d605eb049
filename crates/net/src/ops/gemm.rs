//! Matrix multiplication through the `gemm` crate, with strided operands.

/// A read-only strided matrix view: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct MatRef<'a> {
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
}

/// `c[m x n] = a[m x k] * b[k x n]` (or `+=` when `accumulate`), `c` row-major with row
/// stride `c_rs`. Multithreaded in the current rayon pool when `parallel` and the pool has
/// more than one thread.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    a: MatRef<'_>,
    b: MatRef<'_>,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    parallel: bool,
) {
    assert!(
        m == 0 || n == 0 || (m - 1) * c_rs + n <= c.len(),
        "matmul output too small"
    );
    // SAFETY: the asserts above keep every index the kernel touches inside the slices;
    // `c` is borrowed mutably and cannot alias `a` or `b`.
    unsafe { matmul_raw(m, n, k, a, b, c.as_mut_ptr(), c_rs, accumulate, parallel) }
}

/// [`matmul`] writing through a raw pointer, for callers that fill disjoint column ranges
/// of one output from several threads.
///
/// # Safety
/// `a` and `b` must cover `m x k` and `k x n` (checked); every `c + i * c_rs + j` with
/// `i < m`, `j < n` must be valid for writes (and reads when `accumulate`) and not be
/// accessed by anyone else during the call.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn matmul_raw(
    m: usize,
    n: usize,
    k: usize,
    a: MatRef<'_>,
    b: MatRef<'_>,
    c: *mut f32,
    c_rs: usize,
    accumulate: bool,
    parallel: bool,
) {
    assert!(a.fits(m, k) && b.fits(k, n), "matmul operand too small");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                std::ptr::write_bytes(c.add(i * c_rs), 0, n);
            }
        }
        return;
    }
    let parallelism = if parallel && rayon::current_num_threads() > 1 {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    gemm::gemm(
        m,
        n,
        k,
        c,
        1,
        c_rs as isize,
        accumulate,
        a.data.as_ptr(),
        a.cs as isize,
        a.rs as isize,
        b.data.as_ptr(),
        b.cs as isize,
        b.rs as isize,
        1.0,
        1.0,
        false,
        false,
        false,
        parallelism,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::testutil::{assert_close, random};

    fn naive(m: usize, n: usize, k: usize, a: MatRef, b: MatRef) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    s += a.data[i * a.rs + p * a.cs] as f64 * b.data[p * b.rs + j * b.cs] as f64;
                }
                out[i * n + j] = s as f32;
            }
        }
        out
    }

    #[test]
    fn matches_naive_on_odd_shapes_and_strides() {
        for &(m, n, k) in &[(1, 1, 1), (7, 13, 5), (37, 3, 129), (65, 67, 33)] {
            let a = random(m * k, 1);
            let bt = random(n * k, 2);
            let b = MatRef::transposed(&bt, k);
            let expected = naive(m, n, k, MatRef::rows(&a, k), b);
            let mut c = vec![0.0; m * n];
            matmul(m, n, k, MatRef::rows(&a, k), b, &mut c, n, false, true);
            assert_close(&c, &expected, 1e-5, "matmul");
            // accumulate adds onto what is there
            let mut c2 = expected.clone();
            matmul(m, n, k, MatRef::rows(&a, k), b, &mut c2, n, true, false);
            let doubled: Vec<f32> = expected.iter().map(|v| 2.0 * v).collect();
            assert_close(&c2, &doubled, 1e-5, "matmul accumulate");
        }
    }

    #[test]
    fn writes_into_strided_output() {
        let (m, n, k) = (5, 3, 4);
        let a = random(m * k, 3);
        let b = random(k * n, 4);
        let mut c = vec![7.0; m * 8];
        matmul(
            m,
            n,
            k,
            MatRef::rows(&a, k),
            MatRef::rows(&b, n),
            &mut c,
            8,
            false,
            false,
        );
        let expected = naive(m, n, k, MatRef::rows(&a, k), MatRef::rows(&b, n));
        for i in 0..m {
            assert_close(
                &c[i * 8..i * 8 + n],
                &expected[i * n..(i + 1) * n],
                1e-5,
                "row",
            );
            assert!(
                c[i * 8 + n..i * 8 + 8].iter().all(|&v| v == 7.0),
                "padding untouched"
            );
        }
    }
}
