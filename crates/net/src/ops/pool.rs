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

static FREE: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// A zero-initialised f32 buffer whose storage goes back to the cache when dropped.
#[derive(Debug, Default, PartialEq)]
pub(crate) struct Buf(Vec<f32>);

impl Buf {
    /// `len` zeros, reusing a cached buffer of a fitting capacity when there is one.
    pub fn zeroed(len: usize) -> Buf {
        match Self::recycled(len) {
            Some(mut v) => {
                v.clear();
                v.resize(len, 0.0);
                Buf(v)
            }
            None => Buf(vec![0.0; len]),
        }
    }

    /// `len` values for a caller that overwrites all of them (or never reads the rest): a
    /// recycled buffer keeps its stale contents instead of being cleared, which saves a
    /// memset of every activation per forward pass; fresh storage is zeroed.
    pub fn overwritten(len: usize) -> Buf {
        match Self::recycled(len) {
            Some(mut v) => {
                if v.len() >= len {
                    v.truncate(len);
                } else {
                    v.resize(len, 0.0);
                }
                Buf(v)
            }
            None => Buf(vec![0.0; len]),
        }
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

    /// Takes the storage out (it is then not recycled).
    pub fn into_vec(mut self) -> Vec<f32> {
        std::mem::take(&mut self.0)
    }
}

impl From<Vec<f32>> for Buf {
    fn from(v: Vec<f32>) -> Buf {
        Buf(v)
    }
}

impl Clone for Buf {
    fn clone(&self) -> Buf {
        Buf::copy_of(self)
    }
}

impl Deref for Buf {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl DerefMut for Buf {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        if self.0.capacity() < MIN_CACHED {
            return;
        }
        if let Ok(mut free) = FREE.lock() {
            let cached: usize = free.iter().map(Vec::capacity).sum();
            if free.len() < MAX_BUFFERS && cached + self.0.capacity() <= MAX_CACHED_FLOATS {
                free.push(std::mem::take(&mut self.0));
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
}
