//! Scalar functions written so that loops over them vectorise: exp, erf, exact GELU,
//! overflow-free sigmoid.

/// 1.5 * 2^23: adding and subtracting it rounds an f32 of magnitude < 2^22 to an integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `e^x` in f32, relative error below 2e-7 (Cephes range reduction and polynomial);
/// results below about 1e-38 flush towards the smallest normal range instead of 0.
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let (n, scale) = nearest_pow2(x * std::f32::consts::LOG2_E);
    // ln 2 split in a part exact in f32 and a remainder, so that r is accurate.
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    y * scale
}

/// `(n, 2^n)` for the integer `n` nearest to `x` (`|x| <= 127`). `n` sits in the low
/// mantissa bits of `x + ROUND_MAGIC`; reading it from there (instead of a saturating
/// float-to-int cast) keeps the callers vectorisable.
#[inline(always)]
fn nearest_pow2(x: f32) -> (f32, f32) {
    let shifted = x + ROUND_MAGIC;
    let ni = shifted.to_bits() as i32 - ROUND_MAGIC.to_bits() as i32;
    (
        shifted - ROUND_MAGIC,
        f32::from_bits(((ni + 127) << 23) as u32),
    )
}

/// [`exp`] on 16 lanes: the same clamp, range reduction (with FMAs) and polynomial, with
/// `vscalefps` forming `y 2^n` instead of integer exponent arithmetic, which saves a third
/// of the instructions in the attention softmax; same accuracy bound.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn exp16(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let c = _mm512_set1_ps;
    let x = _mm512_max_ps(_mm512_min_ps(x, c(88.0)), c(-87.0));
    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
        _mm512_mul_ps(x, c(std::f32::consts::LOG2_E)),
    );
    let r = _mm512_fnmadd_ps(n, c(0.693_359_4), x);
    let r = _mm512_fmadd_ps(n, c(2.121_944_4e-4), r);
    let mut p = c(1.987_569_1e-4);
    p = _mm512_fmadd_ps(p, r, c(1.398_199_9e-3));
    p = _mm512_fmadd_ps(p, r, c(8.333_452e-3));
    p = _mm512_fmadd_ps(p, r, c(4.166_579_6e-2));
    p = _mm512_fmadd_ps(p, r, c(1.666_666_5e-1));
    p = _mm512_fmadd_ps(p, r, c(0.5));
    let y = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, c(1.0)));
    _mm512_scalef_ps(y, n)
}

/// `2^r` on `[0, 1)`, highest power first: a degree-5 minimax fit of the relative error
/// with `p(0) = 1` (Lawson's algorithm: 300 reweighted least-squares rounds on 4001 evenly
/// spaced points, in f64), 8.3e-8 in exact arithmetic and 1.4e-7 evaluated in f32. One
/// degree fewer than Cephes' exp2f (7e-8 in f32) saves one FMA per softmax term; the vits
/// parity error of the depth stays at 1.4e-6 (tolerance 7.2e-5).
const EXP2_POLY: [f32; 6] = [
    1.867_144_5e-3,
    9.017_001e-3,
    5.579_993_5e-2,
    2.401_644_4e-1,
    6.931_513e-1,
    1.0,
];

/// Below this, [`exp2`] and [`exp2_16`] return exactly 0: a softmax term under 2^-64 of
/// the largest one changes no f32 sum of up to 2^40 terms, and as an exact zero it keeps
/// the products `P V` free of subnormal operands and results, which cost the FMA a
/// microcode assist each (a layer of attention with scores spread over hundreds: 3.5 s
/// instead of 41 ms).
pub(crate) const EXP2_FLUSH: f32 = -64.0;

/// `2^x` in f32, the scalar twin of [`exp2_16`] (same reduction and polynomial): 0 for
/// `x < EXP2_FLUSH` (also `-inf`), `x` clamped to 127 above, NaN stays NaN.
#[inline(always)]
pub(crate) fn exp2(x: f32) -> f32 {
    let xc = x.clamp(EXP2_FLUSH, 127.0);
    let n = xc.floor();
    let r = xc - n;
    let p = EXP2_POLY[1..].iter().fold(EXP2_POLY[0], |p, &k| p * r + k);
    if x < EXP2_FLUSH {
        0.0
    } else {
        p * f32::from_bits(((n as i32 + 127) << 23) as u32)
    }
}

/// `2^x` on 16 lanes, relative error below 2e-7, for the attention softmax, whose scores
/// are kept in base 2. Five vector instructions besides the polynomial: `vreduceps` gives
/// `r = x - floor(x)` in one (AVX-512DQ) and `vscalefps` multiplies by `2^floor(x)` without
/// forming it, so there is no rounding step and no clamp (large `x` give `inf`, as they
/// should). `x < EXP2_FLUSH` (also `-inf`) gives 0; NaN stays NaN.
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512DQ.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
pub(crate) unsafe fn exp2_16(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let c = _mm512_set1_ps;
    // An unordered compare: NaN is kept.
    let keep = _mm512_cmp_ps_mask::<_CMP_NLT_UQ>(x, c(EXP2_FLUSH));
    let r = _mm512_reduce_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(x);
    let p = EXP2_POLY[1..]
        .iter()
        .fold(c(EXP2_POLY[0]), |p, &k| _mm512_fmadd_ps(p, r, c(k)));
    _mm512_maskz_scalef_ps(keep, p, x)
}

/// Whether [`exp2_16`] can run here.
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_exp2_16() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512dq")
}

/// Below this |a|, erf is an odd polynomial; above, `1 - exp(q(|a|))`.
const ERF_SPLIT: f32 = 0.927_734_4;

/// erf(a) for |a| <= ERF_SPLIT (N. Juffa's minimax polynomial, about 1 ulp).
#[inline(always)]
fn erf_small(a: f32) -> f32 {
    let s = a * a;
    let mut r = -5.967_617e-4;
    r = r * s + 4.991_194_2e-3;
    r = r * s - 2.676_813_5e-2;
    r = r * s + 1.128_199_3e-1;
    r = r * s - 3.761_253_4e-1;
    r = r * s + 1.283_791_7e-1;
    r * a + a
}

/// `1 - erf(t)` for t > ERF_SPLIT (same source), accurate relative to itself, so that
/// `1 + erf(-t)` keeps its precision where it is tiny.
#[inline(always)]
fn erfc_large(t: f32) -> f32 {
    let s = t * t;
    let mut q = -1.728_534_7e-5 * t + 3.831_971_3e-4;
    let u = -3.883_964_4e-3 * t + 2.425_462_2e-2;
    q = q * s + u;
    q = q * t - 1.067_778_8e-1;
    q = q * t - 6.348_467e-1;
    q = q * t - 1.287_175_1e-1;
    q = q * t - t;
    exp(q)
}

/// The error function in f32, max error about 1 ulp.
#[inline(always)]
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn erf(a: f32) -> f32 {
    let t = a.abs();
    let large = (1.0 - erfc_large(t)).copysign(a);
    let small = erf_small(a);
    if t > ERF_SPLIT {
        large
    } else {
        small
    }
}

/// Below this, [`gelu`] and [`gelu16`] return exactly 0 (the true value is above -6e-23):
/// the MLP's next product then meets no values so small that `h w` is subnormal, which
/// costs the FMA a microcode assist (as in the softmax, see [`EXP2_FLUSH`]; an fc2-shaped
/// GEMM took 0.7 ms on normal inputs, 2.5 ms with one input in 8 at the old tail's
/// -1e-37, 70 ms with all of them).
const GELU_FLUSH: f32 = -10.0;

/// Exact (erf) GELU: `0.5 x (1 + erf(x / sqrt 2))`, with `1 + erf` formed without
/// cancellation for negative `x`; 0 below [`GELU_FLUSH`].
#[inline(always)]
pub(crate) fn gelu(x: f32) -> f32 {
    let a = x * std::f32::consts::FRAC_1_SQRT_2;
    let t = a.abs();
    let tail = erfc_large(t);
    let one_plus_erf = if t <= ERF_SPLIT {
        1.0 + erf_small(a)
    } else if a < 0.0 {
        tail
    } else {
        2.0 - tail
    };
    if x < GELU_FLUSH {
        0.0
    } else {
        0.5 * x * one_plus_erf
    }
}

/// `1 / (1 + e^-v)` without overflow for any `v`.
#[inline(always)]
pub(crate) fn sigmoid(v: f32) -> f32 {
    let e = exp(-v.abs());
    let p = 1.0 / (1.0 + e);
    if v >= 0.0 {
        p
    } else {
        e * p
    }
}

/// Defines a slice function whose body is compiled twice, generically and with AVX-512
/// enabled, picking the AVX-512 build at run time when the CPU has it. The body (and the
/// `#[inline(always)]` scalar functions it calls) then vectorises 16 lanes wide.
macro_rules! multiversion {
    ($(#[$meta:meta])* fn $name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        pub(crate) fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn generic($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                generic($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F.
                return unsafe { avx512($($arg),*) };
            }
            generic($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// Applies GELU in place ([`gelu16`] on CPUs with AVX-512).
pub(crate) fn gelu_inplace(x: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU supports AVX-512F.
        return unsafe { gelu_inplace_avx512(x) };
    }
    x.iter_mut().for_each(|v| *v = gelu(*v));
}

/// [`gelu_inplace`] 16 lanes at a time, the tail through a masked load and store.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gelu_inplace_avx512(x: &mut [f32]) {
    use std::arch::x86_64::*;
    let mut chunks = x.chunks_exact_mut(16);
    for c in &mut chunks {
        _mm512_storeu_ps(c.as_mut_ptr(), gelu16(_mm512_loadu_ps(c.as_ptr())));
    }
    let tail = chunks.into_remainder();
    let mask = ((1u32 << tail.len()) - 1) as __mmask16;
    let v = gelu16(_mm512_maskz_loadu_ps(mask, tail.as_ptr()));
    _mm512_mask_storeu_ps(tail.as_mut_ptr(), mask, v);
}

/// [`gelu`] on 16 lanes: the same split and polynomials (as FMAs), with [`exp16`]; both
/// branches are evaluated and blended, as the compiler does for the scalar loop.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn gelu16(x: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let c = _mm512_set1_ps;
    let a = _mm512_mul_ps(x, c(std::f32::consts::FRAC_1_SQRT_2));
    let t = _mm512_abs_ps(a);
    // erfc_large(t)
    let s = _mm512_mul_ps(t, t);
    let mut q = _mm512_fmadd_ps(c(-1.728_534_7e-5), t, c(3.831_971_3e-4));
    let u = _mm512_fmadd_ps(c(-3.883_964_4e-3), t, c(2.425_462_2e-2));
    q = _mm512_fmadd_ps(q, s, u);
    q = _mm512_fmadd_ps(q, t, c(-1.067_778_8e-1));
    q = _mm512_fmadd_ps(q, t, c(-6.348_467e-1));
    q = _mm512_fmadd_ps(q, t, c(-1.287_175_1e-1));
    q = _mm512_fmsub_ps(q, t, t);
    let tail = exp16(q);
    // erf_small(a)
    let s = _mm512_mul_ps(a, a);
    let mut r = c(-5.967_617e-4);
    r = _mm512_fmadd_ps(r, s, c(4.991_194_2e-3));
    r = _mm512_fmadd_ps(r, s, c(-2.676_813_5e-2));
    r = _mm512_fmadd_ps(r, s, c(1.128_199_3e-1));
    r = _mm512_fmadd_ps(r, s, c(-3.761_253_4e-1));
    r = _mm512_fmadd_ps(r, s, c(1.283_791_7e-1));
    let small = _mm512_add_ps(c(1.0), _mm512_fmadd_ps(r, a, a));
    let negative = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, c(0.0));
    let large = _mm512_mask_blend_ps(negative, _mm512_sub_ps(c(2.0), tail), tail);
    let inner = _mm512_cmp_ps_mask::<_CMP_LE_OQ>(t, c(ERF_SPLIT));
    let one_plus_erf = _mm512_mask_blend_ps(inner, large, small);
    // An unordered compare: NaN is kept.
    let keep = _mm512_cmp_ps_mask::<_CMP_NLT_UQ>(x, c(GELU_FLUSH));
    _mm512_maskz_mul_ps(keep, _mm512_mul_ps(c(0.5), x), one_plus_erf)
}

multiversion! {
    /// Applies ReLU in place.
    fn relu_inplace(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = v.max(0.0));
    }
}

multiversion! {
    /// Applies the sigmoid in place.
    fn sigmoid_inplace(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = sigmoid(*v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(lo: f64, hi: f64, steps: usize) -> impl Iterator<Item = f32> {
        (0..=steps).map(move |i| (lo + (hi - lo) * i as f64 / steps as f64) as f32)
    }

    #[test]
    fn exp_matches_f64() {
        for x in grid(-87.0, 88.0, 200_001) {
            let want = (x as f64).exp();
            let rel = ((exp(x) as f64 - want) / want).abs();
            assert!(rel < 2e-7, "exp({x}) rel error {rel}");
        }
        assert_eq!(exp(f32::NEG_INFINITY), exp(-87.0));
        assert!(exp(f32::NAN).is_nan());
    }

    /// `f` on every value of `xs`, 16 lanes at a time; None (with a note) without AVX-512F.
    #[cfg(target_arch = "x86_64")]
    fn on_lanes(
        f: unsafe fn(std::arch::x86_64::__m512) -> std::arch::x86_64::__m512,
        xs: &[f32],
    ) -> Option<Vec<f32>> {
        use std::arch::x86_64::*;
        if !has_exp2_16() {
            eprintln!("skipped: no AVX-512F and DQ on this CPU");
            return None;
        }
        let mut out = Vec::with_capacity(xs.len());
        for chunk in xs.chunks(16) {
            let mut lanes = [0.0f32; 16];
            lanes[..chunk.len()].copy_from_slice(chunk);
            let mut got = [0.0f32; 16];
            // SAFETY: AVX-512F and DQ were detected above, and `f` needs nothing more.
            unsafe { _mm512_storeu_ps(got.as_mut_ptr(), f(_mm512_loadu_ps(lanes.as_ptr()))) };
            out.extend_from_slice(&got[..chunk.len()]);
        }
        Some(out)
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn exp16_matches_f64() {
        let xs: Vec<f32> = grid(-87.0, 88.0, 200_000)
            .chain([f32::NEG_INFINITY, -1e30, 1e30, 0.0, -0.0])
            .collect();
        let Some(got) = on_lanes(exp16, &xs) else {
            return;
        };
        for (&x, &y) in xs.iter().zip(&got) {
            let want = (x.clamp(-87.0, 88.0) as f64).exp();
            let rel = ((y as f64 - want) / want).abs();
            assert!(rel < 2e-7, "exp16({x}) = {y}, rel error {rel}");
        }
    }

    #[test]
    fn exp2_matches_f64() {
        for x in grid(EXP2_FLUSH as f64, 127.0, 400_001).chain(grid(-1.0, 1.0, 10_001)) {
            let want = (x as f64).exp2();
            let rel = ((exp2(x) as f64 - want) / want).abs();
            assert!(rel < 2e-7, "exp2({x}) rel error {rel}");
        }
        for x in [f32::NEG_INFINITY, -1e30, -130.0, EXP2_FLUSH - 1e-5] {
            assert_eq!(exp2(x).to_bits(), 0, "exp2({x}) is +0");
        }
        assert!(exp2(f32::NAN).is_nan());
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn exp2_16_matches_f64() {
        let xs: Vec<f32> = grid(EXP2_FLUSH as f64, 127.0, 300_000)
            .chain(grid(-1.0, 1.0, 10_001))
            .chain([0.0, -0.0, -0.5, 0.5, 127.5])
            .collect();
        let Some(got) = on_lanes(exp2_16, &xs) else {
            return;
        };
        for (&x, &y) in xs.iter().zip(&got) {
            let want = (x as f64).exp2();
            let rel = ((y as f64 - want) / want).abs();
            assert!(rel < 2e-7, "exp2_16({x}) = {y}, rel error {rel}");
        }
        let special = [
            f32::NEG_INFINITY,
            -1e30,
            -130.0,
            EXP2_FLUSH - 1e-5,
            200.0,
            f32::NAN,
        ];
        let got = on_lanes(exp2_16, &special).expect("AVX-512F, checked above");
        assert!(got[..4].iter().all(|y| y.to_bits() == 0), "flushed to +0");
        assert_eq!(got[4], f32::INFINITY);
        assert!(got[5].is_nan());
    }

    #[test]
    fn erf_matches_libm_f64() {
        for x in grid(-7.0, 7.0, 400_001) {
            let want = libm::erf(x as f64);
            let err = (erf(x) as f64 - want).abs();
            assert!(
                err <= 1.2e-7 * want.abs().max(1e-30) + 1e-45,
                "erf({x}) error {err}"
            );
        }
        assert_eq!(erf(1e30), 1.0);
        assert_eq!(erf(-1e30), -1.0);
        assert_eq!(erf(0.0), 0.0);
    }

    #[test]
    fn gelu_matches_f64_definition() {
        for x in grid(-12.0, 12.0, 100_001) {
            let xd = x as f64;
            let want = 0.5 * xd * (1.0 + libm::erf(xd / std::f64::consts::SQRT_2));
            let err = (gelu(x) as f64 - want).abs();
            // erf's absolute error (about 2e-8) enters as 0.5 |x| times it; the rest is
            // rounding of the result.
            let allowed = 3e-7 * want.abs() + 1.5e-8 * xd.abs();
            assert!(err <= allowed + 1e-30, "gelu({x}) error {err}");
        }
    }

    #[test]
    fn gelu_inplace_matches_f64_definition_and_scalar() {
        // Odd length: full vectors and a masked tail on AVX-512 machines.
        let xs: Vec<f32> = grid(-12.0, 12.0, 100_002).collect();
        let mut got = xs.clone();
        gelu_inplace(&mut got);
        for (&x, &g) in xs.iter().zip(&got) {
            let xd = x as f64;
            let want = 0.5 * xd * (1.0 + libm::erf(xd / std::f64::consts::SQRT_2));
            let allowed = 3e-7 * want.abs() + 1.5e-8 * xd.abs();
            assert!(
                (g as f64 - want).abs() <= allowed + 1e-30,
                "gelu_inplace({x}) = {g}"
            );
            // Against the scalar version, within the sum of both error bounds.
            let scalar = gelu(x) as f64;
            assert!(
                (g as f64 - scalar).abs() <= 2.0 * allowed + 1e-30,
                "vs scalar at {x}"
            );
        }
        // Far tail: exact zeros (never a subnormal), NaN kept, in both versions.
        let mut tail = vec![GELU_FLUSH - 1e-3, -30.0, -1e30, f32::NEG_INFINITY, f32::NAN];
        let scalar: Vec<f32> = tail.iter().map(|&x| gelu(x)).collect();
        gelu_inplace(&mut tail);
        for got in [tail, scalar] {
            assert!(got[..4].iter().all(|&y| y == 0.0), "{got:?}");
            assert!(got[4].is_nan());
        }
        let near = gelu(GELU_FLUSH);
        assert!(near < 0.0 && near.abs() >= f32::MIN_POSITIVE);
    }

    #[test]
    fn sigmoid_is_accurate_and_never_overflows() {
        for x in grid(-100.0, 100.0, 100_001) {
            let want = 1.0 / (1.0 + (-(x as f64)).exp());
            let got = sigmoid(x) as f64;
            assert!(
                got.is_finite() && (got - want).abs() <= 3e-7 * want + 1e-37,
                "sigmoid({x})"
            );
        }
        assert_eq!(sigmoid(f32::MAX), 1.0);
        assert!(sigmoid(-f32::MAX) >= 0.0);
    }

    #[test]
    fn inplace_helpers_apply_elementwise() {
        let mut v = vec![-2.0, -0.0, 0.5, 3.0];
        relu_inplace(&mut v);
        assert_eq!(v, [0.0, 0.0, 0.5, 3.0]);
        let mut g = vec![-1.0f32, 1.0];
        gelu_inplace(&mut g);
        assert_eq!(g, [gelu(-1.0), gelu(1.0)]);
        let mut s = vec![0.0f32];
        sigmoid_inplace(&mut s);
        assert_eq!(s, [0.5]);
    }
}
