//! safetensors files: read with their dtypes and metadata, and written atomically.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::raw::{DType, RawTensor, RawWeights};
use crate::Error;

/// Decodes a safetensors file held in `bytes` (`path` names it in errors).
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<RawWeights, Error> {
    // Our own table check first: its errors name the tensor and the field.
    dcomplete_net::WeightMap::check_safetensors_table(bytes)
        .map_err(|r| Error::format(path, format!("not a valid safetensors file: {r}")))?;
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
    let (_, header) = SafeTensors::read_metadata(bytes)
        .map_err(|e| Error::format(path, format!("not a valid safetensors file: {e}")))?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .as_ref()
        .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default();
    let mut tensors = BTreeMap::new();
    for (name, view) in st.tensors() {
        let dtype = match view.dtype() {
            Dtype::F32 => DType::F32,
            Dtype::F16 => DType::F16,
            Dtype::BF16 => DType::BF16,
            other => {
                return Err(Error::format(
                    path,
                    format!("tensor `{name}` has dtype {other:?}; accepted are F32, F16 and BF16"),
                ))
            }
        };
        // The crate has checked that shape, dtype and byte range agree.
        let data = dtype.decode_all(view.data(), true);
        tensors.insert(
            name,
            RawTensor {
                shape: view.shape().to_vec(),
                dtype,
                data,
            },
        );
    }
    Ok(RawWeights { tensors, metadata })
}

/// Writes `weights` (each tensor in its own dtype, exact by construction) with `metadata`
/// to `path` through a temporary file in the same directory and a rename.
pub(crate) fn write_atomic(
    tensors: &BTreeMap<String, RawTensor>,
    metadata: &BTreeMap<String, String>,
    path: &Path,
) -> Result<(), Error> {
    let encoded: Vec<(&str, DType, &[usize], Vec<u8>)> = tensors
        .iter()
        .map(|(k, t)| {
            (
                k.as_str(),
                t.dtype,
                t.shape.as_slice(),
                t.dtype.encode_all(&t.data),
            )
        })
        .collect();
    let mut views = Vec::with_capacity(encoded.len());
    for (name, dtype, shape, bytes) in &encoded {
        let dt = match dtype {
            DType::F32 => Dtype::F32,
            DType::F16 => Dtype::F16,
            DType::BF16 => Dtype::BF16,
        };
        let view = safetensors::tensor::TensorView::new(dt, shape.to_vec(), bytes)
            .map_err(|e| Error::format(path, format!("tensor `{name}`: {e}")))?;
        views.push((*name, view));
    }
    let info: HashMap<String, String> = metadata.clone().into_iter().collect();
    let bytes = safetensors::serialize(views, Some(info))
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
    write_file_atomic(path, &bytes)
}

/// Writes `bytes` to `path` via a temporary file in the same directory, then renames it.
pub(crate) fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| Error::io(dir, e))?;
    tmp.write_all(bytes)
        .and_then(|_| tmp.as_file().sync_all())
        .map_err(|e| Error::io(tmp.path(), e))?;
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}
