//! Per-thread scratch buffers, reused across ops and frames so that hot loops never
//! allocate once the buffers have grown to the largest size asked for.

use std::cell::RefCell;

use super::pool::LINE_FLOATS;

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with two disjoint scratch slices of `a` and `b` elements (contents unspecified),
/// each starting on a cache line (see [`LINE_FLOATS`]).
/// Not reentrant: `f` must not call it again on the same thread.
pub(crate) fn with_scratch<R>(
    a: usize,
    b: usize,
    f: impl FnOnce(&mut [f32], &mut [f32]) -> R,
) -> R {
    SCRATCH.with(|cell| {
        let mut buf = cell.borrow_mut();
        let second = a.next_multiple_of(LINE_FLOATS);
        let need = second + b + LINE_FLOATS - 1;
        if buf.len() < need {
            buf.resize(need, 0.0);
        }
        let start = buf.as_ptr().align_offset(LINE_FLOATS * 4);
        let (first, rest) = buf[start..].split_at_mut(second);
        f(&mut first[..a], &mut rest[..b])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_slices_start_on_a_cache_line() {
        for (a, b) in [(1, 1), (17, 300), (1000, 0), (0, 5), (4099, 77)] {
            with_scratch(a, b, |x, y| {
                assert_eq!((x.len(), y.len()), (a, b));
                assert_eq!(x.as_ptr() as usize % 64, 0);
                assert_eq!(y.as_ptr() as usize % 64, 0);
            });
        }
    }
}
