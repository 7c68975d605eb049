//! Named f32 weight tensors with string metadata, read from safetensors, and the
//! shape-checked, prefix-scoped lookup the network loader uses.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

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

impl WeightMap {
    /// Reads a safetensors file; F32, F16 and BF16 tensors are converted to f32.
    pub fn read_safetensors(path: &Path) -> Result<WeightMap> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_safetensors_bytes(&bytes, &path.display().to_string())
    }

    /// Parses safetensors bytes; `name` identifies the buffer in error messages.
    pub fn from_safetensors_bytes(bytes: &[u8], name: &str) -> Result<WeightMap> {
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
