//! sensor_msgs/PointCloud2 read by field name, offset and datatype (spec/io.md 2.5), and the
//! legacy sensor_msgs/PointCloud (2.6).

use super::msgs::{read_header, Header};
use super::wire::{Reader, Wire};
use super::DecodeError;

/// The x, y, z of a point cloud message, every point in message order (non-finite and zero
/// points included: replay counts them as drops).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    /// Stamp and points frame.
    pub header: Header,
    /// Coordinates converted to f64 as they are.
    pub points: Vec<[f64; 3]>,
}

/// One PointField; only x, y, z are used.
struct Field {
    name: String,
    offset: u32,
    datatype: u8,
}

/// Smallest wire size of a PointField (name length, offset, datatype, count).
const MIN_FIELD_BYTES: usize = 4 + 4 + 1 + 4;

fn datatype_size(datatype: u8) -> Option<u32> {
    match datatype {
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5..=7 => Some(4),
        8 => Some(8),
        _ => None,
    }
}

/// Where and how one coordinate is stored in a point.
#[derive(Clone, Copy)]
struct Coordinate {
    offset: usize,
    datatype: u8,
}

impl Coordinate {
    fn find(
        fields: &[Field],
        name: &'static str,
        point_step: u32,
    ) -> Result<Coordinate, DecodeError> {
        let field =
            fields
                .iter()
                .find(|f| f.name == name)
                .ok_or_else(|| DecodeError::MissingField {
                    name,
                    present: fields.iter().map(|f| f.name.clone()).collect(),
                })?;
        let size = datatype_size(field.datatype).ok_or(DecodeError::Datatype {
            field: name,
            datatype: field.datatype,
        })?;
        if u64::from(field.offset) + u64::from(size) > u64::from(point_step) {
            return Err(DecodeError::FieldBeyondStep {
                field: name,
                offset: field.offset,
                size,
                point_step,
            });
        }
        Ok(Coordinate {
            offset: field.offset as usize,
            datatype: field.datatype,
        })
    }

    /// Reads the value from a point's bytes; `point` holds at least offset + size bytes
    /// (checked by `find` against point_step and by the caller against the data length).
    fn read(self, point: &[u8], big_endian: bool) -> f64 {
        fn arr<const N: usize>(b: &[u8], big: bool) -> [u8; N] {
            let mut a = [0u8; N];
            a.copy_from_slice(&b[..N]);
            if big {
                a.reverse();
            }
            a
        }
        let b = &point[self.offset..];
        match self.datatype {
            1 => f64::from(b[0] as i8),
            2 => f64::from(b[0]),
            3 => f64::from(i16::from_le_bytes(arr(b, big_endian))),
            4 => f64::from(u16::from_le_bytes(arr(b, big_endian))),
            5 => f64::from(i32::from_le_bytes(arr(b, big_endian))),
            6 => f64::from(u32::from_le_bytes(arr(b, big_endian))),
            7 => f64::from(f32::from_le_bytes(arr(b, big_endian))),
            _ => f64::from_le_bytes(arr(b, big_endian)),
        }
    }
}

/// Decodes a sensor_msgs/PointCloud2 to its x, y, z.
pub fn decode_point_cloud2(data: &[u8], wire: Wire) -> Result<PointCloud, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    let header = read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let n_fields = r.seq_len("fields", MIN_FIELD_BYTES)?;
    let mut fields = Vec::with_capacity(n_fields);
    for _ in 0..n_fields {
        let name = r.string("fields.name")?;
        let offset = r.u32("fields.offset")?;
        let datatype = r.u8("fields.datatype")?;
        r.u32("fields.count")?;
        fields.push(Field {
            name,
            offset,
            datatype,
        });
    }
    let big_endian = r.bool("is_bigendian")?;
    let point_step = r.u32("point_step")?;
    let row_step = r.u32("row_step")?;
    let cloud = r.byte_seq("data")?;
    r.bool("is_dense")?;

    let coords = [
        Coordinate::find(&fields, "x", point_step)?,
        Coordinate::find(&fields, "y", point_step)?,
        Coordinate::find(&fields, "z", point_step)?,
    ];
    if width == 0 || height == 0 {
        return Ok(PointCloud {
            header,
            points: Vec::new(),
        });
    }
    if point_step == 0 {
        return Err(DecodeError::Layout(format!(
            "point_step 0 with width {width}"
        )));
    }
    let row_bytes = u64::from(width) * u64::from(point_step);
    if height > 1 && u64::from(row_step) < row_bytes {
        return Err(DecodeError::Layout(format!(
            "row_step {row_step} < width {width} * point_step {point_step}"
        )));
    }
    let need = u64::from(height - 1) * u64::from(row_step) + row_bytes;
    if (cloud.len() as u64) < need {
        return Err(DecodeError::Layout(format!(
            "data has {} bytes, height {height} x width {width} (point_step {point_step}, \
             row_step {row_step}) needs {need}",
            cloud.len()
        )));
    }
    // `need` fits in the data, so every index below is in bounds and the count is bounded by
    // the message size.
    let (step, rstride) = (point_step as usize, row_step as usize);
    let mut points = Vec::with_capacity(height as usize * width as usize);
    for row in 0..height as usize {
        for col in 0..width as usize {
            let start = row * rstride + col * step;
            let point = &cloud[start..start + step];
            points.push(coords.map(|c| c.read(point, big_endian)));
        }
    }
    Ok(PointCloud { header, points })
}

/// Decodes a legacy sensor_msgs/PointCloud; its channels are validated and ignored.
pub fn decode_point_cloud(data: &[u8], wire: Wire) -> Result<PointCloud, DecodeError> {
    let mut r = Reader::new(data, wire)?;
    let header = read_header(&mut r)?;
    let n = r.seq_len("points", 12)?;
    let mut points = Vec::with_capacity(n);
    for _ in 0..n {
        let x = r.f32("points.x")?;
        let y = r.f32("points.y")?;
        let z = r.f32("points.z")?;
        points.push([f64::from(x), f64::from(y), f64::from(z)]);
    }
    let n_channels = r.seq_len("channels", 8)?;
    for _ in 0..n_channels {
        r.string("channels.name")?;
        r.f32_seq("channels.values")?;
    }
    Ok(PointCloud { header, points })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::wire::CdrWriter;

    /// A CDR PointCloud2 with the given fields (name, offset, datatype) and raw data.
    fn cloud(
        fields: &[(&str, u32, u8)],
        dims: (u32, u32),
        big_endian: bool,
        point_step: u32,
        row_step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(5);
        w.u32(6);
        w.string("radar");
        w.u32(dims.0);
        w.u32(dims.1);
        w.len(fields.len());
        for &(name, offset, datatype) in fields {
            w.string(name);
            w.u32(offset);
            w.u8(datatype);
            w.u32(1);
        }
        w.bool(big_endian);
        w.u32(point_step);
        w.u32(row_step);
        w.bytes(data);
        w.bool(true);
        w.finish()
    }

    #[test]
    fn packed_unaligned_layout_with_mixed_types() {
        // x f32 @1, y f64 @5, z i16 @13 (step 15: every value unaligned), 2 rows of 2 points
        // with 3 bytes of row padding
        let (step, row_step) = (15u32, 33u32);
        let pts = [
            [1.5f32, 2.25, 3.0],
            [-4.0, 5.5, -6.0],
            [7.0, 8.0, 9.0],
            [0.0, 0.0, 0.0],
        ];
        let mut data = vec![0xEEu8; (row_step + 2 * step) as usize];
        for (i, p) in pts.iter().enumerate() {
            let start = (i / 2) * row_step as usize + (i % 2) * step as usize;
            data[start + 1..start + 5].copy_from_slice(&p[0].to_le_bytes());
            data[start + 5..start + 13].copy_from_slice(&f64::from(p[1]).to_le_bytes());
            data[start + 13..start + 15].copy_from_slice(&(p[2] as i16).to_le_bytes());
        }
        let fields = [("intensity", 0, 2), ("x", 1, 7), ("y", 5, 8), ("z", 13, 3)];
        let msg = cloud(&fields, (2, 2), false, step, row_step, &data);
        let pc = decode_point_cloud2(&msg, Wire::Cdr).unwrap();
        let want: Vec<[f64; 3]> = pts.iter().map(|p| p.map(f64::from)).collect();
        assert_eq!(pc.points, want);
        assert_eq!(pc.header.stamp_ns, 5_000_000_006);
    }

    #[test]
    fn big_endian_and_all_integer_types() {
        for (dt, bytes) in [
            (1u8, vec![0xFEu8]),
            (2, vec![0xFE]),
            (3, vec![0xFF, 0xFE]),
            (4, vec![0xFF, 0xFE]),
            (5, vec![0xFF, 0xFF, 0xFF, 0xFE]),
            (6, vec![0x00, 0x00, 0x01, 0x00]),
            (7, 1.5f32.to_be_bytes().to_vec()),
            (8, (-2.5f64).to_be_bytes().to_vec()),
        ] {
            let size = bytes.len() as u32;
            let mut data = Vec::new();
            for _ in 0..3 {
                data.extend_from_slice(&bytes);
            }
            let fields = [("x", 0, dt), ("y", size, dt), ("z", 2 * size, dt)];
            let msg = cloud(&fields, (1, 1), true, 3 * size, 0, &data);
            let v = decode_point_cloud2(&msg, Wire::Cdr).unwrap().points[0][0];
            let want = match dt {
                1 => -2.0,
                2 => 254.0,
                3 => -2.0,
                4 => 65534.0,
                5 => -2.0,
                6 => 256.0,
                7 => 1.5,
                _ => -2.5,
            };
            assert_eq!(v, want, "datatype {dt}");
        }
    }

    #[test]
    fn layout_errors() {
        let xyz = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)];
        let data = vec![0u8; 64];
        let err = |fields: &[(&str, u32, u8)], dims, step, row, data: &[u8]| {
            decode_point_cloud2(&cloud(fields, dims, false, step, row, data), Wire::Cdr)
                .unwrap_err()
                .to_string()
        };
        let e = err(
            &[("x", 0, 7), ("y", 4, 7), ("z", 30, 7)],
            (1, 2),
            32,
            64,
            &data,
        );
        assert_eq!(e, "field \"z\": offset 30 + 4 bytes exceeds point_step 32");
        let e = err(
            &[("x", 0, 7), ("y", 4, 7), ("intensity", 8, 7)],
            (1, 2),
            32,
            64,
            &data,
        );
        assert_eq!(e, "field \"z\" missing (fields present: x, y, intensity)");
        assert!(err(
            &[("x", 0, 9), ("y", 4, 7), ("z", 8, 7)],
            (1, 1),
            16,
            16,
            &data
        )
        .contains("datatype 9"));
        assert!(err(&xyz, (1, 3), 32, 96, &data).contains("needs 96"));
        assert!(err(&xyz, (2, 2), 16, 16, &data).contains("row_step 16"));
        assert!(err(&xyz, (1, 1), 0, 0, &data).contains("exceeds point_step 0"));
        // huge dimensions are refused by the data-length check before any allocation
        assert!(err(&xyz, (1, u32::MAX), 16, 0, &data).contains("needs"));
        assert!(err(&xyz, (u32::MAX, 1), 16, 16, &data).contains("needs"));
        assert!(err(&xyz, (u32::MAX, u32::MAX), 16, u32::MAX, &data).contains("row_step"));
    }

    #[test]
    fn empty_clouds_and_row_step_zero_with_one_row() {
        let xyz = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)];
        let msg = cloud(&xyz, (1, 0), false, 32, 0, &[]);
        assert!(decode_point_cloud2(&msg, Wire::Cdr)
            .unwrap()
            .points
            .is_empty());
        let mut data = Vec::new();
        for v in [1.0f32, 2.0, 3.0] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let msg = cloud(&xyz, (1, 1), false, 12, 0, &data);
        assert_eq!(
            decode_point_cloud2(&msg, Wire::Cdr).unwrap().points,
            vec![[1.0, 2.0, 3.0]]
        );
    }

    #[test]
    fn truncated_clouds_never_panic() {
        let xyz = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)];
        let msg = cloud(&xyz, (1, 2), false, 12, 24, &[0u8; 24]);
        assert!(decode_point_cloud2(&msg, Wire::Cdr).is_ok());
        for cut in 0..msg.len() {
            assert!(
                decode_point_cloud2(&msg[..cut], Wire::Cdr).is_err(),
                "cut {cut}"
            );
        }
    }

    #[test]
    fn legacy_point_cloud_ros1() {
        let mut b = Vec::new();
        b.extend_from_slice(&[0u8; 12]); // seq, secs, nsecs
        b.extend_from_slice(&1u32.to_le_bytes());
        b.push(b'r');
        b.extend_from_slice(&2u32.to_le_bytes());
        for v in [1.0f32, 2.0, 3.0, f32::NAN, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&1u32.to_le_bytes());
        b.push(b'i');
        b.extend_from_slice(&2u32.to_le_bytes());
        b.extend_from_slice(&[0u8; 8]);
        let pc = decode_point_cloud(&b, Wire::Ros1).unwrap();
        assert_eq!(pc.points.len(), 2);
        assert_eq!(pc.points[0], [1.0, 2.0, 3.0]);
        assert!(pc.points[1][0].is_nan());
        assert_eq!(pc.header.frame_id, "r");
        for cut in 0..b.len() {
            assert!(
                decode_point_cloud(&b[..cut], Wire::Ros1).is_err(),
                "cut {cut}"
            );
        }
    }
}
