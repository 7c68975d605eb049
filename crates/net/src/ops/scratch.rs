//! Per-thread scratch buffers, reused across ops and frames so that hot loops never
//! allocate once the buffers have grown to the largest size asked for.

use std::cell::RefCell;

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with two disjoint scratch slices of `a` and `b` elements (contents unspecified).
/// Not reentrant: `f` must not call it again on the same thread.
pub(crate) fn with_scratch<R>(
    a: usize,
    b: usize,
    f: impl FnOnce(&mut [f32], &mut [f32]) -> R,
) -> R {
    SCRATCH.with(|cell| {
        let mut buf = cell.borrow_mut();
        if buf.len() < a + b {
            buf.resize(a + b, 0.0);
        }
        let (first, rest) = buf.split_at_mut(a);
        f(first, &mut rest[..b])
    })
}
