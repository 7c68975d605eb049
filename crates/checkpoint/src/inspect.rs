//! `dcomplete inspect`: what a checkpoint is, without running it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dcomplete_net::PartialConfig;

use crate::hf::Layout;
use crate::load::{load_checkpoint, FileFormat};
use crate::raw::DType;
use crate::Error;

/// Everything `inspect` reports (serialized as JSON by the CLI).
#[derive(Clone, Debug, serde::Serialize)]
pub struct InspectReport {
    /// The weights file read.
    pub path: PathBuf,
    /// safetensors or torch zip.
    pub format: FileFormat,
    /// Key layout of the file.
    pub layout: Layout,
    /// SHA-256 of the file.
    pub sha256: String,
    /// `C_in` from the patch embedding, when present.
    pub in_channels: Option<usize>,
    /// `"depth completion (4-channel)"` or `"relative DAV2 (3-channel)"`, from `C_in`.
    pub kind: String,
    /// Number of tensors (original layout).
    pub tensors: usize,
    /// Number of scalar parameters.
    pub parameters: usize,
    /// Tensors per stored dtype.
    pub dtypes: BTreeMap<DType, usize>,
    /// The file's metadata, all keys.
    pub metadata: BTreeMap<String, String>,
    /// The resolved configuration (`None` if it does not resolve, see `config_error`).
    pub config: Option<ResolvedConfig>,
    /// Why the configuration does not resolve (e.g. a tiny model without `num_heads`).
    pub config_error: Option<String>,
    /// Warnings from reading the sources.
    pub warnings: Vec<String>,
}

/// The resolved hyperparameters (shapes, sources, conventions and defaults).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ResolvedConfig {
    /// `D`.
    pub embed_dim: usize,
    /// `L`.
    pub depth: usize,
    /// `n_h`.
    pub num_heads: usize,
    /// `M`.
    pub mlp_dim: usize,
    /// `P`.
    pub patch_size: usize,
    /// `G`.
    pub pos_grid: usize,
    /// `F`.
    pub features: usize,
    /// `C_0..C_3`.
    pub out_channels: [usize; 4],
    /// `F_h`.
    pub head_hidden: usize,
    /// `l_0..l_3`.
    pub intermediate_layers: [usize; 4],
    /// `dc` or `relative`.
    pub model_kind: String,
    /// `sigmoid` or `relu`.
    pub head: String,
    /// Preprocessing size.
    pub input_size: usize,
    /// Sparse-channel constants, for dc models only.
    pub canonical_focal: Option<f64>,
    /// Metres (dc only).
    pub d_min: Option<f64>,
    /// Metres (dc only).
    pub d_max: Option<f64>,
    /// `image` or `network` (dc only).
    pub focal_reference: Option<String>,
}

/// Inspects a checkpoint (anything `load_checkpoint` reads). A configuration that does not
/// resolve is reported in `config_error`, not as an error: the file itself was readable.
pub fn inspect(path: &Path) -> Result<InspectReport, Error> {
    let ckpt = load_checkpoint(path)?;
    let in_channels = ckpt
        .weights
        .tensors
        .get("pretrained.patch_embed.proj.weight")
        .and_then(|t| t.shape.get(1).copied());
    let kind = match in_channels {
        Some(4) => "depth completion (4-channel)".to_owned(),
        Some(3) => "relative DAV2 (3-channel)".to_owned(),
        Some(c) => format!("unsupported ({c}-channel)"),
        None => "unknown (no patch embedding)".to_owned(),
    };
    let mut warnings = ckpt.warnings.clone();
    let (config, config_error) = match ckpt.build_model(&PartialConfig::default()) {
        Ok((model, more)) => {
            warnings.extend(more);
            let c = model.config();
            let dc = c.kind == dcomplete_net::ModelKind::Dc;
            let resolved = ResolvedConfig {
                embed_dim: c.embed_dim,
                depth: c.depth,
                num_heads: c.num_heads,
                mlp_dim: c.mlp_dim,
                patch_size: c.patch_size,
                pos_grid: c.pos_grid,
                features: c.features,
                out_channels: c.out_channels,
                head_hidden: c.head_hidden,
                intermediate_layers: c.intermediate_layers,
                model_kind: c.kind.name().to_owned(),
                head: c.head.name().to_owned(),
                input_size: c.input_size,
                canonical_focal: dc.then_some(c.canonical_focal),
                d_min: dc.then_some(c.d_min),
                d_max: dc.then_some(c.d_max),
                focal_reference: dc.then(|| c.focal_reference.name().to_owned()),
            };
            (Some(resolved), None)
        }
        Err(e) => (None, Some(e.to_string())),
    };
    Ok(InspectReport {
        path: ckpt.path,
        format: ckpt.format,
        layout: ckpt.layout,
        sha256: ckpt.sha256,
        in_channels,
        kind,
        tensors: ckpt.weights.tensors.len(),
        parameters: ckpt.weights.parameter_count(),
        dtypes: ckpt.weights.dtype_counts(),
        metadata: ckpt.weights.metadata,
        config,
        config_error,
        warnings,
    })
}
