//! Stage-by-stage comparison of the network against expected tensors (spec 6.2, 6.3).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::model::DepthModel;
use crate::ops::upsample_bilinear_align_corners;
use crate::tensor::Tensor;
use crate::weights::WeightMap;

/// Every stage name of spec 6.1, in its order.
pub const STAGES: [&str; 25] = [
    "encoder.embed",
    "encoder.feature0",
    "encoder.feature1",
    "encoder.feature2",
    "encoder.feature3",
    "dpt.project0",
    "dpt.project1",
    "dpt.project2",
    "dpt.project3",
    "dpt.resize0",
    "dpt.resize1",
    "dpt.resize2",
    "dpt.resize3",
    "dpt.layer_rn0",
    "dpt.layer_rn1",
    "dpt.layer_rn2",
    "dpt.layer_rn3",
    "dpt.path4",
    "dpt.path3",
    "dpt.path2",
    "dpt.path1",
    "head.conv1",
    "head.logits",
    "depth",
    "depth_upsampled",
];

/// Errors of one stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageReport {
    /// Stage name (spec 6.1).
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// `max |a - e|` (infinite when `a` has a NaN or infinity).
    pub max_abs: f64,
    /// `mean |a - e|`.
    pub mean_abs: f64,
    /// `max_abs / max |e|` (0 when `max_abs` = 0, infinite when only `max |e|` = 0).
    pub rel: f64,
    /// Flat index of the first element with the largest error.
    #[serde(skip)]
    pub worst_index: usize,
}

/// The result of [`run`], serialising to the JSON object of spec 6.3.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParityReport {
    /// The model as the caller names it (e.g. its path); [`run`] leaves it empty.
    pub model: String,
    /// Shape of the input tensor.
    pub input_shape: Vec<usize>,
    /// Tolerance on the final outputs.
    pub tol: f64,
    /// Every stage present in the expected file, in spec 6.1 order.
    pub stages: Vec<StageReport>,
    /// The stages judged against `tol`.
    #[serde(rename = "final")]
    pub final_stages: Vec<String>,
    /// True when every final stage has `max_abs <= tol`.
    pub pass: bool,
}

/// Runs `model` on `input` and compares every stage `expected` holds (spec 6.2, 6.3).
pub fn run(
    model: &DepthModel,
    input: &Tensor,
    expected: &WeightMap,
    tol: f64,
) -> Result<ParityReport> {
    let names = &STAGES;
    if expected.tensors.is_empty() {
        return Err(Error::Parity(
            "the expected file holds no stage".to_string(),
        ));
    }
    if let Some(unknown) = expected
        .tensors
        .keys()
        .find(|k| !names.contains(&k.as_str()))
    {
        return Err(Error::Parity(format!(
            "unknown stage `{unknown}` in the expected file"
        )));
    }
    let mut reports: BTreeMap<usize, StageReport> = BTreeMap::new();
    let mut mismatch: Option<Error> = None;
    let mut compare = |name: &str, actual: &Tensor| {
        let Some(want) = expected.tensors.get(name) else {
            return;
        };
        if want.shape() != actual.shape() {
            mismatch.get_or_insert(Error::Parity(format!(
                "stage `{name}`: expected file has shape {:?}, the model produces {:?}",
                want.shape(),
                actual.shape()
            )));
            return;
        }
        let order = names.iter().position(|n| *n == name).unwrap_or(names.len());
        reports.insert(order, compare_stage(name, actual, want));
    };
    let depth = model.forward_traced(input, &mut compare, None)?;
    if let Some(want) = expected.tensors.get("depth_upsampled") {
        let &[1, 1, h, w] = want.shape() else {
            return Err(Error::Parity(format!(
                "stage `depth_upsampled`: shape must be [1, 1, H, W], found {:?}",
                want.shape()
            )));
        };
        let (dh, dw) = (depth.shape()[2], depth.shape()[3]);
        let up = upsample_bilinear_align_corners(depth.data(), dh, dw, h, w);
        compare("depth_upsampled", &Tensor::new(vec![1, 1, h, w], up)?);
    }
    if let Some(e) = mismatch {
        return Err(e);
    }
    let stages: Vec<StageReport> = reports.into_values().collect();
    let mut final_stages: Vec<String> = stages
        .iter()
        .filter(|s| s.name == "depth" || s.name == "depth_upsampled")
        .map(|s| s.name.clone())
        .collect();
    if final_stages.is_empty() {
        final_stages.extend(stages.last().map(|s| s.name.clone()));
    }
    let pass = stages
        .iter()
        .filter(|s| final_stages.contains(&s.name))
        .all(|s| s.max_abs <= tol);
    Ok(ParityReport {
        model: String::new(),
        input_shape: input.shape().to_vec(),
        tol,
        stages,
        final_stages,
        pass,
    })
}

/// Error statistics of one stage; any NaN or infinity in the difference counts as infinite.
fn compare_stage(name: &str, actual: &Tensor, expected: &Tensor) -> StageReport {
    let mut max_abs = 0.0f64;
    let mut sum = 0.0f64;
    let mut worst_index = 0;
    let mut max_expected = 0.0f64;
    for (i, (&a, &e)) in actual.data().iter().zip(expected.data()).enumerate() {
        let diff = (a as f64 - e as f64).abs();
        let diff = if diff.is_finite() {
            diff
        } else {
            f64::INFINITY
        };
        if diff > max_abs {
            max_abs = diff;
            worst_index = i;
        }
        sum += diff;
        max_expected = max_expected.max((e as f64).abs());
    }
    let rel = if max_abs == 0.0 {
        0.0
    } else if max_expected == 0.0 {
        f64::INFINITY
    } else {
        max_abs / max_expected
    };
    StageReport {
        name: name.to_string(),
        shape: actual.shape().to_vec(),
        max_abs,
        mean_abs: sum / actual.len().max(1) as f64,
        rel,
        worst_index,
    }
}
