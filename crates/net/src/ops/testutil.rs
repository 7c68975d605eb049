//! Helpers shared by the op unit tests.

/// Deterministic pseudo-random values in [-1, 1) (xorshift; no dependency needed).
pub(crate) fn random(len: usize, seed: u64) -> Vec<f32> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Asserts `|a - e| <= tol * (1 + |e|)` elementwise, naming the first outlier.
pub(crate) fn assert_close(actual: &[f32], expected: &[f32], tol: f32, what: &str) {
    assert_eq!(actual.len(), expected.len(), "{what}: length");
    let mut max_abs = 0.0f32;
    for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
        let err = (a - e).abs();
        assert!(
            err <= tol * (1.0 + e.abs()),
            "{what}: first outlier at index {i}: got {a}, expected {e} (|diff| {err}, tol {tol})"
        );
        max_abs = max_abs.max(err);
    }
    assert!(max_abs.is_finite(), "{what}: non-finite difference");
}
