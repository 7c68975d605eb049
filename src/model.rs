//! Loading the model a command names, with the command-line overrides of pipeline.md
//! ("an option the user did not type is absent"): `Option`s resolved after the metadata.

use clap::{Args, ValueEnum};
use dcomplete_net::{DepthModel, FocalReference, PartialConfig};

/// `--focal-reference`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FocalReferenceArg {
    Image,
    Network,
}

/// The model options shared by `infer`, `replay`, `eval` and `bench`.
#[derive(Args, Clone, Debug, Default)]
pub struct ModelArgs {
    /// Model weights: a safetensors file (original DAV2 layout), a PyTorch .pth, a Hugging Face
    /// folder, or an http(s) URL (downloaded once into the cache).
    #[arg(long, short = 'm', value_name = "MODEL")]
    pub model: Option<String>,
    /// Expected SHA-256 of a downloaded model.
    #[arg(long, value_name = "HEX")]
    pub sha256: Option<String>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The pipeline constants a checkpoint carries, as options that win over its metadata. Every
/// default is the checkpoint's metadata or config.json, else the paper's value.
#[derive(Args, Clone, Debug, Default)]
pub struct ConfigArgs {
    /// Canonical focal length f_c in pixels [metadata, else 900].
    #[arg(long, value_name = "PX")]
    pub canonical_focal: Option<f64>,
    /// Minimum depth d_min in metres, the top of the network's output range [metadata, else 0.5].
    #[arg(long, value_name = "M")]
    pub d_min: Option<f64>,
    /// Maximum depth d_max in metres; also the output clamp [metadata, else 80].
    #[arg(long, value_name = "M")]
    pub d_max: Option<f64>,
    /// Network input size S (the shorter side, snapped to multiples of 14) [metadata, else 518].
    #[arg(long, value_name = "S")]
    pub input_size: Option<usize>,
    /// Which focal length scales the sparse channel: the image's fx or the network input's
    /// [metadata, else image].
    #[arg(long, value_enum)]
    pub focal_reference: Option<FocalReferenceArg>,
}

impl ConfigArgs {
    /// The options the user typed, as the highest-priority configuration source.
    pub fn overrides(&self) -> PartialConfig {
        PartialConfig {
            canonical_focal: self.canonical_focal,
            d_min: self.d_min,
            d_max: self.d_max,
            input_size: self.input_size,
            focal_reference: self.focal_reference.map(|f| match f {
                FocalReferenceArg::Image => FocalReference::Image,
                FocalReferenceArg::Network => FocalReference::Network,
            }),
            ..PartialConfig::default()
        }
    }
}

/// Loads `spec` (path or URL) with the overrides; returns the model and the loader's warnings.
pub fn load_model(spec: &str, args: &ModelArgs) -> Result<(DepthModel, Vec<String>), String> {
    let fetch = dcomplete_checkpoint::fetch::FetchOptions {
        sha256: args.sha256.clone(),
        ..Default::default()
    };
    let (model, _source, warnings) =
        dcomplete_checkpoint::load_model(spec, &args.config.overrides(), &fetch)
            .map_err(|e| e.to_string())?;
    Ok((model, warnings))
}
