//! Named f32 weight tensors with string metadata, read from safetensors, and the
//! shape-checked, prefix-scoped lookup the network loader uses.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use safetensors::{Dtype, SafeTensors};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::Value;

use crate::error::{Error, Result};
use crate::tensor::{element_count, Tensor};

/// Named f32 tensors and string metadata, from any checkpoint format.
#[derive(Clone, Debug, Default)]
pub struct WeightMap {
    /// Tensors by name, converted to f32.
    pub tensors: BTreeMap<String, Tensor>,
    /// String metadata (safetensors `__metadata__`), unfiltered.
    pub metadata: BTreeMap<String, String>,
}

/// The `safetensors` crate's cap on the header length.
const MAX_HEADER_LEN: u64 = 100_000_000;

impl WeightMap {
    /// Reads a safetensors file; F32, F16 and BF16 tensors are converted to f32.
    pub fn read_safetensors(path: &Path) -> Result<WeightMap> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_safetensors_bytes(&bytes, &path.display().to_string())
    }

    /// Parses safetensors bytes; `name` identifies the buffer in error messages, which also
    /// name the tensor and the header field at fault.
    pub fn from_safetensors_bytes(bytes: &[u8], name: &str) -> Result<WeightMap> {
        Self::check_safetensors_table(bytes).map_err(|reason| Error::Safetensors {
            file: name.to_string(),
            reason,
        })?;
        let bad = |e: safetensors::SafeTensorError| Error::Safetensors {
            file: name.to_string(),
            reason: e.to_string(),
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(bad)?;
        let metadata = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        let file = SafeTensors::deserialize(bytes).map_err(bad)?;
        let mut tensors = BTreeMap::new();
        for (tensor_name, view) in file.iter() {
            let data = to_f32(view.dtype(), view.data(), view.shape(), name, tensor_name)?;
            let tensor = Tensor::new(view.shape().to_vec(), data)?;
            tensors.insert(tensor_name.to_string(), tensor);
        }
        Ok(WeightMap { tensors, metadata })
    }

    /// Checks the tensor table in the header of the safetensors file held in `bytes` as the
    /// `safetensors` crate does, but returns a reason naming the tensor and the field (the
    /// crate's errors do not), so every reader of safetensors calls it before the crate: each
    /// entry well-formed with a known dtype, its byte span `data_offsets` as long as shape x
    /// dtype size (overflow-checked, whole bytes) and inside the data, and the spans, in offset
    /// order, tiling the data from 0 to its end without gap or overlap. A header that is not a
    /// JSON object of a plausible length passes, for the crate to report (its errors for
    /// those name the header).
    pub fn check_safetensors_table(bytes: &[u8]) -> std::result::Result<(), String> {
        let Some((header, data_len)) = split_header(bytes) else {
            return Ok(());
        };
        let Ok(table) = serde_json::from_slice::<BTreeMap<String, Value>>(header) else {
            return Ok(());
        };
        let mut spans = Vec::with_capacity(table.len());
        for (tensor, entry) in &table {
            if tensor == "__metadata__" {
                continue;
            }
            let dtype_name: String = header_field(entry, tensor, "dtype")?;
            let shape: Vec<usize> = header_field(entry, tensor, "shape")?;
            let (start, end): (usize, usize) = header_field(entry, tensor, "data_offsets")?;
            let dtype = Dtype::deserialize(Value::String(dtype_name.clone()))
                .map_err(|_| format!("tensor `{tensor}`: unknown dtype {dtype_name:?}"))?;
            if end < start {
                return Err(format!(
                    "tensor `{tensor}`: data_offsets [{start}, {end}] end before they start"
                ));
            }
            if end > data_len {
                return Err(format!(
                    "tensor `{tensor}`: data_offsets [{start}, {end}] reach past the {data_len} \
                 bytes of tensor data"
                ));
            }
            let bits = element_count(&shape).and_then(|n| n.checked_mul(dtype.bitsize()));
            let Some(bits) = bits else {
                return Err(format!(
                    "tensor `{tensor}`: shape {shape:?} of {dtype:?} overflows"
                ));
            };
            if bits % 8 != 0 || bits / 8 != end - start {
                let size = if bits % 8 == 0 {
                    format!("{} bytes", bits / 8)
                } else {
                    format!("{bits} bits, not a whole number of bytes")
                };
                return Err(format!(
                    "tensor `{tensor}`: shape {shape:?} of {dtype:?} is {size}, but data_offsets \
                 [{start}, {end}] hold {} bytes",
                    end - start
                ));
            }
            spans.push((start, end, tensor.as_str()));
        }
        spans.sort();
        let mut covered = 0;
        let mut previous: Option<&str> = None;
        for &(start, end, tensor) in &spans {
            if start != covered {
                let problem = match previous {
                    None => "do not start at 0 (the first tensor's data must)".to_string(),
                    Some(p) if start < covered => format!("overlap `{p}`, which ends at {covered}"),
                    Some(p) => format!("leave a gap after `{p}`, which ends at {covered}"),
                };
                return Err(format!(
                    "tensor `{tensor}`: data_offsets [{start}, {end}] {problem}"
                ));
            }
            covered = end;
            previous = Some(tensor);
        }
        if covered != data_len {
            return Err(format!(
                "the tensors' data_offsets end at {covered}, but the file has {data_len} bytes of \
             tensor data"
            ));
        }
        Ok(())
    }
}

/// Field `key` of the table entry of `tensor`, or the reason it is missing or malformed.
fn header_field<T: DeserializeOwned>(
    entry: &Value,
    tensor: &str,
    key: &str,
) -> std::result::Result<T, String> {
    let value = entry
        .get(key)
        .ok_or_else(|| format!("tensor `{tensor}`: no `{key}` in its header entry"))?;
    T::deserialize(value).map_err(|e| format!("tensor `{tensor}`: `{key}`: {e}"))
}

/// The header bytes and the length of the data after them, if the length prefix is
/// plausible (within the file and the crate's cap).
fn split_header(bytes: &[u8]) -> Option<(&[u8], usize)> {
    let prefix: [u8; 8] = bytes.get(..8)?.try_into().ok()?;
    let len = u64::from_le_bytes(prefix);
    if len > MAX_HEADER_LEN {
        return None;
    }
    let end = 8 + usize::try_from(len).ok()?;
    Some((bytes.get(8..end)?, bytes.len() - end))
}

/// Decodes little-endian tensor bytes, checking their length against the shape.
fn to_f32(
    dtype: Dtype,
    bytes: &[u8],
    shape: &[usize],
    file: &str,
    tensor: &str,
) -> Result<Vec<f32>> {
    let width = match dtype {
        Dtype::F32 => 4,
        Dtype::F16 | Dtype::BF16 => 2,
        other => {
            return Err(Error::UnsupportedDtype {
                file: file.to_string(),
                tensor: tensor.to_string(),
                dtype: format!("{other:?}"),
            })
        }
    };
    let count = element_count(shape).and_then(|n| n.checked_mul(width));
    if count != Some(bytes.len()) {
        return Err(Error::Safetensors {
            file: file.to_string(),
            reason: format!(
                "tensor `{tensor}`: {} bytes do not match shape {shape:?} of {dtype:?}",
                bytes.len()
            ),
        });
    }
    Ok(match dtype {
        Dtype::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        Dtype::F16 => bytes
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        _ => bytes
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
    })
}

/// Hands out tensors of a [`WeightMap`] by name with a shape check, remembering which were
/// taken so that the leftovers can be reported as unexpected.
pub(crate) struct WeightReader {
    tensors: BTreeMap<String, Tensor>,
    parameters: usize,
}

impl WeightReader {
    pub(crate) fn new(tensors: BTreeMap<String, Tensor>) -> Self {
        WeightReader {
            tensors,
            parameters: 0,
        }
    }

    /// All tensor names still present.
    pub(crate) fn names(&self) -> BTreeSet<&str> {
        self.tensors.keys().map(String::as_str).collect()
    }

    /// Shape of a tensor still present.
    pub(crate) fn shape_of(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| t.shape())
    }

    /// A scope that prefixes every name with `prefix.`.
    pub(crate) fn pp(&mut self, prefix: &str) -> Scope<'_> {
        Scope {
            reader: self,
            prefix: format!("{prefix}."),
        }
    }

    fn take_optional(&mut self, name: &str, shape: &[usize]) -> Result<Option<Vec<f32>>> {
        let Some(tensor) = self.tensors.remove(name) else {
            return Ok(None);
        };
        if tensor.shape() != shape {
            return Err(Error::ShapeMismatch {
                tensor: name.to_string(),
                expected: shape.to_vec(),
                found: tensor.shape().to_vec(),
            });
        }
        self.parameters += tensor.len();
        Ok(Some(tensor.into_data()))
    }

    /// Fails on the first tensor nobody took; returns the number of parameters taken.
    pub(crate) fn finish(self) -> Result<usize> {
        if let Some((name, tensor)) = self.tensors.into_iter().next() {
            return Err(Error::UnexpectedTensor {
                tensor: name,
                shape: tensor.shape().to_vec(),
            });
        }
        Ok(self.parameters)
    }
}

/// A name prefix within a [`WeightReader`] (`vb.pp("blocks.3").get("attn.qkv.weight", ..)`).
pub(crate) struct Scope<'a> {
    reader: &'a mut WeightReader,
    prefix: String,
}

impl Scope<'_> {
    /// A nested scope `prefix.sub.`.
    pub(crate) fn pp(&mut self, sub: &str) -> Scope<'_> {
        Scope {
            prefix: format!("{}{sub}.", self.prefix),
            reader: self.reader,
        }
    }

    /// The tensor `prefix.name`, which must exist with exactly `shape`.
    pub(crate) fn get(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let full = format!("{}{name}", self.prefix);
        self.reader
            .take_optional(&full, shape)?
            .ok_or(Error::MissingTensor {
                tensor: full,
                expected: format!("{shape:?}"),
            })
    }

    /// The tensor `prefix.name` if present, shape-checked.
    pub(crate) fn get_optional(&mut self, name: &str, shape: &[usize]) -> Result<Option<Vec<f32>>> {
        let full = format!("{}{name}", self.prefix);
        self.reader.take_optional(&full, shape)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A safetensors file: header length, `header`, `data`.
    fn file(header: &str, data: &[u8]) -> Vec<u8> {
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        bytes
    }

    /// The error for a crafted file, which the `safetensors` crate (the reference reader)
    /// must reject too: the validation is never stricter than the format.
    fn error(header: &str, data: &[u8]) -> String {
        let bytes = file(header, data);
        assert!(
            SafeTensors::deserialize(&bytes).is_err(),
            "the safetensors crate accepts {header}"
        );
        WeightMap::from_safetensors_bytes(&bytes, "x.safetensors")
            .expect_err(header)
            .to_string()
    }

    fn assert_names(message: &str, parts: &[&str]) {
        for part in std::iter::once(&"x.safetensors").chain(parts) {
            assert!(message.contains(part), "{message:?} does not name {part:?}");
        }
    }

    #[test]
    fn valid_file_with_tensors_listed_out_of_offset_order_decodes() {
        let header = r#"{"__metadata__":{"k":"v"},
            "b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},
            "a":{"dtype":"F16","shape":[1,2],"data_offsets":[8,12]},
            "e":{"dtype":"BF16","shape":[0],"data_offsets":[12,12]}}"#;
        let mut data = Vec::new();
        data.extend_from_slice(&1.5f32.to_le_bytes());
        data.extend_from_slice(&(-2.0f32).to_le_bytes());
        // f16 0.5 and -1.0 by their bit patterns.
        data.extend_from_slice(&0x3800u16.to_le_bytes());
        data.extend_from_slice(&0xBC00u16.to_le_bytes());
        let map = WeightMap::from_safetensors_bytes(&file(header, &data), "x").unwrap();
        assert_eq!(map.tensors["b"].data(), [1.5, -2.0]);
        assert_eq!(map.tensors["a"].shape(), [1, 2]);
        assert_eq!(map.tensors["a"].data(), [0.5, -1.0]);
        assert!(map.tensors["e"].data().is_empty());
        assert_eq!(map.metadata["k"], "v");
    }

    #[test]
    fn shape_not_matching_the_span_names_tensor_shape_and_offsets() {
        let e = error(
            r#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
            &[0; 8],
        );
        assert_names(&e, &["`w`", "shape [3]", "12 bytes", "data_offsets [0, 8]"]);
    }

    #[test]
    fn shape_product_overflow_is_an_error_not_a_wrap() {
        // 2^32 x 2^32 elements wraps to 0 in u64, and 0 bytes is the span given.
        let e = error(
            r#"{"w":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,0]}}"#,
            &[],
        );
        assert_names(&e, &["`w`", "shape", "overflows"]);
    }

    #[test]
    fn sub_byte_dtype_needs_a_whole_number_of_bytes() {
        let e = error(
            r#"{"w":{"dtype":"F4","shape":[3],"data_offsets":[0,1]}}"#,
            &[0],
        );
        assert_names(&e, &["`w`", "12 bits", "not a whole number of bytes"]);
    }

    #[test]
    fn unknown_dtype_and_malformed_fields_name_tensor_and_field() {
        let cases = [
            (
                r#"{"w":{"dtype":"F33","shape":[1],"data_offsets":[0,4]}}"#,
                "dtype",
            ),
            (r#"{"w":{"dtype":"F32","data_offsets":[0,4]}}"#, "shape"),
            (
                r#"{"w":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}}"#,
                "shape",
            ),
            (
                r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[0]}}"#,
                "data_offsets",
            ),
            (
                r#"{"w":{"dtype":7,"shape":[1],"data_offsets":[0,4]}}"#,
                "dtype",
            ),
            (r#"{"w":[1,2]}"#, "dtype"),
        ];
        for (header, field) in cases {
            assert_names(&error(header, &[0; 4]), &["`w`", field]);
        }
    }

    #[test]
    fn offsets_reversed_or_past_the_data_name_the_tensor() {
        let e = error(
            r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[8,4]}}"#,
            &[0; 8],
        );
        assert_names(&e, &["`w`", "data_offsets [8, 4]", "before"]);
        let e = error(
            r#"{"w":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}}"#,
            &[0; 8],
        );
        assert_names(&e, &["`w`", "data_offsets [0, 16]", "past the 8 bytes"]);
    }

    #[test]
    fn spans_must_tile_the_data_without_gap_overlap_or_leftover() {
        let two = |a: [usize; 2], b: [usize; 2]| {
            format!(
                r#"{{"a":{{"dtype":"U8","shape":[{}],"data_offsets":[{},{}]}},
                    "b":{{"dtype":"U8","shape":[{}],"data_offsets":[{},{}]}}}}"#,
                a[1] - a[0],
                a[0],
                a[1],
                b[1] - b[0],
                b[0],
                b[1]
            )
        };
        let gap = error(&two([0, 4], [6, 8]), &[0; 8]);
        assert_names(&gap, &["`b`", "gap after `a`", "ends at 4"]);
        let overlap = error(&two([0, 4], [2, 8]), &[0; 8]);
        assert_names(&overlap, &["`b`", "overlap `a`"]);
        let late = error(&two([2, 4], [4, 8]), &[0; 8]);
        assert_names(&late, &["`a`", "start at 0"]);
        let leftover = error(&two([0, 4], [4, 6]), &[0; 8]);
        assert_names(&leftover, &["end at 6", "8 bytes of tensor data"]);
    }

    #[test]
    fn header_errors_without_a_tensor_come_from_the_crate_and_name_the_file() {
        for bytes in [
            file("not json", &[]),
            file("[1]", &[]),
            (1u64 << 40).to_le_bytes().to_vec(),
            vec![1, 2, 3],
        ] {
            let e = WeightMap::from_safetensors_bytes(&bytes, "x.safetensors")
                .unwrap_err()
                .to_string();
            assert_names(&e, &["not a valid safetensors file"]);
        }
    }

    #[test]
    fn known_but_unconverted_dtype_names_the_tensor() {
        let header = r#"{"w":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}}"#;
        let e = WeightMap::from_safetensors_bytes(&file(header, &[0; 8]), "x.safetensors")
            .unwrap_err()
            .to_string();
        assert_names(&e, &["w", "I64"]);
    }
}
