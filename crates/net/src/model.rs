//! The depth network: configuration from the weights, loading, and the forward pass.

use std::collections::BTreeSet;
use std::path::Path;

use crate::config::{ModelConfig, PartialConfig, Shapes};
use crate::decoder::Decoder;
use crate::encoder::Encoder;
use crate::error::{Error, Result};
use crate::tensor::Tensor;
use crate::trace::{PhaseTimes, Trace};
use crate::weights::{WeightMap, WeightReader};

/// A loaded Depth Anything V2 ViT + DPT network with its resolved configuration.
pub struct DepthModel {
    config: ModelConfig,
    encoder: Encoder,
    decoder: Decoder,
    parameters: usize,
}

impl DepthModel {
    /// Builds the network from weights in the original DAV2 layout. `sources` are the
    /// hyperparameter sources in priority order (e.g. command-line overrides, then what
    /// metadata and `config.json` give); returns the warnings of the resolution.
    pub fn from_weights(
        w: WeightMap,
        sources: &[PartialConfig],
    ) -> Result<(DepthModel, Vec<String>)> {
        let reader = WeightReader::new(w.tensors);
        let shapes = shapes_from_weights(&reader)?;
        let config = ModelConfig::resolve(&shapes, sources)?;
        let mut reader = reader;
        let encoder = Encoder::load(&mut reader.pp("pretrained"), &config)?;
        let decoder = Decoder::load(&mut reader.pp("depth_head"), &config)?;
        let parameters = reader.finish()?;
        Ok((
            DepthModel {
                config,
                encoder,
                decoder,
                parameters,
            },
            Vec::new(),
        ))
    }

    /// Loads a safetensors file in the original layout, with its `dcomplete.*` metadata and
    /// the dcomplete `config.json` beside it (metadata wins key by key, with a warning on
    /// disagreement); `overrides` beat both.
    pub fn load(path: &Path, overrides: &PartialConfig) -> Result<(DepthModel, Vec<String>)> {
        let weights = WeightMap::read_safetensors(path)?;
        let (from_meta, mut warnings) = PartialConfig::from_metadata(&weights.metadata)?;
        let config_path = path.parent().unwrap_or(Path::new(".")).join("config.json");
        let from_file = if config_path.is_file() {
            let text = std::fs::read_to_string(&config_path).map_err(|source| Error::Io {
                path: config_path.clone(),
                source,
            })?;
            let value: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| Error::Config {
                    source_name: config_path.display().to_string(),
                    key: "(file)".to_string(),
                    reason: format!("not valid JSON: {e}"),
                })?;
            let (config, more) = PartialConfig::from_config_json(&value, &config_path)?;
            warnings.extend(more);
            config
        } else {
            PartialConfig::default()
        };
        let (merged, more) =
            from_meta.merge(&from_file, "metadata", &config_path.display().to_string());
        warnings.extend(more);
        let (model, more) = Self::from_weights(weights, &[overrides.clone(), merged])?;
        warnings.extend(more);
        Ok((model, warnings))
    }

    /// The resolved configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Number of scalar parameters in the weights (optional tensors included).
    pub fn parameter_count(&self) -> usize {
        self.parameters
    }

    /// `input` `[1, C_in, H_in, W_in]` (multiples of the patch size) to `depth`
    /// `[1, 1, H_in, W_in]` after the head activation.
    pub fn forward(&self, input: &Tensor) -> Result<Tensor> {
        self.run(input, Trace::new(None, None))
    }

    /// [`forward`](Self::forward), handing every stage of spec 6.1 (all but
    /// `depth_upsampled`) to `sink` and adding per-phase wall times to `phases`.
    pub fn forward_traced(
        &self,
        input: &Tensor,
        sink: &mut dyn FnMut(&str, &Tensor),
        phases: Option<&mut PhaseTimes>,
    ) -> Result<Tensor> {
        self.run(input, Trace::new(Some(sink), phases))
    }

    /// [`forward`](Self::forward), adding per-phase wall times to `phases` (no stage copies).
    pub fn forward_timed(&self, input: &Tensor, phases: &mut PhaseTimes) -> Result<Tensor> {
        self.run(input, Trace::new(None, Some(phases)))
    }

    fn run(&self, input: &Tensor, mut trace: Trace) -> Result<Tensor> {
        let (h, w) = self.check_input(input)?;
        let p = self.config.patch_size;
        let features = self.encoder.forward(input.data(), h, w, &mut trace);
        let depth = self.decoder.forward(&features, h / p, w / p, &mut trace);
        Tensor::new(vec![1, 1, h, w], depth)
    }

    fn check_input(&self, input: &Tensor) -> Result<(usize, usize)> {
        let c = self.config.in_channels;
        let p = self.config.patch_size;
        let &[1, ch, h, w] = input.shape() else {
            return Err(Error::InvalidInput(format!(
                "input must have shape [1, {c}, H, W], got {:?}",
                input.shape()
            )));
        };
        if ch != c {
            return Err(Error::InvalidInput(format!(
                "input has {ch} channels, the model takes {c}"
            )));
        }
        if h == 0 || w == 0 || h % p != 0 || w % p != 0 {
            return Err(Error::InvalidInput(format!(
                "input height {h} and width {w} must be positive multiples of the patch size {p}"
            )));
        }
        Ok((h, w))
    }
}

/// Reads the shape-given quantities of spec 2.1, checking their constraints.
fn shapes_from_weights(reader: &WeightReader) -> Result<Shapes> {
    let names = reader.names();
    if !names.iter().any(|n| n.starts_with("pretrained.")) {
        let hint = if names.iter().any(|n| n.starts_with("backbone.embeddings.")) {
            " (this is the Hugging Face layout, which the checkpoint reader maps first)"
        } else {
            ""
        };
        return Err(Error::InvalidModel(format!(
            "no `pretrained.*` tensors: not the original DAV2 layout{hint}"
        )));
    }
    let shape = |name: &str, symbolic: &str| {
        reader.shape_of(name).ok_or_else(|| Error::MissingTensor {
            tensor: name.to_string(),
            expected: symbolic.to_string(),
        })
    };
    let bad_shape = |name: &str, symbolic: &str, found: &[usize], why: &str| {
        Error::InvalidModel(format!(
            "tensor `{name}`: expected shape {symbolic}{why}, found {found:?}"
        ))
    };

    let name = "pretrained.patch_embed.proj.weight";
    let pe = shape(name, "[D, C_in, P, P]")?;
    let &[embed_dim, in_channels, patch_size, pw] = pe else {
        return Err(bad_shape(name, "[D, C_in, P, P]", pe, ""));
    };
    if patch_size != pw
        || patch_size == 0
        || embed_dim == 0
        || !(in_channels == 3 || in_channels == 4)
    {
        return Err(bad_shape(
            name,
            "[D, C_in, P, P]",
            pe,
            " with a square kernel and C_in 3 or 4",
        ));
    }

    let depth = block_count(&names)?;

    let name = "pretrained.blocks.0.mlp.fc1.weight";
    let fc1 = shape(name, &format!("[M, {embed_dim}]"))?;
    let &[mlp_dim, d] = fc1 else {
        return Err(bad_shape(name, "[M, D]", fc1, ""));
    };
    if d != embed_dim || mlp_dim == 0 {
        return Err(bad_shape(name, &format!("[M, {embed_dim}]"), fc1, ""));
    }

    let name = "pretrained.pos_embed";
    let pos = shape(name, &format!("[1, 1 + G*G, {embed_dim}]"))?;
    let grid = match pos {
        &[1, rows, d] if d == embed_dim && rows >= 2 => {
            let g = ((rows - 1) as f64).sqrt().round() as usize;
            if g * g != rows - 1 {
                return Err(bad_shape(
                    name,
                    "[1, 1 + G*G, D]",
                    pos,
                    " (rows - 1 a perfect square)",
                ));
            }
            g
        }
        _ => {
            return Err(bad_shape(
                name,
                &format!("[1, 1 + G*G, {embed_dim}]"),
                pos,
                "",
            ))
        }
    };

    let mut out_channels = [0; 4];
    for (k, ck) in out_channels.iter_mut().enumerate() {
        let name = format!("depth_head.projects.{k}.weight");
        let symbolic = format!("[C_{k}, {embed_dim}, 1, 1]");
        let s = shape(&name, &symbolic)?;
        match s {
            &[c, d, 1, 1] if d == embed_dim && c > 0 => *ck = c,
            _ => return Err(bad_shape(&name, &symbolic, s, "")),
        }
    }

    let name = "depth_head.scratch.layer1_rn.weight";
    let symbolic = format!("[F, {}, 3, 3]", out_channels[0]);
    let rn = shape(name, &symbolic)?;
    let features = match rn {
        &[f, c, 3, 3] if c == out_channels[0] && f > 0 && f % 2 == 0 => f,
        _ => return Err(bad_shape(name, &symbolic, rn, " with F even")),
    };

    let name = "depth_head.scratch.output_conv2.0.weight";
    let symbolic = format!("[F_h, {}, 3, 3]", features / 2);
    let oc = shape(name, &symbolic)?;
    let head_hidden = match oc {
        &[fh, c, 3, 3] if c == features / 2 && fh > 0 => fh,
        _ => return Err(bad_shape(name, &symbolic, oc, "")),
    };

    Ok(Shapes {
        embed_dim,
        depth,
        mlp_dim,
        in_channels,
        patch_size,
        pos_grid: grid,
        features,
        out_channels,
        head_hidden,
    })
}

/// `L` from the `pretrained.blocks.{i}.*` names: the indices must be exactly `0..L-1`.
fn block_count(names: &BTreeSet<&str>) -> Result<usize> {
    let mut indices = BTreeSet::new();
    for name in names {
        if let Some(rest) = name.strip_prefix("pretrained.blocks.") {
            let index = rest.split('.').next().and_then(|i| i.parse::<usize>().ok());
            match index {
                Some(i) => {
                    indices.insert(i);
                }
                None => {
                    return Err(Error::InvalidModel(format!(
                        "tensor `{name}`: block index is not a number"
                    )))
                }
            }
        }
    }
    let count = indices.len();
    if count == 0 {
        return Err(Error::InvalidModel(
            "no `pretrained.blocks.{i}.*` tensors".to_string(),
        ));
    }
    if let Some(missing) = (0..count).find(|i| !indices.contains(i)) {
        return Err(Error::InvalidModel(format!(
            "block indices must be exactly 0..{}: block {missing} is missing (highest found: {})",
            count - 1,
            indices.last().copied().unwrap_or(0)
        )));
    }
    Ok(count)
}
