//! PointCloud2 field layouts (spec/io.md 2.5): the fuzzer's bytes choose dimensions, steps,
//! endianness and the fields (names, offsets, datatypes, counts) of a well-formed message, so
//! the layout checks and the per-point reads are reached far more often than through raw
//! message bytes (target `ros_message` covers those).
#![no_main]

use dcomplete_fuzz::Cursor;
use dcomplete_io::ros::{decode_point_cloud2, Wire};
use libfuzzer_sys::fuzz_target;

/// Field names the decoder looks for, plus two it must ignore.
const NAMES: [&str; 6] = ["x", "y", "z", "intensity", "rgb", ""];

/// Serializes in either wire: CDR (little-endian, aligned from after the encapsulation
/// header) or ROS 1 (packed).
struct Writer {
    out: Vec<u8>,
    wire: Wire,
}

impl Writer {
    fn new(wire: Wire) -> Self {
        let out = match wire {
            Wire::Cdr => vec![0, 1, 0, 0],
            Wire::Ros1 => Vec::new(),
        };
        Writer { out, wire }
    }

    fn u8(&mut self, v: u8) {
        self.out.push(v);
    }

    fn u32(&mut self, v: u32) {
        if self.wire == Wire::Cdr {
            while !(self.out.len() - 4).is_multiple_of(4) {
                self.out.push(0);
            }
        }
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    fn string(&mut self, s: &str) {
        match self.wire {
            Wire::Cdr => {
                self.u32(s.len() as u32 + 1);
                self.out.extend_from_slice(s.as_bytes());
                self.out.push(0);
            }
            Wire::Ros1 => {
                self.u32(s.len() as u32);
                self.out.extend_from_slice(s.as_bytes());
            }
        }
    }
}

/// A dimension: small most of the time, a full u32 when the flag asks for extremes.
fn dim(c: &mut Cursor<'_>, huge: bool) -> u32 {
    if huge {
        c.u32()
    } else {
        u32::from(c.u8())
    }
}

fuzz_target!(|data: &[u8]| {
    let mut c = Cursor::new(data);
    let flags = c.u8();
    let wire = if flags & 1 == 0 {
        Wire::Cdr
    } else {
        Wire::Ros1
    };
    let huge = flags & 2 != 0;
    let mut w = Writer::new(wire);
    if wire == Wire::Ros1 {
        w.u32(0); // header.seq
    }
    w.u32(1_700_000_000); // stamp sec
    w.u32(0); // stamp nsec
    w.string("lidar");
    let height = dim(&mut c, huge);
    let width = dim(&mut c, huge);
    w.u32(height);
    w.u32(width);
    let n_fields = c.u8() % 6;
    w.u32(u32::from(n_fields));
    for _ in 0..n_fields {
        w.string(NAMES[usize::from(c.u8()) % NAMES.len()]);
        let offset = dim(&mut c, huge);
        w.u32(offset);
        w.u8(c.u8() % 10); // datatype, 1..=8 valid
        w.u32(u32::from(c.u8() % 3)); // count
    }
    w.u8(flags >> 2 & 1); // is_bigendian
    let point_step = dim(&mut c, huge);
    let row_step = dim(&mut c, huge);
    w.u32(point_step);
    w.u32(row_step);
    let payload = c.rest();
    w.u32(payload.len() as u32);
    w.out.extend_from_slice(payload);
    w.u8(flags >> 3 & 1); // is_dense
    let _ = decode_point_cloud2(&w.out, wire);
});
