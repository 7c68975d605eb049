//! Named f32 tensors that remember the dtype they were stored in, as every reader produces them.

use std::collections::BTreeMap;

/// Element type of a stored tensor; the only three that dcomplete accepts (spec 2.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub enum DType {
    /// IEEE binary32.
    F32,
    /// IEEE binary16.
    F16,
    /// bfloat16.
    BF16,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
        }
    }

    /// The safetensors name (`F32`, `F16`, `BF16`).
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "F32",
            DType::F16 => "F16",
            DType::BF16 => "BF16",
        }
    }

    /// Decodes one element from its bytes (`bytes.len() == self.size()`), exactly.
    fn decode(self, bytes: &[u8], little_endian: bool) -> f32 {
        let b2 = |b: &[u8]| {
            let a = [b[0], b[1]];
            if little_endian {
                u16::from_le_bytes(a)
            } else {
                u16::from_be_bytes(a)
            }
        };
        match self {
            DType::F32 => {
                let a = [bytes[0], bytes[1], bytes[2], bytes[3]];
                if little_endian {
                    f32::from_le_bytes(a)
                } else {
                    f32::from_be_bytes(a)
                }
            }
            DType::F16 => half::f16::from_bits(b2(bytes)).to_f32(),
            DType::BF16 => half::bf16::from_bits(b2(bytes)).to_f32(),
        }
    }

    /// Decodes a whole buffer whose length is a multiple of `self.size()`.
    pub(crate) fn decode_all(self, bytes: &[u8], little_endian: bool) -> Vec<f32> {
        bytes
            .chunks_exact(self.size())
            .map(|c| self.decode(c, little_endian))
            .collect()
    }

    /// Little-endian bytes of `values` in this dtype. Exact for values decoded from this dtype.
    pub(crate) fn encode_all(self, values: &[f32]) -> Vec<u8> {
        let mut out = Vec::with_capacity(values.len() * self.size());
        for &v in values {
            match self {
                DType::F32 => out.extend_from_slice(&v.to_le_bytes()),
                DType::F16 => out.extend_from_slice(&half::f16::from_f32(v).to_le_bytes()),
                DType::BF16 => out.extend_from_slice(&half::bf16::from_f32(v).to_le_bytes()),
            }
        }
        out
    }
}

/// One tensor: row-major f32 values plus the dtype they were decoded from.
#[derive(Clone, Debug, PartialEq)]
pub struct RawTensor {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Stored element type (every value is exactly representable in it).
    pub dtype: DType,
    /// `shape.iter().product()` values, row-major.
    pub data: Vec<f32>,
}

/// Tensors by name plus the file's string metadata.
#[derive(Clone, Debug, Default)]
pub struct RawWeights {
    /// Tensors by key.
    pub tensors: BTreeMap<String, RawTensor>,
    /// Safetensors `__metadata__` (empty for `.pth`).
    pub metadata: BTreeMap<String, String>,
}

impl RawWeights {
    /// The network crate's weight map (f32 only; dtypes are dropped).
    pub fn to_weight_map(&self) -> Result<dcomplete_net::WeightMap, dcomplete_net::Error> {
        let mut tensors = BTreeMap::new();
        for (name, t) in &self.tensors {
            tensors.insert(
                name.clone(),
                dcomplete_net::Tensor::new(t.shape.clone(), t.data.clone())?,
            );
        }
        Ok(dcomplete_net::WeightMap {
            tensors,
            metadata: self.metadata.clone(),
        })
    }

    /// Total number of values over all tensors.
    pub fn parameter_count(&self) -> usize {
        self.tensors.values().map(|t| t.data.len()).sum()
    }

    /// Distinct dtypes with the number of tensors of each.
    pub fn dtype_counts(&self) -> BTreeMap<DType, usize> {
        let mut counts = BTreeMap::new();
        for t in self.tensors.values() {
            *counts.entry(t.dtype).or_insert(0) += 1;
        }
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_matches_half_crate_and_byte_order() {
        let v = [1.5f32, -0.0, 65504.0, 2.0f32.powi(-24)];
        for dt in [DType::F32, DType::F16, DType::BF16] {
            let bytes = dt.encode_all(&v);
            let back = dt.decode_all(&bytes, true);
            let expect: Vec<f32> = match dt {
                DType::F32 => v.to_vec(),
                DType::F16 => v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect(),
                DType::BF16 => v
                    .iter()
                    .map(|&x| half::bf16::from_f32(x).to_f32())
                    .collect(),
            };
            assert_eq!(
                back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                expect.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{dt:?}"
            );
            let swapped: Vec<u8> = bytes
                .chunks_exact(dt.size())
                .flat_map(|c| c.iter().rev().copied().collect::<Vec<_>>())
                .collect();
            assert_eq!(dt.decode_all(&swapped, false), back, "{dt:?} big-endian");
        }
    }
}
