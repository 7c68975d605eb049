//! Helpers shared by the integration tests: fixture paths, a minimal safetensors reader,
//! `fixtures/io/expected.json`, and error statistics that name the first outlier.
#![allow(dead_code)] // each test binary uses a different subset

use std::path::PathBuf;

use serde_json::Value;

/// A file of the shared preprocessing fixtures (`shared/fixtures/preprocess`).
pub fn preprocess(name: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/preprocess"
    ))
    .join(name)
}

/// A file of the repository's copy of `fixtures/io`.
pub fn io_fixture(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/io")).join(name)
}

/// `fixtures/io/expected.json`.
pub fn expected() -> Value {
    let text = std::fs::read_to_string(io_fixture("expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("expected.json parses")
}

/// `expected.json` `bits` (row-major) as f32 bit patterns.
pub fn expected_bits() -> Vec<u32> {
    expected()["bits"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter())
        .map(|b| u32::from_str_radix(b.as_str().unwrap(), 16).unwrap())
        .collect()
}

/// A row-major `[[..]]` JSON matrix of numbers, flattened.
pub fn matrix(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter())
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// One tensor of a safetensors file: shape and F64/F32 data as f64.
pub fn safetensor(path: &PathBuf, name: &str) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let t = &header[name];
    let shape = t["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap() as usize)
        .collect();
    let offsets = t["data_offsets"].as_array().unwrap();
    let (start, end) = (
        offsets[0].as_u64().unwrap() as usize,
        offsets[1].as_u64().unwrap() as usize,
    );
    let data = &bytes[8 + n + start..8 + n + end];
    let values = match t["dtype"].as_str().unwrap() {
        "F64" => data
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
        "F32" => data
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap())))
            .collect(),
        other => panic!("{name}: dtype {other}"),
    };
    (shape, values)
}

/// Max abs and mean abs difference; panics naming the first element beyond `tol`.
pub fn compare(what: &str, got: &[f64], want: &[f64], tol: f64) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut max = 0.0f64;
    let mut sum = 0.0;
    let mut first = None;
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (g - w).abs();
        if (d > tol || d.is_nan()) && first.is_none() {
            first = Some((i, *g, *w));
        }
        max = max.max(d);
        sum += d;
    }
    let mean = sum / got.len().max(1) as f64;
    eprintln!(
        "{what}: max abs {max:.3e}, mean abs {mean:.3e} over {} values",
        got.len()
    );
    if let Some((i, g, w)) = first {
        panic!("{what}: first outlier at index {i}: got {g}, want {w} (max abs {max:.3e}, mean abs {mean:.3e}, tol {tol})");
    }
    (max, mean)
}
