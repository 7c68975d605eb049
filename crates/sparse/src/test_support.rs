//! Fixture access and error statistics shared by the unit tests.

use std::path::PathBuf;

use safetensors::{Dtype, SafeTensors};
use serde_json::Value;

/// Path of a file in the shared `fixtures/preprocess` folder.
pub(crate) fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/preprocess"
    ))
    .join(name)
}

/// A fixture's bytes; a missing fixture fails the test (the shared folder is part of CI).
pub(crate) fn fixture_bytes(name: &str) -> Vec<u8> {
    let path = fixture_path(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A JSON fixture.
pub(crate) fn fixture_json(name: &str) -> Value {
    serde_json::from_slice(&fixture_bytes(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// `value[key]` as a usize.
pub(crate) fn json_usize(value: &Value, key: &str) -> usize {
    let n = value[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} is not an unsigned integer: {value}"));
    usize::try_from(n).expect("fits usize")
}

/// `value[key]` as an f64.
pub(crate) fn json_f64(value: &Value, key: &str) -> f64 {
    value[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number: {value}"))
}

/// `value[key]` as a str.
pub(crate) fn json_str<'a>(value: &'a Value, key: &str) -> &'a str {
    value[key]
        .as_str()
        .unwrap_or_else(|| panic!("{key} is not a string: {value}"))
}

/// A safetensors tensor as f64 values (F32 widened), with its shape; `None` if absent.
pub(crate) fn read_tensor(file: &str, tensor: &str) -> Option<(Vec<usize>, Vec<f64>)> {
    let bytes = fixture_bytes(file);
    let tensors = SafeTensors::deserialize(&bytes).unwrap_or_else(|e| panic!("{file}: {e}"));
    let view = tensors.tensor(tensor).ok()?;
    let values = match view.dtype() {
        Dtype::F32 => view
            .data()
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_le_bytes(b.try_into().expect("4 bytes"))))
            .collect(),
        Dtype::F64 => view
            .data()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect(),
        other => panic!("{file}: tensor {tensor} has dtype {other:?}"),
    };
    Some((view.shape().to_vec(), values))
}

/// Absolute (or relative) differences between two equally long value lists.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Diff {
    pub(crate) max: f64,
    pub(crate) mean: f64,
    /// The first index whose difference exceeds the tolerance, with (got, want).
    pub(crate) first_outlier: Option<(usize, f64, f64)>,
}

impl Diff {
    /// Compares element-wise; a NaN must meet a NaN and an infinity the same infinity.
    /// `relative` divides each difference by |want|.
    pub(crate) fn new(got: &[f64], want: &[f64], tolerance: f64, relative: bool) -> Self {
        assert_eq!(got.len(), want.len(), "lengths differ");
        let (mut max, mut sum, mut first_outlier) = (0.0_f64, 0.0, None);
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            let diff = if g == w || (g.is_nan() && w.is_nan()) {
                0.0
            } else if relative {
                (g - w).abs() / w.abs()
            } else {
                (g - w).abs()
            };
            // A NaN difference (NaN against a number, opposite infinities) is an outlier.
            if (diff.is_nan() || diff > tolerance) && first_outlier.is_none() {
                first_outlier = Some((i, g, w));
            }
            max = if diff.is_nan() {
                f64::INFINITY
            } else {
                max.max(diff)
            };
            sum += diff;
        }
        Self {
            max,
            mean: sum / got.len().max(1) as f64,
            first_outlier,
        }
    }

    /// Prints the statistics (visible with `--nocapture`) and fails on an outlier.
    pub(crate) fn check(&self, what: &str) {
        println!("{what}: max {:.3e}, mean {:.3e}", self.max, self.mean);
        if let Some((i, got, want)) = self.first_outlier {
            panic!(
                "{what}: first outlier at flat index {i}: got {got:e}, want {want:e} (max {:e})",
                self.max
            );
        }
    }
}
