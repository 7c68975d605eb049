//! Model configuration: hyperparameters from tensor shapes (spec 2.1) and from metadata,
//! `config.json`, command-line overrides and conventions (spec 2.2, 2.3, 7).

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde_json::Value;

use crate::error::{Error, Result};

/// Which network the weights are: depth completion (4 channels) or relative DAV2 (3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// Depth completion, `C_in = 4`.
    Dc,
    /// The original relative DAV2, `C_in = 3`.
    Relative,
}

/// The head's final activation (spec 4.9).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeadActivation {
    /// `1 / (1 + exp(-v))`.
    Sigmoid,
    /// `max(v, 0)`.
    Relu,
}

/// Which focal length scales the sparse channel (`spec/pipeline.md` section 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FocalReference {
    /// The original image's focal length.
    Image,
    /// The focal length after resizing to the network input.
    Network,
}

/// Implements `Display`/`FromStr` with the spec's lowercase names.
macro_rules! named_enum {
    ($ty:ty, $($variant:ident => $name:literal),+) => {
        impl $ty {
            /// The name used in metadata, `config.json` and on the command line.
            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $name),+ }
            }
        }
        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
        impl FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> std::result::Result<Self, String> {
                match s {
                    $($name => Ok(Self::$variant),)+
                    _ => Err(format!("`{s}` is not one of: {}", [$($name),+].join(", "))),
                }
            }
        }
    };
}
named_enum!(ModelKind, Dc => "dc", Relative => "relative");
named_enum!(HeadActivation, Sigmoid => "sigmoid", Relu => "relu");
named_enum!(FocalReference, Image => "image", Network => "network");

/// Every hyperparameter that shapes cannot tell, all optional: one per source (command-line
/// options, metadata, dcomplete `config.json`, Hugging Face config). Key names as in spec 7.
#[derive(Default, Clone, Debug, PartialEq)]
pub struct PartialConfig {
    /// `num_heads`.
    pub num_heads: Option<usize>,
    /// `intermediate_layers` (0-based block indices, strictly increasing).
    pub intermediate_layers: Option<[usize; 4]>,
    /// `model_kind`.
    pub model_kind: Option<ModelKind>,
    /// `head`.
    pub head: Option<HeadActivation>,
    /// `input_size`.
    pub input_size: Option<usize>,
    /// `patch_size`.
    pub patch_size: Option<usize>,
    /// `canonical_focal` (pixels).
    pub canonical_focal: Option<f64>,
    /// `d_min` (metres).
    pub d_min: Option<f64>,
    /// `d_max` (metres).
    pub d_max: Option<f64>,
    /// `focal_reference`.
    pub focal_reference: Option<FocalReference>,
    /// `source_sha256` (64 lowercase hex digits).
    pub source_sha256: Option<String>,
}

/// Keys whose metadata value is the bare string rather than JSON text (spec 7.2).
const STRING_KEYS: [&str; 4] = ["model_kind", "head", "focal_reference", "source_sha256"];
/// Prefix of dcomplete keys in safetensors metadata.
const METADATA_PREFIX: &str = "dcomplete.";

impl PartialConfig {
    /// Reads the `dcomplete.*` keys of safetensors metadata (spec 7.2); other keys are
    /// ignored, unknown `dcomplete.*` keys give a warning.
    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Result<(PartialConfig, Vec<String>)> {
        let source = "metadata";
        let mut entries = Vec::new();
        for (full_key, raw) in meta {
            let Some(key) = full_key.strip_prefix(METADATA_PREFIX) else {
                continue;
            };
            let value = if STRING_KEYS.contains(&key) {
                Value::String(raw.clone())
            } else if KNOWN_KEYS.contains(&key) {
                serde_json::from_str(raw).map_err(|e| Error::Config {
                    source_name: source.to_string(),
                    key: full_key.clone(),
                    reason: format!("value `{raw}` is not valid JSON ({e})"),
                })?
            } else {
                Value::Null
            };
            entries.push((key.to_string(), value));
        }
        Self::from_entries(&entries, source, METADATA_PREFIX)
    }

    /// Reads a `config.json` (spec 7.3). Only a dcomplete config (one with `format_version`)
    /// gives values; any other JSON is ignored with a warning.
    pub fn from_config_json(v: &Value, file: &Path) -> Result<(PartialConfig, Vec<String>)> {
        let source = file.display().to_string();
        let Some(object) = v.as_object().filter(|o| o.contains_key("format_version")) else {
            let what = if v.get("model_type").and_then(Value::as_str) == Some("depth_anything") {
                "a Hugging Face config, which applies only to weights in the Hugging Face layout"
            } else {
                "not a dcomplete config (no `format_version`)"
            };
            return Ok((
                PartialConfig::default(),
                vec![format!("{source}: {what}; ignored")],
            ));
        };
        let entries: Vec<(String, Value)> =
            object.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        Self::from_entries(&entries, &source, "")
    }

    /// Validates key/value pairs of one source; `prefix` is how keys are spelt in it.
    fn from_entries(
        entries: &[(String, Value)],
        source: &str,
        prefix: &str,
    ) -> Result<(PartialConfig, Vec<String>)> {
        let mut config = PartialConfig::default();
        let mut warnings = Vec::new();
        let mut format_version = None;
        let mut any_key = false;
        for (key, value) in entries {
            let field = Field {
                source,
                key: &format!("{prefix}{key}"),
                value,
            };
            match key.as_str() {
                "format_version" => {
                    let version = field.integer(0)?;
                    if version != 1 {
                        return Err(field.error("only format_version 1 is supported"));
                    }
                    format_version = Some(version);
                    continue;
                }
                "model_kind" => config.model_kind = Some(field.parsed()?),
                "head" => config.head = Some(field.parsed()?),
                "focal_reference" => config.focal_reference = Some(field.parsed()?),
                "num_heads" => config.num_heads = Some(field.integer(1)?),
                "input_size" => config.input_size = Some(field.integer(14)?),
                "patch_size" => config.patch_size = Some(field.integer(1)?),
                "intermediate_layers" => config.intermediate_layers = Some(field.layers()?),
                "canonical_focal" => config.canonical_focal = Some(field.positive()?),
                "d_min" => config.d_min = Some(field.positive()?),
                "d_max" => config.d_max = Some(field.positive()?),
                "source_sha256" => config.source_sha256 = Some(field.sha256()?),
                _ => {
                    warnings.push(format!("{source}: unknown key `{prefix}{key}` ignored"));
                    continue;
                }
            }
            any_key = true;
        }
        if any_key && format_version.is_none() {
            return Err(Error::Config {
                source_name: source.to_string(),
                key: format!("{prefix}format_version"),
                reason: "required when any other key is given".to_string(),
            });
        }
        if let (Some(lo), Some(hi)) = (config.d_min, config.d_max) {
            if hi <= lo {
                return Err(Error::Config {
                    source_name: source.to_string(),
                    key: format!("{prefix}d_max"),
                    reason: format!("value {hi} must exceed d_min = {lo}"),
                });
            }
        }
        Ok((config, warnings))
    }

    /// Key by key, `self` where it has a value, else `lower`. A key both give with different
    /// values produces a warning naming both (spec 2.2: metadata over `config.json`).
    pub fn merge(
        &self,
        lower: &PartialConfig,
        self_name: &str,
        lower_name: &str,
    ) -> (PartialConfig, Vec<String>) {
        let mut warnings = Vec::new();
        fn pick<T: Clone + PartialEq + fmt::Debug>(
            key: &str,
            hi: &Option<T>,
            lo: &Option<T>,
            names: (&str, &str),
            warnings: &mut Vec<String>,
        ) -> Option<T> {
            if let (Some(h), Some(l)) = (hi, lo) {
                if h != l {
                    warnings.push(format!(
                        "`{key}`: {} gives {h:?}, {} gives {l:?}; using {h:?}",
                        names.0, names.1
                    ));
                }
            }
            hi.clone().or_else(|| lo.clone())
        }
        let n = (self_name, lower_name);
        let w = &mut warnings;
        let merged = PartialConfig {
            num_heads: pick("num_heads", &self.num_heads, &lower.num_heads, n, w),
            intermediate_layers: pick(
                "intermediate_layers",
                &self.intermediate_layers,
                &lower.intermediate_layers,
                n,
                w,
            ),
            model_kind: pick("model_kind", &self.model_kind, &lower.model_kind, n, w),
            head: pick("head", &self.head, &lower.head, n, w),
            input_size: pick("input_size", &self.input_size, &lower.input_size, n, w),
            patch_size: pick("patch_size", &self.patch_size, &lower.patch_size, n, w),
            canonical_focal: pick(
                "canonical_focal",
                &self.canonical_focal,
                &lower.canonical_focal,
                n,
                w,
            ),
            d_min: pick("d_min", &self.d_min, &lower.d_min, n, w),
            d_max: pick("d_max", &self.d_max, &lower.d_max, n, w),
            focal_reference: pick(
                "focal_reference",
                &self.focal_reference,
                &lower.focal_reference,
                n,
                w,
            ),
            source_sha256: pick(
                "source_sha256",
                &self.source_sha256,
                &lower.source_sha256,
                n,
                w,
            ),
        };
        (merged, warnings)
    }

    /// Key by key, the first source in `sources` that gives a value (no warnings).
    fn first_of(sources: &[PartialConfig]) -> PartialConfig {
        sources
            .iter()
            .fold(PartialConfig::default(), |acc, s| acc.merge(s, "", "").0)
    }
}

/// Every key of spec 7.1.
const KNOWN_KEYS: [&str; 12] = [
    "format_version",
    "model_kind",
    "head",
    "num_heads",
    "intermediate_layers",
    "input_size",
    "patch_size",
    "canonical_focal",
    "d_min",
    "d_max",
    "focal_reference",
    "source_sha256",
];

/// One key/value of a source, with typed accessors whose errors name key and value.
struct Field<'a> {
    source: &'a str,
    key: &'a str,
    value: &'a Value,
}

impl Field<'_> {
    fn error(&self, reason: &str) -> Error {
        Error::Config {
            source_name: self.source.to_string(),
            key: self.key.to_string(),
            reason: format!("value {}: {reason}", self.value),
        }
    }

    fn integer(&self, min: usize) -> Result<usize> {
        self.value
            .as_u64()
            .and_then(|v| usize::try_from(v).ok())
            .filter(|&v| v >= min)
            .ok_or_else(|| self.error(&format!("expected an integer >= {min}")))
    }

    fn positive(&self) -> Result<f64> {
        self.value
            .as_f64()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| self.error("expected a number > 0"))
    }

    fn parsed<T: FromStr<Err = String>>(&self) -> Result<T> {
        let text = self
            .value
            .as_str()
            .ok_or_else(|| self.error("expected a string"))?;
        text.parse().map_err(|e: String| self.error(&e))
    }

    fn layers(&self) -> Result<[usize; 4]> {
        let reason = "expected an array of 4 strictly increasing integers >= 0";
        let items = self.value.as_array().ok_or_else(|| self.error(reason))?;
        let values: Vec<usize> = items
            .iter()
            .map(|v| v.as_u64().and_then(|v| usize::try_from(v).ok()))
            .collect::<Option<_>>()
            .ok_or_else(|| self.error(reason))?;
        let layers: [usize; 4] = values.try_into().map_err(|_| self.error(reason))?;
        if layers.windows(2).any(|w| w[0] >= w[1]) {
            return Err(self.error(reason));
        }
        Ok(layers)
    }

    fn sha256(&self) -> Result<String> {
        let reason = "expected 64 lowercase hexadecimal digits";
        let text = self.value.as_str().ok_or_else(|| self.error(reason))?;
        let ok = text.len() == 64
            && text
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
        if !ok {
            return Err(self.error(reason));
        }
        Ok(text.to_string())
    }
}

/// Quantities read from tensor shapes (spec 2.1).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Shapes {
    pub embed_dim: usize,
    pub depth: usize,
    pub mlp_dim: usize,
    pub in_channels: usize,
    pub patch_size: usize,
    pub pos_grid: usize,
    pub features: usize,
    pub out_channels: [usize; 4],
    pub head_hidden: usize,
}

/// Fully resolved configuration: shapes, hyperparameters and pipeline constants.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelConfig {
    /// `D`.
    pub embed_dim: usize,
    /// `L`, number of transformer blocks in the weights.
    pub depth: usize,
    /// `n_h`.
    pub num_heads: usize,
    /// `M`.
    pub mlp_dim: usize,
    /// `C_in`, 3 or 4.
    pub in_channels: usize,
    /// `P`.
    pub patch_size: usize,
    /// `G`, side of the positional-embedding grid.
    pub pos_grid: usize,
    /// `F`, DPT features.
    pub features: usize,
    /// `C_0..C_3`.
    pub out_channels: [usize; 4],
    /// `F_h`.
    pub head_hidden: usize,
    /// `l_0..l_3`.
    pub intermediate_layers: [usize; 4],
    /// Depth completion or relative.
    pub kind: ModelKind,
    /// Head activation.
    pub head: HeadActivation,
    /// Preprocessing target size.
    pub input_size: usize,
    /// `f_c` in pixels (dc only; the default for relative models).
    pub canonical_focal: f64,
    /// Metres (dc only).
    pub d_min: f64,
    /// Metres (dc only).
    pub d_max: f64,
    /// Focal reference (dc only).
    pub focal_reference: FocalReference,
    /// SHA-256 of the file `convert` read, when known.
    pub source_sha256: Option<String>,
}

impl ModelConfig {
    /// Combines the shapes with `sources` (priority order, key by key), conventions and
    /// defaults, and validates the result (spec 2.2, 2.3).
    pub(crate) fn resolve(shapes: &Shapes, sources: &[PartialConfig]) -> Result<ModelConfig> {
        let given = PartialConfig::first_of(sources);
        let (d, l) = (shapes.embed_dim, shapes.depth);
        let convention = match (d, l) {
            (384, 12) => Some((6, [2, 5, 8, 11])),
            (768, 12) => Some((12, [2, 5, 8, 11])),
            (1024, 24) => Some((16, [4, 11, 17, 23])),
            _ => None,
        };
        let bad = |key: &str, reason: String| Error::Config {
            source_name: "configuration".to_string(),
            key: key.to_string(),
            reason,
        };
        let no_source = |key: &str| {
            bad(
                key,
                format!("not given by any source, and no convention for D = {d}, L = {l}"),
            )
        };
        let num_heads = given
            .num_heads
            .or(convention.map(|c| c.0))
            .ok_or_else(|| no_source("num_heads"))?;
        let intermediate_layers = given
            .intermediate_layers
            .or(convention.map(|c| c.1))
            .ok_or_else(|| no_source("intermediate_layers"))?;
        if num_heads == 0 || d % num_heads != 0 {
            return Err(bad(
                "num_heads",
                format!("value {num_heads} does not divide D = {d}"),
            ));
        }
        if intermediate_layers.windows(2).any(|w| w[0] >= w[1]) || intermediate_layers[3] >= l {
            return Err(bad(
                "intermediate_layers",
                format!(
                    "value {intermediate_layers:?} must be strictly increasing and within [0, {}]",
                    l - 1
                ),
            ));
        }
        let natural_kind = if shapes.in_channels == 4 {
            ModelKind::Dc
        } else {
            ModelKind::Relative
        };
        let kind = given.model_kind.unwrap_or(natural_kind);
        if kind != natural_kind {
            return Err(bad(
                "model_kind",
                format!(
                    "value {kind} does not match the {} input channels of the patch embedding",
                    shapes.in_channels
                ),
            ));
        }
        if let Some(p) = given.patch_size.filter(|&p| p != shapes.patch_size) {
            return Err(bad(
                "patch_size",
                format!(
                    "value {p} differs from the patch-embedding kernel size {}",
                    shapes.patch_size
                ),
            ));
        }
        let head = given.head.unwrap_or(match kind {
            ModelKind::Dc => HeadActivation::Sigmoid,
            ModelKind::Relative => HeadActivation::Relu,
        });
        // Pipeline constants apply to dc models only; relative models keep the defaults.
        let dc = |v: Option<f64>, default: f64| {
            if kind == ModelKind::Dc {
                v.unwrap_or(default)
            } else {
                default
            }
        };
        let d_min = dc(given.d_min, 0.5);
        let d_max = dc(given.d_max, 80.0);
        if d_max <= d_min {
            return Err(bad(
                "d_max",
                format!("value {d_max} must exceed d_min = {d_min}"),
            ));
        }
        Ok(ModelConfig {
            embed_dim: d,
            depth: l,
            num_heads,
            mlp_dim: shapes.mlp_dim,
            in_channels: shapes.in_channels,
            patch_size: shapes.patch_size,
            pos_grid: shapes.pos_grid,
            features: shapes.features,
            out_channels: shapes.out_channels,
            head_hidden: shapes.head_hidden,
            intermediate_layers,
            kind,
            head,
            input_size: given.input_size.unwrap_or(518),
            canonical_focal: dc(given.canonical_focal, 900.0),
            d_min,
            d_max,
            focal_reference: if kind == ModelKind::Dc {
                given.focal_reference.unwrap_or(FocalReference::Image)
            } else {
                FocalReference::Image
            },
            source_sha256: given.source_sha256,
        })
    }
}
