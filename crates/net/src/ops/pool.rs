//! A process-wide cache of large f32 buffers. A forward pass allocates the same sizes frame
//! after frame; recycling them avoids fresh pages (page faults and kernel zeroing cost
//! about a tenth of a forward pass otherwise).

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// Buffers smaller than this are left to the allocator.
const MIN_CACHED: usize = 1 << 14;
/// At most this many buffers are kept...
const MAX_BUFFERS: usize = 96;
/// ...holding at most this many f32 in total (1 GiB).
const MAX_CACHED_FLOATS: usize = 1 << 28;

/// f32 per 64-byte cache line. Buffers start on a line, so that the GEMM's full-vector
/// loads and stores never straddle two (which costs its kernel about a tenth of its speed,
/// measured on the packed operands).
pub(crate) const LINE_FLOATS: usize = 16;

static FREE: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// An f32 buffer starting on a cache line, whose storage goes back to the cache when
/// dropped. It is a window `[start, start + len)` into a plain `Vec`, over-allocated by up
/// to a line so that the window can start aligned.
#[derive(Default)]
pub(crate) struct Buf {
    store: Vec<f32>,
    start: usize,
    len: usize,
}

impl Buf {
    /// `len` zeros, reusing a cached buffer of a fitting capacity when there is one.
    pub fn zeroed(len: usize) -> Buf {
        let (mut b, recycled) = Self::window(len);
        // Fresh storage comes zeroed from the allocator (lazily, page by page).
        if recycled {
            b.fill(0.0);
        }
        b
    }

    /// `len` values for a caller that overwrites all of them (or never reads the rest): a
    /// recycled buffer keeps its stale contents instead of being cleared, which saves a
    /// memset of every activation per forward pass; fresh storage is zeroed.
    pub fn overwritten(len: usize) -> Buf {
        Self::window(len).0
    }

    /// A line-aligned window of `len` values over recycled storage (stale contents, and
    /// `true`) or fresh zeroed storage (`false`).
    fn window(len: usize) -> (Buf, bool) {
        let padded = len + LINE_FLOATS - 1;
        let recycled = Self::recycled(padded);
        let was_recycled = recycled.is_some();
        let mut store = recycled.unwrap_or_else(|| vec![0.0; padded]);
        if store.len() < padded {
            store.resize(padded, 0.0);
        }
        // At most LINE_FLOATS - 1 for 4-byte aligned storage, so the window fits.
        let start = store.as_ptr().align_offset(LINE_FLOATS * 4);
        (Buf { store, start, len }, was_recycled)
    }

    /// A cached buffer of a fitting capacity, contents as left by its last user.
    fn recycled(len: usize) -> Option<Vec<f32>> {
        if len < MIN_CACHED {
            return None;
        }
        FREE.lock().ok().and_then(|mut free| {
            let best = free
                .iter()
                .enumerate()
                .filter(|(_, v)| v.capacity() >= len && v.capacity() <= 2 * len)
                .min_by_key(|(_, v)| v.capacity())
                .map(|(i, _)| i)?;
            Some(free.swap_remove(best))
        })
    }

    /// A copy of `data`.
    pub fn copy_of(data: &[f32]) -> Buf {
        let mut b = Buf::overwritten(data.len());
        b.copy_from_slice(data);
        b
    }

    /// Takes the values out (the storage is then not recycled).
    pub fn into_vec(mut self) -> Vec<f32> {
        let mut v = std::mem::take(&mut self.store);
        v.truncate(self.start + self.len);
        v.drain(..self.start);
        v
    }
}

impl From<Vec<f32>> for Buf {
    /// Wraps `v` as it is (no copy, so not necessarily line-aligned).
    fn from(v: Vec<f32>) -> Buf {
        Buf {
            len: v.len(),
            start: 0,
            store: v,
        }
    }
}

impl Clone for Buf {
    fn clone(&self) -> Buf {
        Buf::copy_of(self)
    }
}

impl PartialEq for Buf {
    fn eq(&self, other: &Buf) -> bool {
        self[..] == other[..]
    }
}

impl std::fmt::Debug for Buf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Deref for Buf {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.store[self.start..self.start + self.len]
    }
}

impl DerefMut for Buf {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.store[self.start..self.start + self.len]
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        if self.store.capacity() < MIN_CACHED {
            return;
        }
        if let Ok(mut free) = FREE.lock() {
            let cached: usize = free.iter().map(Vec::capacity).sum();
            if free.len() < MAX_BUFFERS && cached + self.store.capacity() <= MAX_CACHED_FLOATS {
                free.push(std::mem::take(&mut self.store));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recycled_buffers_come_back_zeroed_with_the_requested_length() {
        let n = MIN_CACHED + 7;
        let mut a = Buf::zeroed(n);
        a.iter_mut().for_each(|v| *v = 3.0);
        drop(a);
        let b = Buf::zeroed(n - 5);
        assert_eq!(b.len(), n - 5);
        assert!(b.iter().all(|&v| v == 0.0));
        let c = b.clone();
        assert_eq!(c, b);
        assert_eq!(c.into_vec().len(), n - 5);
        assert_eq!(Buf::zeroed(3).len(), 3);
    }

    #[test]
    fn overwritten_buffers_have_the_requested_length_whatever_was_cached() {
        // Other tests share the cache, so only lengths and fresh zeros are asserted.
        for n in [MIN_CACHED + 11, MIN_CACHED + 3, 5] {
            let mut a = Buf::overwritten(n);
            assert_eq!(a.len(), n);
            a.iter_mut().for_each(|v| *v = 4.0);
        }
        assert_eq!(
            &Buf::overwritten(7)[..],
            &[0.0; 7],
            "small buffers are always fresh"
        );
        let grown = Buf::overwritten(2 * MIN_CACHED);
        assert_eq!(grown.len(), 2 * MIN_CACHED);
    }

    #[test]
    fn buffers_start_on_a_cache_line() {
        for n in [1, 5, MIN_CACHED - 1, MIN_CACHED + 13, 3 * MIN_CACHED] {
            for b in [
                Buf::zeroed(n),
                Buf::overwritten(n),
                Buf::copy_of(&vec![1.5; n]),
            ] {
                assert_eq!(b.as_ptr() as usize % 64, 0, "{n} floats");
                assert_eq!(b.len(), n);
            }
        }
        let v: Vec<f32> = (0..100).map(|i| i as f32).collect();
        let b = Buf::copy_of(&v);
        assert_eq!(b.into_vec(), v, "into_vec returns the window");
    }
}
