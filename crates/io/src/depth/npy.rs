//! NumPy `.npy` depth maps (spec/io.md 1.4).

use super::DepthMap;

const MAGIC: &[u8] = b"\x93NUMPY";

/// Encodes a W x H depth map as NPY 1.0, `<f4`, C order, shape (H, W): byte-identical to
/// `numpy.save` of a C-contiguous float32 array.
///
/// # Panics
/// If `depth.len() != width * height` (a caller bug, not file content).
pub fn encode_npy(width: usize, height: usize, depth: &[f32]) -> Vec<u8> {
    assert_eq!(depth.len(), width * height, "encode_npy: depth length");
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let unpadded = MAGIC.len() + 4 + header.len() + 1;
    header.extend(std::iter::repeat_n(
        ' ',
        unpadded.next_multiple_of(64) - unpadded,
    ));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * depth.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    // A (H, W) header is far below 64 KiB.
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for d in depth {
        out.extend_from_slice(&d.to_le_bytes());
    }
    out
}

/// Element type of the stored array.
#[derive(Debug, Clone, Copy)]
struct Dtype {
    size: usize,
    little_endian: bool,
}

/// Decodes an NPY file of versions 1.0, 2.0 or 3.0 holding f4 or f8 (either byte order),
/// C or Fortran order, shape (H, W), (H, W, 1) or (1, H, W).
pub(super) fn decode(bytes: &[u8]) -> Result<DepthMap, String> {
    let rest = bytes
        .strip_prefix(MAGIC)
        .ok_or_else(|| "not an NPY file (no \\x93NUMPY magic)".to_string())?;
    let (major, rest) = rest
        .split_first()
        .and_then(|(&major, rest)| rest.split_first().map(|(_, rest)| (major, rest)))
        .ok_or("truncated NPY preamble")?;
    let length_bytes = match major {
        1 => 2,
        2 | 3 => 4,
        _ => return Err(format!("unsupported NPY version {major}")),
    };
    if rest.len() < length_bytes {
        return Err("truncated NPY preamble".into());
    }
    let (length, rest) = rest.split_at(length_bytes);
    let header_len = length
        .iter()
        .rev()
        .fold(0usize, |acc, &b| (acc << 8) | usize::from(b));
    if rest.len() < header_len {
        return Err(format!("NPY header of {header_len} bytes exceeds the file"));
    }
    let (header, data) = rest.split_at(header_len);
    let header = std::str::from_utf8(header).map_err(|_| "NPY header is not text")?;
    let bad = |what: &str| format!("unsupported NPY header ({what}): {}", header.trim_end());
    let fields = dict::parse(header).ok_or_else(|| bad("not a dictionary"))?;

    let dtype = match fields.descr.as_str() {
        "<f4" => Dtype {
            size: 4,
            little_endian: true,
        },
        ">f4" => Dtype {
            size: 4,
            little_endian: false,
        },
        "<f8" => Dtype {
            size: 8,
            little_endian: true,
        },
        ">f8" => Dtype {
            size: 8,
            little_endian: false,
        },
        _ => return Err(bad("descr must be <f4, >f4, <f8 or >f8")),
    };
    let (height, width) = match fields.shape[..] {
        [h, w] | [h, w, 1] | [1, h, w] => (h, w),
        _ => return Err(bad("shape must be (H, W), (H, W, 1) or (1, H, W)")),
    };
    super::check_size(width, height)?;
    let count = width * height;
    let needed = count * dtype.size;
    if data.len() < needed {
        return Err(format!(
            "NPY data holds {} bytes, the header needs {needed}",
            data.len()
        ));
    }
    let values: Vec<f32> = data[..needed]
        .chunks_exact(dtype.size)
        .map(|c| sample(c, dtype))
        .collect();
    let data = if fields.fortran_order {
        // Element (v, u) sits at u * H + v.
        (0..count)
            .map(|i| values[(i % width) * height + i / width])
            .collect()
    } else {
        values
    };
    Ok(DepthMap {
        width,
        height,
        data,
        warnings: Vec::new(),
    })
}

/// One stored element converted to f32.
fn sample(bytes: &[u8], dtype: Dtype) -> f32 {
    let mut raw = [0u8; 8];
    raw[..bytes.len()].copy_from_slice(bytes);
    if !dtype.little_endian {
        raw[..bytes.len()].reverse();
    }
    match dtype.size {
        4 => f32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]),
        _ => f64::from_le_bytes(raw) as f32,
    }
}

/// The small subset of Python literal syntax NPY headers use.
mod dict {
    /// The three keys an NPY header must have.
    pub(super) struct Fields {
        pub descr: String,
        pub fortran_order: bool,
        pub shape: Vec<usize>,
    }

    enum Literal {
        Str(String),
        Bool(bool),
        Tuple(Vec<usize>),
    }

    /// Parses `{'descr': '<f4', 'fortran_order': False, 'shape': (5, 7), }` (any order,
    /// any spacing, either quote); `None` if it is not such a dictionary.
    pub(super) fn parse(text: &str) -> Option<Fields> {
        let mut p = Parser { rest: text.trim() };
        p.eat('{')?;
        let (mut descr, mut fortran, mut shape) = (None, None, None);
        loop {
            if p.eat('}').is_some() {
                break;
            }
            let key = p.string()?;
            p.eat(':')?;
            match (key.as_str(), p.literal()?) {
                ("descr", Literal::Str(s)) => descr = Some(s),
                ("fortran_order", Literal::Bool(b)) => fortran = Some(b),
                ("shape", Literal::Tuple(t)) => shape = Some(t),
                _ => return None,
            }
            if p.eat(',').is_none() {
                p.eat('}')?;
                break;
            }
        }
        p.rest.is_empty().then_some(())?;
        Some(Fields {
            descr: descr?,
            fortran_order: fortran?,
            shape: shape?,
        })
    }

    struct Parser<'a> {
        rest: &'a str,
    }

    impl Parser<'_> {
        fn eat(&mut self, c: char) -> Option<()> {
            self.rest = self.rest.trim_start().strip_prefix(c)?.trim_start();
            Some(())
        }

        fn string(&mut self) -> Option<String> {
            let quote = self
                .rest
                .chars()
                .next()
                .filter(|&q| q == '\'' || q == '"')?;
            let body = &self.rest[1..];
            let end = body.find(quote)?;
            self.rest = body[end + 1..].trim_start();
            Some(body[..end].to_string())
        }

        fn literal(&mut self) -> Option<Literal> {
            if self.rest.starts_with(['\'', '"']) {
                return self.string().map(Literal::Str);
            }
            for (word, value) in [("True", true), ("False", false)] {
                if let Some(rest) = self.rest.strip_prefix(word) {
                    self.rest = rest.trim_start();
                    return Some(Literal::Bool(value));
                }
            }
            self.eat('(')?;
            let mut items = Vec::new();
            while self.eat(')').is_none() {
                let digits = self.rest.len()
                    - self
                        .rest
                        .trim_start_matches(|c: char| c.is_ascii_digit())
                        .len();
                items.push(self.rest[..digits].parse().ok()?);
                self.rest = self.rest[digits..].trim_start();
                if self.eat(',').is_none() {
                    self.eat(')')?;
                    break;
                }
            }
            Some(Literal::Tuple(items))
        }
    }
}
