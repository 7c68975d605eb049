//! PyTorch `torch.save` files, decoded with the restricted pickle reader: zip archives
//! (`<name>/data.pkl`, `<name>/data/<key>` storages, `<name>/byteorder`) and the legacy
//! format of back-to-back pickles followed by the raw storages.

use std::collections::btree_map::Entry;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use crate::pickle::{self, PickleError, StorageType, TensorRef, Value};
use crate::raw::{DType, RawTensor, RawWeights};
use crate::Error;

/// Wrapper keys under which training scripts nest the state dict, tried in this order.
const WRAPPER_KEYS: &[&str] = &["state_dict", "model"];

/// The DataParallel / DistributedDataParallel key prefix, removed when every key has it.
const MODULE_PREFIX: &str = "module.";

/// How a legacy (non-zip) `torch.save` file starts: protocol 2, then LONG1 of 10 bytes (the
/// magic number 0x1950a86a20f9469cfc6c).
pub(crate) const LEGACY_MAGIC: &[u8] = b"\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19";

/// The first bytes of a zip archive (local file header).
pub(crate) const ZIP_MAGIC: &[u8] = b"PK\x03\x04";

/// Reads the state dict of a `torch.save` file held in `bytes` (`path` names it in errors):
/// a zip archive (torch >= 1.6) or the legacy format of back-to-back pickles.
pub(crate) fn read_pth(bytes: &[u8], path: &Path) -> Result<RawWeights, Error> {
    let tensors = if bytes.starts_with(ZIP_MAGIC) {
        read_zip(bytes, path)?
    } else if bytes.starts_with(LEGACY_MAGIC) {
        read_legacy(bytes, path)?
    } else {
        return Err(Error::format(
            path,
            "not a PyTorch checkpoint (neither a zip archive nor the legacy torch.save format)",
        ));
    };
    Ok(RawWeights {
        tensors,
        metadata: BTreeMap::new(),
    })
}

fn read_zip(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, RawTensor>, Error> {
    let mut archive = Archive::open(bytes, path)?;
    let pickle_bytes = archive.read(&format!("{}data.pkl", archive.prefix))?;
    let little_endian = match archive.read_optional(&format!("{}byteorder", archive.prefix))? {
        None => true,
        Some(b) if b == b"little" => true,
        Some(b) if b == b"big" => false,
        Some(b) => {
            return Err(Error::format(
                path,
                format!("byteorder record is {:?}", String::from_utf8_lossy(&b)),
            ))
        }
    };
    let root = run_pickle(&pickle_bytes, path, "data.pkl")?.value;
    let refs = strip_module_prefix(find_state_dict(&root, path)?);
    let mut storages: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let mut tensors = BTreeMap::new();
    for (name, r) in refs {
        let record = format!("{}data/{}", archive.prefix, r.storage.key);
        let storage = match storages.entry(r.storage.key.clone()) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(archive.read(&record)?),
        };
        let t = materialize(storage, &record, &name, &r, little_endian, path)?;
        insert_unique(&mut tensors, name, t, path)?;
    }
    Ok(tensors)
}

/// The legacy format: magic number, protocol version, system info, the object, the list of
/// storage keys, then each storage as an 8-byte element count and its raw bytes.
fn read_legacy(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, RawTensor>, Error> {
    let mut pos = LEGACY_MAGIC.len();
    if bytes.get(pos) != Some(&b'.') {
        return Err(Error::format(
            path,
            "legacy torch.save: malformed magic number",
        ));
    }
    pos += 1;
    let next = |what: &str, pos: &mut usize| -> Result<pickle::Pickle, Error> {
        let p = run_pickle(bytes.get(*pos..).unwrap_or(&[]), path, what)?;
        *pos += p.used;
        Ok(p)
    };
    let version = next("protocol version", &mut pos)?;
    if !matches!(version.value, Value::Int(1001)) {
        return Err(Error::format(
            path,
            "legacy torch.save: protocol version is not 1001",
        ));
    }
    let sys_info = next("system info", &mut pos)?;
    let little_endian = match &sys_info.value {
        Value::Dict(d) => !d.borrow().iter().any(
            |(k, v)| matches!((k, v), (Value::Str(k), Value::Bool(false)) if k == "little_endian"),
        ),
        _ => true,
    };
    let object = next("the pickled object", &mut pos)?;
    let refs = strip_module_prefix(find_state_dict(&object.value, path)?);
    let keys = next("storage keys", &mut pos)?;
    let Value::List(keys) = &keys.value else {
        return Err(Error::format(
            path,
            "legacy torch.save: storage keys are not a list",
        ));
    };
    // Walk the storages in file order; each one's element size comes from its record.
    let mut storages: BTreeMap<String, &[u8]> = BTreeMap::new();
    for key in keys.borrow().iter() {
        let Value::Str(key) = key else {
            return Err(Error::format(
                path,
                "legacy torch.save: a storage key is not a string",
            ));
        };
        let Some(ty) = object.storages.get(key) else {
            return Err(Error::format(
                path,
                format!("legacy torch.save: storage {key} has no record"),
            ));
        };
        let truncated = || {
            Error::format(
                path,
                format!("legacy torch.save: storage {key} is truncated"),
            )
        };
        let head = bytes.get(pos..pos + 8).ok_or_else(truncated)?;
        let mut count = [0u8; 8];
        count.copy_from_slice(head);
        let count = if little_endian {
            u64::from_le_bytes(count)
        } else {
            u64::from_be_bytes(count)
        };
        let len = usize::try_from(count)
            .ok()
            .and_then(|c| c.checked_mul(ty.elem_size))
            .ok_or_else(truncated)?;
        let data = bytes
            .get(pos + 8..)
            .and_then(|b| b.get(..len))
            .ok_or_else(truncated)?;
        pos += 8 + len;
        storages.insert(key.clone(), data);
    }
    let mut tensors = BTreeMap::new();
    for (name, r) in refs {
        let record = format!("storage {}", r.storage.key);
        let storage = storages.get(&r.storage.key).copied().ok_or_else(|| {
            Error::format(
                path,
                format!("tensor `{name}`: {record} is not in the file"),
            )
        })?;
        let t = materialize(storage, &record, &name, &r, little_endian, path)?;
        insert_unique(&mut tensors, name, t, path)?;
    }
    Ok(tensors)
}

/// Adds a tensor; a key seen twice (e.g. `w` and `module.w`) is an error, not an overwrite.
fn insert_unique(
    tensors: &mut BTreeMap<String, RawTensor>,
    name: String,
    t: RawTensor,
    path: &Path,
) -> Result<(), Error> {
    match tensors.entry(name) {
        Entry::Vacant(e) => {
            e.insert(t);
            Ok(())
        }
        Entry::Occupied(e) => Err(Error::format(
            path,
            format!("tensor `{}` appears twice in the state dict", e.key()),
        )),
    }
}

/// Runs one pickle; refusals become [`Error::Unsafe`]. `what` names it in errors.
fn run_pickle(bytes: &[u8], path: &Path, what: &str) -> Result<pickle::Pickle, Error> {
    match pickle::load_prefix(bytes) {
        Ok(p) => Ok(p),
        Err(PickleError::Malformed(m)) => Err(Error::format(path, format!("{what}: {m}"))),
        Err(PickleError::Refused(m)) => Err(Error::Unsafe {
            path: path.to_owned(),
            reason: format!("{what}: {m}"),
        }),
    }
}

/// Finds the dict of tensors: the root itself, or the value of a wrapper key (one or two levels).
fn find_state_dict(root: &Value, path: &Path) -> Result<Vec<(String, TensorRef)>, Error> {
    let mut current = root.clone();
    for _depth in 0..3 {
        let Value::Dict(d) = &current else {
            return Err(Error::format(path, "the pickled object is not a dict"));
        };
        let entries = d.borrow();
        let wrapped = WRAPPER_KEYS.iter().find_map(|w| {
            entries.iter().find_map(|(k, v)| match (k, v) {
                (Value::Str(k), Value::Dict(_)) if k == w => Some(v.clone()),
                _ => None,
            })
        });
        if let Some(inner) = wrapped {
            drop(entries);
            current = inner;
            continue;
        }
        let mut out = Vec::with_capacity(entries.len());
        for (k, v) in entries.iter() {
            match (k, v) {
                (Value::Str(k), Value::Tensor(t)) => out.push((k.clone(), (**t).clone())),
                (Value::Str(k), other) => {
                    return Err(Error::format(
                        path,
                        format!("state dict entry `{k}` is a {}, not a tensor", other.kind()),
                    ))
                }
                (k, _) => {
                    return Err(Error::format(
                        path,
                        format!("state dict has a key of type {}, not a string", k.kind()),
                    ))
                }
            }
        }
        if out.is_empty() {
            return Err(Error::format(path, "the state dict holds no tensors"));
        }
        return Ok(out);
    }
    Err(Error::format(
        path,
        "state dict nested deeper than 2 wrapper levels",
    ))
}

fn strip_module_prefix(mut entries: Vec<(String, TensorRef)>) -> Vec<(String, TensorRef)> {
    while !entries.is_empty() && entries.iter().all(|(k, _)| k.starts_with(MODULE_PREFIX)) {
        for (k, _) in entries.iter_mut() {
            k.drain(..MODULE_PREFIX.len());
        }
    }
    entries
}

/// Gathers a tensor's values from its storage bytes (`record` names them in errors),
/// checking the storage length, offset, sizes and strides first.
fn materialize(
    storage: &[u8],
    record: &str,
    name: &str,
    r: &TensorRef,
    little_endian: bool,
    path: &Path,
) -> Result<RawTensor, Error> {
    let StorageType {
        name: torch_dtype,
        elem_size,
    } = r.storage.ty;
    let dtype = match torch_dtype {
        "float32" => DType::F32,
        "float16" => DType::F16,
        "bfloat16" => DType::BF16,
        other => {
            return Err(Error::format(
                path,
                format!(
                    "tensor `{name}` has dtype {other}; accepted are float32, float16 and bfloat16"
                ),
            ))
        }
    };
    let bad = |reason: String| Error::format(path, format!("tensor `{name}`: {reason}"));
    let numel = r
        .size
        .iter()
        .try_fold(1usize, |acc, &s| acc.checked_mul(s))
        .ok_or_else(|| bad(format!("size {:?} overflows", r.size)))?;
    // Highest element index the view touches; an empty view touches nothing.
    let last = if numel == 0 {
        None
    } else {
        r.size
            .iter()
            .zip(&r.stride)
            .try_fold(r.offset, |acc, (&s, &st)| {
                acc.checked_add((s - 1).checked_mul(st)?)
            })
    };
    if numel > 0 {
        match last {
            Some(l) if l < r.storage.numel => {}
            _ => {
                return Err(bad(format!(
                    "offset {} size {:?} stride {:?} reach past its storage of {} elements",
                    r.offset, r.size, r.stride, r.storage.numel
                )))
            }
        }
    }
    if r.storage.numel.checked_mul(elem_size) != Some(storage.len()) {
        return Err(Error::format(
            path,
            format!(
                "{record} has {} bytes, its record says {} elements of {elem_size} bytes",
                storage.len(),
                r.storage.numel
            ),
        ));
    }
    // Decode only the elements the view spans: tensors may share one large storage.
    let data = match last {
        Some(last) => {
            let span = &storage[r.offset * elem_size..(last + 1) * elem_size];
            gather(
                &dtype.decode_all(span, little_endian),
                0,
                &r.size,
                &r.stride,
                numel,
            )
        }
        None => Vec::new(),
    };
    Ok(RawTensor {
        shape: r.size.clone(),
        dtype,
        data,
    })
}

/// Row-major copy of a strided view (bounds already checked by the caller).
fn gather(
    values: &[f32],
    offset: usize,
    size: &[usize],
    stride: &[usize],
    numel: usize,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(numel);
    if numel == 0 {
        return out;
    }
    let mut index = vec![0usize; size.len()];
    let mut at = offset;
    loop {
        out.push(values[at]);
        // Odometer increment from the last axis.
        let mut axis = size.len();
        loop {
            if axis == 0 {
                return out;
            }
            axis -= 1;
            index[axis] += 1;
            at += stride[axis];
            if index[axis] < size[axis] {
                break;
            }
            at -= stride[axis] * size[axis];
            index[axis] = 0;
        }
    }
}

/// Upper bound on the declared size of a compressed entry, against zip bombs.
const MAX_INFLATED: u64 = 16 << 30;

/// A torch zip archive with the record prefix (`archive/`, `model/`...) found from `data.pkl`.
struct Archive<'a> {
    zip: zip::ZipArchive<std::io::Cursor<&'a [u8]>>,
    prefix: String,
    path: &'a Path,
    len: u64,
}

impl<'a> Archive<'a> {
    fn open(bytes: &'a [u8], path: &'a Path) -> Result<Self, Error> {
        let zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
            .map_err(|e| Error::format(path, format!("not a readable zip archive: {e}")))?;
        let prefixes: Vec<String> = zip
            .file_names()
            .filter_map(|n| n.strip_suffix("data.pkl"))
            .filter(|p| p.is_empty() || (p.ends_with('/') && p.matches('/').count() == 1))
            .map(str::to_owned)
            .collect();
        let prefix = match prefixes.as_slice() {
            [p] => p.clone(),
            [] => return Err(Error::format(path, "zip archive has no data.pkl record")),
            _ => {
                return Err(Error::format(
                    path,
                    "zip archive has several data.pkl records",
                ))
            }
        };
        Ok(Archive {
            zip,
            prefix,
            path,
            len: bytes.len() as u64,
        })
    }

    fn read_optional(&mut self, name: &str) -> Result<Option<Vec<u8>>, Error> {
        if self.zip.index_for_name(name).is_none() {
            return Ok(None);
        }
        self.read(name).map(Some)
    }

    /// Reads one entry after checking its declared size; a short or corrupt entry is an error.
    fn read(&mut self, name: &str) -> Result<Vec<u8>, Error> {
        let path = self.path;
        let archive_len = self.len;
        let mut entry = self
            .zip
            .by_name(name)
            .map_err(|e| Error::format(path, format!("zip record {name}: {e}")))?;
        let declared = entry.size();
        let limit = if entry.compression() == zip::CompressionMethod::Stored {
            archive_len
        } else {
            MAX_INFLATED
        };
        if declared > limit {
            return Err(Error::format(
                path,
                format!("zip record {name} declares {declared} bytes, more than the archive holds"),
            ));
        }
        let len = usize::try_from(declared)
            .map_err(|_| Error::format(path, format!("zip record {name} too large")))?;
        // Never reserve more than the archive's own size: a compressed entry may lie.
        let mut out = Vec::with_capacity(len.min(self.len as usize));
        (&mut entry)
            .take(declared)
            .read_to_end(&mut out)
            .map_err(|e| Error::format(path, format!("zip record {name}: {e}")))?;
        if out.len() != len {
            return Err(Error::format(
                path,
                format!(
                    "zip record {name} is truncated: {} of {declared} bytes",
                    out.len()
                ),
            ));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `torch.save`-style pickle of `{key: tensor}` (protocol 2), optionally inside `{wrapper: ...}`.
    fn state_dict_pickle(
        wrapper: Option<&str>,
        key: &str,
        storage_type: &str,
        numel: u8,
        offset: u8,
        size: [u8; 2],
        stride: [u8; 2],
    ) -> Vec<u8> {
        let s = |t: &str| {
            let mut v = vec![b'X'];
            v.extend_from_slice(&(t.len() as u32).to_le_bytes());
            v.extend_from_slice(t.as_bytes());
            v
        };
        let mut p = vec![0x80, 2];
        if let Some(w) = wrapper {
            p.push(b'}');
            p.extend(s(w));
        }
        p.extend_from_slice(b"ccollections\nOrderedDict\nq\x00)R(");
        p.extend(s(key));
        p.extend_from_slice(b"ctorch._utils\n_rebuild_tensor_v2\n((");
        p.extend(s("storage"));
        p.extend_from_slice(format!("ctorch\n{storage_type}\n").as_bytes());
        p.extend(s("0"));
        p.extend(s("cpu"));
        p.extend_from_slice(&[b'K', numel, b't', b'Q', b'K', offset]);
        p.extend_from_slice(&[
            b'K', size[0], b'K', size[1], 0x86, b'K', stride[0], b'K', stride[1], 0x86,
        ]);
        p.extend_from_slice(b"\x89h\x00)RtRu");
        if wrapper.is_some() {
            p.push(b's');
        }
        p.push(b'.');
        p
    }

    /// A zip archive with `archive/data.pkl`, `archive/data/0` and `archive/byteorder`.
    fn archive(pickle: &[u8], storage: Option<&[u8]>) -> Vec<u8> {
        use std::io::Write;
        let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let o = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        w.start_file("archive/data.pkl", o).unwrap();
        w.write_all(pickle).unwrap();
        w.start_file("archive/byteorder", o).unwrap();
        w.write_all(b"little").unwrap();
        if let Some(data) = storage {
            w.start_file("archive/data/0", o).unwrap();
            w.write_all(data).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn f32_bytes(n: usize) -> Vec<u8> {
        (0..n)
            .flat_map(|i| (i as f32 * 0.5).to_le_bytes())
            .collect()
    }

    fn err(bytes: &[u8]) -> String {
        read_pth(bytes, Path::new("t.pth")).unwrap_err().to_string()
    }

    #[test]
    fn strided_view_with_offset_in_a_wrapper() {
        let p = state_dict_pickle(
            Some("state_dict"),
            "module.w",
            "FloatStorage",
            7,
            1,
            [2, 3],
            [1, 2],
        );
        let w = read_pth(&archive(&p, Some(&f32_bytes(7))), Path::new("t.pth")).unwrap();
        let t = &w.tensors["w"];
        assert_eq!(
            (t.shape.as_slice(), t.dtype),
            (&[2usize, 3][..], DType::F32)
        );
        // element (r, c) = storage[1 + r + 2c] = (1 + r + 2c) / 2
        assert_eq!(t.data, [0.5, 1.5, 2.5, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn bad_views_and_storages_are_named_errors() {
        let past = state_dict_pickle(None, "w", "FloatStorage", 7, 2, [2, 3], [1, 2]);
        let m = err(&archive(&past, Some(&f32_bytes(7))));
        assert!(
            m.contains("`w`") && m.contains("reach past its storage of 7 elements"),
            "{m}"
        );
        let ok = state_dict_pickle(None, "w", "FloatStorage", 7, 1, [2, 3], [1, 2]);
        let m = err(&archive(&ok, Some(&f32_bytes(6))));
        assert!(m.contains("archive/data/0 has 24 bytes"), "{m}");
        let m = err(&archive(&ok, None));
        assert!(m.contains("zip record archive/data/0"), "{m}");
        let long = state_dict_pickle(None, "w", "LongStorage", 7, 1, [2, 3], [1, 2]);
        let m = err(&archive(&long, Some(&[0u8; 56])));
        assert!(m.contains("tensor `w` has dtype int64"), "{m}");
        let m = err(LEGACY_MAGIC);
        assert!(
            m.contains("legacy torch.save: malformed magic number"),
            "{m}"
        );
        let m = err(b"{\"not\": \"a checkpoint\"}");
        assert!(m.contains("neither a zip archive nor the legacy"), "{m}");
    }

    #[test]
    fn mutated_pickles_of_a_real_checkpoint_never_panic() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../fixtures/checkpoint/tiny_views_f16.pth"
        ));
        let bytes = std::fs::read(path).unwrap();
        let mut archive = Archive::open(&bytes, path).unwrap();
        let pickle = archive
            .read(&format!("{}data.pkl", archive.prefix))
            .unwrap();
        let storage = archive.read(&format!("{}data/0", archive.prefix)).unwrap();
        let (mut accepted, mut rejected) = (0, 0);
        // Every seventh byte, two ways (all of them takes ~40 s).
        for at in (0..pickle.len()).step_by(7) {
            for flip in [0x01u8, 0xff] {
                let mut p = pickle.clone();
                p[at] ^= flip;
                let outcome = run_pickle(&p, path, "data.pkl").and_then(|pk| {
                    let refs = strip_module_prefix(find_state_dict(&pk.value, path)?);
                    for (name, r) in refs {
                        if r.storage.key == "0" {
                            materialize(&storage, "data/0", &name, &r, true, path)?;
                        }
                    }
                    Ok(())
                });
                if outcome.is_ok() {
                    accepted += 1
                } else {
                    rejected += 1
                }
            }
        }
        println!(
            "{} mutations: {accepted} accepted, {rejected} rejected",
            accepted + rejected
        );
        assert!(rejected > 0 && accepted > 0);
    }

    #[test]
    fn gather_matches_naive_strided_indexing() {
        let values: Vec<f32> = (0..40).map(|i| i as f32).collect();
        // A transposed 3x4 view at offset 2 (stride (1, 3)), plus a 2x1x3 view with a zero stride.
        let cases: &[(usize, &[usize], &[usize])] = &[
            (2, &[3, 4], &[1, 3]),
            (5, &[2, 1, 3], &[7, 0, 2]),
            (0, &[0, 4], &[4, 1]),
        ];
        for &(offset, size, stride) in cases {
            let numel: usize = size.iter().product();
            let got = gather(&values, offset, size, stride, numel);
            let mut expect = Vec::new();
            if numel > 0 {
                for i in 0..numel {
                    let mut rem = i;
                    let mut at = offset;
                    for ax in (0..size.len()).rev() {
                        at += (rem % size[ax]) * stride[ax];
                        rem /= size[ax];
                    }
                    expect.push(values[at]);
                }
            }
            assert_eq!(
                got, expect,
                "offset {offset} size {size:?} stride {stride:?}"
            );
        }
    }

    #[test]
    fn module_prefix_is_removed_only_when_every_key_has_it() {
        let r = TensorRef {
            storage: pickle::StorageRef {
                ty: StorageType {
                    name: "float32",
                    elem_size: 4,
                },
                key: "0".into(),
                numel: 1,
            },
            offset: 0,
            size: vec![],
            stride: vec![],
        };
        let keys = |v: Vec<(String, TensorRef)>| v.into_iter().map(|(k, _)| k).collect::<Vec<_>>();
        let all = vec![
            ("module.module.a".to_string(), r.clone()),
            ("module.module.b".into(), r.clone()),
        ];
        assert_eq!(keys(strip_module_prefix(all)), ["a", "b"]);
        let mixed = vec![("module.a".to_string(), r.clone()), ("b".into(), r)];
        assert_eq!(keys(strip_module_prefix(mixed)), ["module.a", "b"]);
    }
}
