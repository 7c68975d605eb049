//! Byte-level readers and writers for the two ROS wire formats (spec/io.md 2.3).
//!
//! CDR (ROS 2): 4-byte encapsulation header, primitives aligned to their size relative to the
//! first byte after the header, strings carry a terminating NUL. ROS 1: little-endian, packed,
//! strings without NUL. Every read is bounds-checked; nothing here can panic on message bytes.

use super::DecodeError;

/// The wire format of a channel, from its MCAP `message_encoding`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// `cdr`: ROS 2 plain CDR (XCDR1).
    Cdr,
    /// `ros1`: ROS 1 serialization.
    Ros1,
}

/// Bounds-checked cursor over one message's bytes.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Offset that alignment is relative to (4 for CDR, unused for ROS 1).
    origin: usize,
    big_endian: bool,
    wire: Wire,
}

impl<'a> Reader<'a> {
    /// Starts reading a message; for CDR this checks and consumes the encapsulation header.
    pub(crate) fn new(buf: &'a [u8], wire: Wire) -> Result<Self, DecodeError> {
        match wire {
            Wire::Ros1 => Ok(Reader {
                buf,
                pos: 0,
                origin: 0,
                big_endian: false,
                wire,
            }),
            Wire::Cdr => {
                let header = buf.get(..4).ok_or(DecodeError::Truncated {
                    field: "CDR encapsulation header",
                    need: 4,
                    at: 0,
                    len: buf.len(),
                })?;
                let big_endian = match (header[0], header[1]) {
                    (0x00, 0x01) => false,
                    (0x00, 0x00) => true,
                    (a, b) => return Err(DecodeError::Encapsulation(a, b)),
                };
                Ok(Reader {
                    buf,
                    pos: 4,
                    origin: 4,
                    big_endian,
                    wire,
                })
            }
        }
    }

    pub(crate) fn wire(&self) -> Wire {
        self.wire
    }

    /// Bytes not yet read.
    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn align(&mut self, n: usize, field: &'static str) -> Result<(), DecodeError> {
        if self.wire == Wire::Ros1 {
            return Ok(());
        }
        let rel = self.pos - self.origin;
        let pad = (n - rel % n) % n;
        self.take(pad, field).map(|_| ())
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        if n > self.remaining() {
            return Err(DecodeError::Truncated {
                field,
                need: n,
                at: self.pos,
                len: self.buf.len(),
            });
        }
        let out = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn fixed<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        self.align(N, field)?;
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N, field)?);
        if self.big_endian {
            b.reverse();
        }
        Ok(b)
    }

    pub(crate) fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.take(1, field)?[0])
    }

    pub(crate) fn bool(&mut self, field: &'static str) -> Result<bool, DecodeError> {
        Ok(self.u8(field)? != 0)
    }

    pub(crate) fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.fixed(field)?))
    }

    pub(crate) fn i32(&mut self, field: &'static str) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.fixed(field)?))
    }

    pub(crate) fn f32(&mut self, field: &'static str) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.fixed(field)?))
    }

    pub(crate) fn f64(&mut self, field: &'static str) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.fixed(field)?))
    }

    /// A string: CDR counts and requires the terminating NUL (length 0 = empty), ROS 1 has none.
    pub(crate) fn string(&mut self, field: &'static str) -> Result<String, DecodeError> {
        let len = self.u32(field)? as usize;
        let bytes = self.take(len, field)?;
        let text = match self.wire {
            Wire::Ros1 => bytes,
            Wire::Cdr => match bytes.split_last() {
                None => bytes,
                Some((0, text)) => text,
                Some(_) => return Err(DecodeError::StringNotTerminated { field }),
            },
        };
        String::from_utf8(text.to_vec()).map_err(|_| DecodeError::Utf8 { field })
    }

    /// The element count of a sequence, checked against the bytes left so that a huge claimed
    /// count fails before anything is allocated (`min_elem_size` = smallest wire size of one
    /// element).
    pub(crate) fn seq_len(
        &mut self,
        field: &'static str,
        min_elem_size: usize,
    ) -> Result<usize, DecodeError> {
        let count = self.u32(field)? as usize;
        let need = count.saturating_mul(min_elem_size);
        if need > self.remaining() {
            return Err(DecodeError::CountTooLarge {
                field,
                count,
                remaining: self.remaining(),
            });
        }
        Ok(count)
    }

    /// A `uint8[]` sequence, borrowed.
    pub(crate) fn byte_seq(&mut self, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let len = self.seq_len(field, 1)?;
        self.take(len, field)
    }

    /// `float64[]`.
    pub(crate) fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, DecodeError> {
        let n = self.seq_len(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// `float32[]`.
    pub(crate) fn f32_seq(&mut self, field: &'static str) -> Result<Vec<f32>, DecodeError> {
        let n = self.seq_len(field, 4)?;
        (0..n).map(|_| self.f32(field)).collect()
    }

    /// `float64[N]`.
    pub(crate) fn f64_array<const N: usize>(
        &mut self,
        field: &'static str,
    ) -> Result<[f64; N], DecodeError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    /// A time stamp in ns: CDR `int32 sec, uint32 nanosec`; ROS 1 `uint32 secs, uint32 nsecs`.
    pub(crate) fn time(&mut self, field: &'static str) -> Result<i64, DecodeError> {
        let sec = match self.wire {
            Wire::Cdr => i64::from(self.i32(field)?),
            Wire::Ros1 => i64::from(self.u32(field)?),
        };
        let nsec = i64::from(self.u32(field)?);
        Ok(sec * 1_000_000_000 + nsec)
    }
}

/// Little-endian CDR writer (encapsulation `00 01 00 00`), the layout `--out-mcap` emits.
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    pub(crate) fn new() -> Self {
        CdrWriter {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }

    pub(crate) fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub(crate) fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    pub(crate) fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Sequence/string lengths are u32 on the wire; callers only pass in-memory lengths of
    /// messages that were themselves decoded from (or sized for) u32-counted fields.
    pub(crate) fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }

    pub(crate) fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.buf.extend_from_slice(b);
    }

    pub(crate) fn f64_seq(&mut self, v: &[f64]) {
        self.len(v.len());
        for &x in v {
            self.f64(x);
        }
    }

    pub(crate) fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_alignment_is_relative_to_byte_4() {
        // header, u8 at payload 0, 3 padding, u32 at payload 4, f64 at payload 8
        let mut b = vec![0, 1, 0, 0, 7, 0xAA, 0xBB, 0xCC];
        b.extend_from_slice(&5u32.to_le_bytes());
        b.extend_from_slice(&2.5f64.to_le_bytes());
        let mut r = Reader::new(&b, Wire::Cdr).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 5);
        assert_eq!(r.f64("c").unwrap(), 2.5);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn cdr_big_endian_header() {
        let b = [0, 0, 0, 0, 0, 0, 1, 2];
        let mut r = Reader::new(&b, Wire::Cdr).unwrap();
        assert_eq!(r.u32("x").unwrap(), 0x0102);
    }

    #[test]
    fn unsupported_encapsulations_fail() {
        for h in [[0u8, 2], [0, 3], [0, 6], [0, 0x0b], [1, 1]] {
            let b = [h[0], h[1], 0, 0, 0, 0, 0, 0];
            let e = Reader::new(&b, Wire::Cdr).err().unwrap();
            assert!(
                e.to_string().contains("unsupported CDR encapsulation"),
                "{e}"
            );
        }
        assert!(Reader::new(&[0, 1], Wire::Cdr).is_err());
    }

    #[test]
    fn strings_in_both_wires() {
        let cdr = [0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0];
        assert_eq!(
            Reader::new(&cdr, Wire::Cdr).unwrap().string("s").unwrap(),
            "ab"
        );
        let empty = [0, 1, 0, 0, 0, 0, 0, 0];
        assert_eq!(
            Reader::new(&empty, Wire::Cdr).unwrap().string("s").unwrap(),
            ""
        );
        let unterminated = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        assert!(Reader::new(&unterminated, Wire::Cdr)
            .unwrap()
            .string("s")
            .is_err());
        let ros1 = [2, 0, 0, 0, b'a', b'b'];
        assert_eq!(
            Reader::new(&ros1, Wire::Ros1).unwrap().string("s").unwrap(),
            "ab"
        );
        let bad_utf8 = [2, 0, 0, 0, 0xff, 0xfe];
        let e = Reader::new(&bad_utf8, Wire::Ros1)
            .unwrap()
            .string("name")
            .unwrap_err();
        assert!(e.to_string().contains("UTF-8"), "{e}");
    }

    #[test]
    fn huge_counts_and_lengths_fail_without_allocating() {
        let b = [0xff, 0xff, 0xff, 0xff, 1, 2, 3];
        let e = Reader::new(&b, Wire::Ros1)
            .unwrap()
            .f64_seq("d")
            .unwrap_err();
        assert!(e.to_string().contains("\"d\""), "{e}");
        assert!(Reader::new(&b, Wire::Ros1).unwrap().string("s").is_err());
        assert!(Reader::new(&b, Wire::Ros1)
            .unwrap()
            .byte_seq("data")
            .is_err());
        assert!(Reader::new(&b[..2], Wire::Ros1).unwrap().u32("x").is_err());
    }

    #[test]
    fn writer_output_reads_back() {
        let mut w = CdrWriter::new();
        w.u8(1);
        w.string("frame");
        w.f64_seq(&[1.5, -2.0]);
        w.bool(true);
        w.i32(-7);
        let b = w.finish();
        let mut r = Reader::new(&b, Wire::Cdr).unwrap();
        assert_eq!(r.u8("a").unwrap(), 1);
        assert_eq!(r.string("b").unwrap(), "frame");
        assert_eq!(r.f64_seq("c").unwrap(), vec![1.5, -2.0]);
        assert!(r.bool("d").unwrap());
        assert_eq!(r.i32("e").unwrap(), -7);
    }
}
