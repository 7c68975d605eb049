//! One entry point for every command: find, sniff and decode a checkpoint, map it to the
//! original layout and gather its hyperparameter sources.

use std::path::{Path, PathBuf};

use dcomplete_net::{DepthModel, PartialConfig};
use sha2::{Digest, Sha256};

use crate::fetch::{self, FetchOptions};
use crate::hf::{self, Layout};
use crate::raw::RawWeights;
use crate::{pth, safetensors_file, Error};

/// Weights files looked for, in this order, when a folder is given (spec 8.1).
const FOLDER_WEIGHTS: &[&str] = &["model.safetensors", "pytorch_model.bin"];

/// How the weights file is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FileFormat {
    /// safetensors.
    Safetensors,
    /// A `torch.save` zip archive (`.pth`, `.pt`, `pytorch_model.bin`), torch >= 1.6.
    TorchZip,
    /// The legacy `torch.save` format (back-to-back pickles), torch < 1.6.
    TorchLegacy,
}

/// A checkpoint decoded and mapped to the original DAV2 layout.
#[derive(Clone, Debug)]
pub struct LoadedCheckpoint {
    /// The weights file that was read (inside the folder, if a folder was given).
    pub path: PathBuf,
    /// The file's encoding.
    pub format: FileFormat,
    /// The key layout the file used (the tensors below are always in the original layout).
    pub layout: Layout,
    /// Tensors in the original layout, with their stored dtypes, and the file's metadata.
    pub weights: RawWeights,
    /// Hyperparameter sources in priority order: `dcomplete.*` metadata, the dcomplete
    /// `config.json` beside the file, the Hugging Face `config.json` (absent ones are empty).
    pub sources: Vec<PartialConfig>,
    /// Warnings (unknown keys, disagreeing sources, ignored config files).
    pub warnings: Vec<String>,
    /// SHA-256 of the weights file, lowercase hex.
    pub sha256: String,
}

impl LoadedCheckpoint {
    /// Builds the network; `overrides` (command-line options) beat every file source.
    pub fn build_model(
        &self,
        overrides: &PartialConfig,
    ) -> Result<(DepthModel, Vec<String>), Error> {
        let model_err = |source| Error::Model {
            path: self.path.clone(),
            source,
        };
        let weights = self.weights.to_weight_map().map_err(model_err)?;
        let mut sources = Vec::with_capacity(self.sources.len() + 1);
        sources.push(overrides.clone());
        sources.extend(self.sources.iter().cloned());
        DepthModel::from_weights(weights, &sources).map_err(model_err)
    }
}

/// Reads a checkpoint: a safetensors file (original or HF layout), a `torch.save` archive,
/// or a Hugging Face folder (its `model.safetensors` or `pytorch_model.bin`). The format is
/// detected from the bytes, the layout from the keys.
pub fn load_checkpoint(path: &Path) -> Result<LoadedCheckpoint, Error> {
    let file = weights_file(path)?;
    let bytes = std::fs::read(&file).map_err(|e| Error::io(&file, e))?;
    let sha256 = hex(&Sha256::digest(&bytes));
    let format = if bytes.starts_with(pth::ZIP_MAGIC) {
        FileFormat::TorchZip
    } else if bytes.starts_with(pth::LEGACY_MAGIC) {
        FileFormat::TorchLegacy
    } else {
        FileFormat::Safetensors
    };
    let raw = match format {
        FileFormat::Safetensors => safetensors_file::read(&bytes, &file)?,
        FileFormat::TorchZip | FileFormat::TorchLegacy => pth::read_pth(&bytes, &file)?,
    };
    drop(bytes);
    let layout = hf::detect_layout(raw.tensors.keys(), &file)?;
    let tensors = match layout {
        Layout::Original => raw.tensors,
        Layout::HuggingFace => hf::to_original(raw.tensors, &file)?,
    };
    let weights = RawWeights {
        tensors,
        metadata: raw.metadata,
    };
    let model_err = |source| Error::Model {
        path: file.clone(),
        source,
    };
    let (from_meta, mut warnings) =
        PartialConfig::from_metadata(&weights.metadata).map_err(model_err)?;
    let (from_config, from_hf, more) = beside_config(&file, layout, &weights)?;
    warnings.extend(more);
    // Metadata beats config.json key by key, with a warning where they disagree (spec 2.2).
    let config_name = file.with_file_name("config.json").display().to_string();
    let (_, more) = from_meta.merge(&from_config, "metadata", &config_name);
    warnings.extend(more);
    Ok(LoadedCheckpoint {
        path: file,
        format,
        layout,
        weights,
        sources: vec![from_meta, from_config, from_hf],
        warnings,
        sha256,
    })
}

/// The file to read: `path` itself, or the weights file of a folder.
fn weights_file(path: &Path) -> Result<PathBuf, Error> {
    if !path.is_dir() {
        return Ok(path.to_owned());
    }
    FOLDER_WEIGHTS
        .iter()
        .map(|name| path.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "folder holds no weights file (looked for {})",
                    FOLDER_WEIGHTS.join(", ")
                ),
            )
        })
}

/// Reads the `config.json` beside `file`, if any: `(dcomplete config, HF config, warnings)`.
fn beside_config(
    file: &Path,
    layout: Layout,
    weights: &RawWeights,
) -> Result<(PartialConfig, PartialConfig, Vec<String>), Error> {
    let path = file.with_file_name("config.json");
    if !path.is_file() {
        return Ok(Default::default());
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(&path, format!("not valid JSON: {e}")))?;
    if hf::is_hf_config(&value) {
        if layout != Layout::HuggingFace {
            let w = format!(
                "{}: a Hugging Face config beside weights in the original layout; ignored",
                path.display()
            );
            return Ok((PartialConfig::default(), PartialConfig::default(), vec![w]));
        }
        let config = hf::read_config(&value, &weights.tensors, &path)?;
        return Ok((PartialConfig::default(), config, Vec::new()));
    }
    let (config, warnings) =
        PartialConfig::from_config_json(&value, &path).map_err(|source| Error::Model {
            path: path.clone(),
            source,
        })?;
    Ok((config, PartialConfig::default(), warnings))
}

/// Where a model came from.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelSource {
    /// What the user gave (`--model`): a path or a URL.
    pub spec: String,
    /// The weights file read (the cached copy for a URL).
    pub path: PathBuf,
    /// The key layout of that file.
    pub layout: Layout,
    /// SHA-256 of that file.
    pub sha256: String,
    /// `true` when this call downloaded it.
    pub downloaded: bool,
}

/// Loads a model from a path (anything [`load_checkpoint`] reads) or an http(s) URL
/// (downloaded once into the cache, see [`fetch`]). `overrides` beat every file source.
pub fn load_model(
    spec: &str,
    overrides: &PartialConfig,
    fetch: &FetchOptions,
) -> Result<(DepthModel, ModelSource, Vec<String>), Error> {
    let (path, downloaded) = if fetch::is_url(spec) {
        let f = fetch::fetch(spec, fetch)?;
        (f.path, f.downloaded)
    } else {
        (PathBuf::from(spec), false)
    };
    let ckpt = load_checkpoint(&path)?;
    let (model, more) = ckpt.build_model(overrides)?;
    let mut warnings = ckpt.warnings;
    warnings.extend(more);
    let source = ModelSource {
        spec: spec.to_owned(),
        path: ckpt.path,
        layout: ckpt.layout,
        sha256: ckpt.sha256,
        downloaded,
    };
    Ok((model, source, warnings))
}

/// Lowercase hex of a digest.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
