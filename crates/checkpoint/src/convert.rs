//! `dcomplete convert`: any checkpoint to original-layout safetensors with the `dcomplete.*`
//! metadata of spec 7.2, so the converted file needs no flags.
//!
//! Dtypes: every tensor is written in the dtype it was stored in (F32, F16 or BF16). That is
//! exact by construction (the values were decoded from that dtype); only a qkv tensor
//! concatenated from HF parts of different dtypes is written as F32.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dcomplete_net::{ModelConfig, ModelKind, PartialConfig};

use crate::hf::Layout;
use crate::load::load_checkpoint;
use crate::raw::DType;
use crate::{safetensors_file, Error};

/// What `convert` wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ConvertSummary {
    /// The weights file read.
    pub input: PathBuf,
    /// The safetensors file written.
    pub output: PathBuf,
    /// The input's key layout.
    pub layout: Layout,
    /// Number of tensors written.
    pub tensors: usize,
    /// Number of scalar parameters written.
    pub parameters: usize,
    /// Tensors per written dtype.
    pub dtypes: BTreeMap<DType, usize>,
    /// The `dcomplete.*` metadata written.
    pub metadata: BTreeMap<String, String>,
    /// Warnings from reading and resolving the configuration.
    pub warnings: Vec<String>,
}

/// Reads `input` (anything `load_checkpoint` accepts), resolves and validates its
/// configuration with `overrides` first, and writes `output` atomically.
pub fn convert(
    input: &Path,
    output: &Path,
    overrides: &PartialConfig,
) -> Result<ConvertSummary, Error> {
    let ckpt = load_checkpoint(input)?;
    let (model, more) = ckpt.build_model(overrides)?;
    let mut warnings = ckpt.warnings;
    warnings.extend(more);
    let metadata = metadata_for(model.config(), &ckpt.sha256);
    safetensors_file::write_atomic(&ckpt.weights.tensors, &metadata, output)?;
    Ok(ConvertSummary {
        input: ckpt.path,
        output: output.to_owned(),
        layout: ckpt.layout,
        tensors: ckpt.weights.tensors.len(),
        parameters: ckpt.weights.parameter_count(),
        dtypes: ckpt.weights.dtype_counts(),
        metadata,
        warnings,
    })
}

/// The spec 7.2 metadata of a resolved configuration: strings bare, everything else as JSON.
fn metadata_for(c: &ModelConfig, source_sha256: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(format!("dcomplete.{k}"), v);
    };
    let json = |v: serde_json::Value| v.to_string();
    put("format_version", "1".into());
    put("model_kind", c.kind.name().into());
    put("head", c.head.name().into());
    put("num_heads", json(c.num_heads.into()));
    put(
        "intermediate_layers",
        json(c.intermediate_layers.to_vec().into()),
    );
    put("input_size", json(c.input_size.into()));
    put("patch_size", json(c.patch_size.into()));
    if c.kind == ModelKind::Dc {
        put("canonical_focal", json(c.canonical_focal.into()));
        put("d_min", json(c.d_min.into()));
        put("d_max", json(c.d_max.into()));
        put("focal_reference", c.focal_reference.name().into());
    }
    put("source_sha256", source_sha256.into());
    m
}
