//! GEMM throughput on the network's shapes: the `gemm` crate against `matrixmultiply`,
//! single-threaded, in GFLOP per CPU second of the thread and as a share of the FMA peak
//! measured in the same run.
//!
//! `cargo bench -p dcomplete-net --bench gemm`

/// Seconds of CPU time of the calling thread: on a shared machine, flops per CPU second
/// measure the kernel, flops per wall second what the neighbours leave.
fn cpu_seconds() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: plain syscall writing into `t`.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// FMA peak of one thread (AVX-512, 12 independent chains), flops per CPU second.
#[cfg(target_arch = "x86_64")]
fn fma_peak() -> f64 {
    #[target_feature(enable = "avx512f")]
    unsafe fn chains(iters: usize) -> f32 {
        use std::arch::x86_64::*;
        let a = _mm512_set1_ps(0.999_999);
        let b = _mm512_set1_ps(1e-7);
        let mut acc = [_mm512_setzero_ps(); 12];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm512_fmadd_ps(*v, a, b);
            }
        }
        let mut s = _mm512_setzero_ps();
        for v in acc {
            s = _mm512_add_ps(s, v);
        }
        _mm512_reduce_add_ps(s)
    }
    if !is_x86_feature_detected!("avx512f") {
        return f64::NAN;
    }
    let iters = 20_000_000;
    let start = cpu_seconds();
    // SAFETY: AVX-512F was detected above.
    let r = unsafe { chains(iters) };
    std::hint::black_box(r);
    (iters * 12 * 32) as f64 / (cpu_seconds() - start) / 1e9
}

/// (name, m, n, k): C[m x n] = A[m x k] B[k x n].
const SHAPES: [(&str, usize, usize, usize); 6] = [
    ("qkv 1814x384 * 384x1152", 1814, 1152, 384),
    ("fc1 1814x384 * 384x1536", 1814, 1536, 384),
    ("fc2 1814x1536 * 1536x384", 1814, 384, 1536),
    ("attn QK^T 64x64 * 64x512", 64, 512, 64),
    ("attn PV 64x512 * 512x64", 64, 64, 512),
    ("conv3x3 64x576 * 576x2048", 64, 2048, 576),
];

fn time<F: FnMut()>(flops: f64, mut f: F) -> f64 {
    f();
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let reps = (2e9 / flops).ceil().max(1.0) as usize;
        let start = cpu_seconds();
        for _ in 0..reps {
            f();
        }
        best = best.min((cpu_seconds() - start) / reps as f64);
    }
    flops / best / 1e9
}

use dcomplete_net::bench_support::{
    gemm_packed, pack_a, pack_b, packed_a_len, packed_b_len, MatRef,
};

fn main() {
    let peak = fma_peak();
    // The kernel alone on operands packed beforehand and resident in cache.
    for &(m, n, k) in &[
        (6usize, 64usize, 128usize),
        (6, 64, 512),
        (48, 64, 512),
        (48, 512, 128),
    ] {
        let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
        let mut pa = vec![0.0; packed_a_len(m, k)];
        let mut pb = vec![0.0; packed_b_len(k, n)];
        pack_a(MatRef::rows(&a, k), m, k, &mut pa);
        pack_b(MatRef::rows(&b, n), k, n, &mut pb);
        let mut c = vec![0.0f32; m * n];
        let g = time(2.0 * (m * n * k) as f64, || {
            gemm_packed(m, n, k, &pa, &pb, &mut c, n, false)
        });
        println!("prepacked {m}x{n}x{k}: {g:.1} ({:.0}%)", 100.0 * g / peak);
    }
    println!("FMA peak {peak:.1} GFLOP/s per CPU second (1 thread)");
    println!(
        "{:<28} {:>16} {:>16} {:>16}",
        "shape (row-major)", "gemm crate", "matrixmultiply", "net (B packed)"
    );
    for (name, m, n, k) in SHAPES {
        let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
        let mut c = vec![0.0f32; m * n];
        let flops = 2.0 * (m * n * k) as f64;
        let g = time(flops, || unsafe {
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                k as isize,
                b.as_ptr(),
                1,
                n as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            )
        });
        let mm = time(flops, || unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                k as isize,
                1,
                b.as_ptr(),
                n as isize,
                1,
                0.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            )
        });
        // The crate's kernel as the network uses it: B packed once (weights), A packed per call.
        let mut pb = vec![0.0; packed_b_len(k, n)];
        pack_b(MatRef::rows(&b, n), k, n, &mut pb);
        // Row blocks of 192 as `Linear` runs them (A block packed, then multiplied).
        let mut pa = vec![0.0; packed_a_len(192, k)];
        let ours = time(flops, || {
            for r0 in (0..m).step_by(192) {
                let rows = 192.min(m - r0);
                pack_a(MatRef::rows(&a[r0 * k..], k), rows, k, &mut pa);
                gemm_packed(rows, n, k, &pa, &pb, &mut c[r0 * n..], n, false);
            }
        });
        let pct = |v: f64| 100.0 * v / peak;
        println!(
            "{name:<28} {g:>8.1} ({:>3.0}%) {mm:>8.1} ({:>3.0}%) {ours:>8.1} ({:>3.0}%)",
            pct(g),
            pct(mm),
            pct(ours)
        );
    }
}
