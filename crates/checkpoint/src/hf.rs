//! The Hugging Face transformers layout (`DepthAnythingForDepthEstimation`, spec section 8):
//! detection, key mapping to the original layout and its `config.json`.

use std::collections::BTreeMap;
use std::path::Path;

use dcomplete_net::{HeadActivation, PartialConfig};
use serde_json::Value;

use crate::raw::{DType, RawTensor};
use crate::Error;

/// Which key layout a set of tensors uses (spec 8.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// DAV2 repository keys (`pretrained.*`, `depth_head.*`).
    Original,
    /// transformers keys (`backbone.*`, `neck.*`, `head.*`).
    HuggingFace,
}

/// Decides the layout from the key set: any `backbone.embeddings.` key means HF, any
/// `pretrained.` key means original; both or neither is an error.
pub(crate) fn detect_layout<'a>(
    keys: impl Iterator<Item = &'a String> + Clone,
    path: &Path,
) -> Result<Layout, Error> {
    let hf = keys.clone().any(|k| k.starts_with("backbone.embeddings."));
    let original = keys.clone().any(|k| k.starts_with("pretrained."));
    match (hf, original) {
        (true, false) => Ok(Layout::HuggingFace),
        (false, true) => Ok(Layout::Original),
        (true, true) => Err(Error::format(
            path,
            "tensor keys mix the original layout (pretrained.*) and the Hugging Face layout (backbone.embeddings.*)",
        )),
        (false, false) => Err(Error::format(
            path,
            "tensor keys are in neither the original layout (pretrained.*) nor the Hugging Face layout (backbone.embeddings.*)",
        )),
    }
}

/// Where an HF tensor goes in the original layout.
enum Target {
    /// The whole tensor, renamed.
    Whole(String),
    /// One third (0 = query, 1 = key, 2 = value) of `pretrained.blocks.{i}.attn.qkv.{t}`.
    QkvPart(String, usize),
}

/// Maps one HF key (spec 8.2); `None` for a key that has no place in the original layout.
fn map_key(key: &str) -> Option<Target> {
    let whole = |s: String| Some(Target::Whole(s));
    let is_t = |t: &str| t == "weight" || t == "bias";
    if let Some(rest) = key.strip_prefix("backbone.embeddings.") {
        return match rest {
            "cls_token" => whole("pretrained.cls_token".into()),
            "mask_token" => whole("pretrained.mask_token".into()),
            "position_embeddings" => whole("pretrained.pos_embed".into()),
            _ => match rest.strip_prefix("patch_embeddings.projection.") {
                Some(t) if is_t(t) => whole(format!("pretrained.patch_embed.proj.{t}")),
                _ => None,
            },
        };
    }
    if let Some(t) = key.strip_prefix("backbone.layernorm.") {
        return is_t(t).then(|| Target::Whole(format!("pretrained.norm.{t}")));
    }
    if let Some(rest) = key.strip_prefix("backbone.encoder.layer.") {
        let (i, rest) = split_index(rest)?;
        let block = format!("pretrained.blocks.{i}");
        if rest == "layer_scale1.lambda1" {
            return whole(format!("{block}.ls1.gamma"));
        }
        if rest == "layer_scale2.lambda1" {
            return whole(format!("{block}.ls2.gamma"));
        }
        let (module, t) = rest.rsplit_once('.')?;
        if !is_t(t) {
            return None;
        }
        let qkv = format!("{block}.attn.qkv.{t}");
        return match module {
            "norm1" | "norm2" | "mlp.fc1" | "mlp.fc2" => whole(format!("{block}.{module}.{t}")),
            "attention.attention.query" | "attention.q_proj" => Some(Target::QkvPart(qkv, 0)),
            "attention.attention.key" | "attention.k_proj" => Some(Target::QkvPart(qkv, 1)),
            "attention.attention.value" | "attention.v_proj" => Some(Target::QkvPart(qkv, 2)),
            "attention.output.dense" | "attention.o_proj" => {
                whole(format!("{block}.attn.proj.{t}"))
            }
            _ => None,
        };
    }
    if let Some(rest) = key.strip_prefix("neck.reassemble_stage.layers.") {
        let (k, rest) = split_index(rest)?;
        let (module, t) = rest.rsplit_once('.')?;
        return match (module, k) {
            ("projection", 0..=3) if is_t(t) => whole(format!("depth_head.projects.{k}.{t}")),
            ("resize", 0 | 1 | 3) if is_t(t) => whole(format!("depth_head.resize_layers.{k}.{t}")),
            _ => None,
        };
    }
    if let Some(rest) = key.strip_prefix("neck.convs.") {
        let (k, rest) = split_index(rest)?;
        return (k <= 3 && rest == "weight")
            .then(|| Target::Whole(format!("depth_head.scratch.layer{}_rn.weight", k + 1)));
    }
    if let Some(rest) = key.strip_prefix("neck.fusion_stage.layers.") {
        let (m, rest) = split_index(rest)?;
        if m > 3 {
            return None;
        }
        let refinenet = format!("depth_head.scratch.refinenet{}", 4 - m);
        let (module, t) = rest.rsplit_once('.')?;
        if !is_t(t) {
            return None;
        }
        if module == "projection" {
            return whole(format!("{refinenet}.out_conv.{t}"));
        }
        let (unit, conv) = module.split_once('.')?;
        let u = unit.strip_prefix("residual_layer")?;
        let v = conv.strip_prefix("convolution")?;
        return (matches!(u, "1" | "2") && matches!(v, "1" | "2"))
            .then(|| Target::Whole(format!("{refinenet}.resConfUnit{u}.conv{v}.{t}")));
    }
    if let Some(rest) = key.strip_prefix("head.") {
        let (conv, t) = rest.split_once('.')?;
        if !is_t(t) {
            return None;
        }
        let target = match conv {
            "conv1" => "output_conv1",
            "conv2" => "output_conv2.0",
            "conv3" => "output_conv2.2",
            _ => return None,
        };
        return whole(format!("depth_head.scratch.{target}.{t}"));
    }
    None
}

/// Splits `"12.rest"` into `(12, "rest")`; only plain decimal indices are accepted.
fn split_index(s: &str) -> Option<(usize, &str)> {
    let (i, rest) = s.split_once('.')?;
    if i.is_empty() || !i.bytes().all(|b| b.is_ascii_digit()) || (i.len() > 1 && i.starts_with('0'))
    {
        return None;
    }
    Some((i.parse().ok()?, rest))
}

/// Renames HF tensors to the original layout and concatenates query, key and value into qkv.
pub(crate) fn to_original(
    hf: BTreeMap<String, RawTensor>,
    path: &Path,
) -> Result<BTreeMap<String, RawTensor>, Error> {
    let mut out = BTreeMap::new();
    let mut parts: BTreeMap<String, [Option<(String, RawTensor)>; 3]> = BTreeMap::new();
    for (key, t) in hf {
        match map_key(&key) {
            Some(Target::Whole(name)) => {
                if out.contains_key(&name) {
                    return Err(Error::format(
                        path,
                        format!("tensor `{key}` maps to `{name}`, which another tensor already gave"),
                    ));
                }
                out.insert(name, t);
            }
            Some(Target::QkvPart(name, which)) => {
                let slot = &mut parts.entry(name).or_default()[which];
                if let Some((other, _)) = slot {
                    return Err(Error::format(
                        path,
                        format!("tensors `{other}` and `{key}` both map to the same part of qkv"),
                    ));
                }
                *slot = Some((key, t));
            }
            None => {
                return Err(Error::format(
                    path,
                    format!("unexpected tensor `{key}` with shape {:?} (not part of the Hugging Face Depth Anything layout)", t.shape),
                ))
            }
        }
    }
    for (name, [q, k, v]) in parts {
        let mut pieces = Vec::with_capacity(3);
        for (part, role) in [q, k, v].into_iter().zip(["query", "key", "value"]) {
            match part {
                Some(p) => pieces.push(p),
                None => {
                    return Err(Error::format(
                        path,
                        format!("missing the {role} tensor for `{name}` (query, key and value are all needed)"),
                    ))
                }
            }
        }
        let shape0 = pieces[0].1.shape.clone();
        if let Some((key, t)) = pieces.iter().find(|(_, t)| t.shape != shape0) {
            return Err(Error::format(
                path,
                format!(
                    "tensor `{key}` has shape {:?}, but `{}` has {shape0:?}: query, key and value must agree",
                    t.shape, pieces[0].0
                ),
            ));
        }
        let Some((&rows, rest)) = shape0.split_first() else {
            return Err(Error::format(
                path,
                format!("tensor `{}` is a scalar", pieces[0].0),
            ));
        };
        let mut shape = vec![rows * 3];
        shape.extend_from_slice(rest);
        let dtype = if pieces.iter().all(|(_, t)| t.dtype == pieces[0].1.dtype) {
            pieces[0].1.dtype
        } else {
            DType::F32
        };
        let data = pieces.into_iter().flat_map(|(_, t)| t.data).collect();
        out.insert(name, RawTensor { shape, dtype, data });
    }
    Ok(out)
}

/// Shape-derived quantities that an HF config restates (spec 2.1), by symbol.
/// A quantity whose tensor is absent or malformed is left out (the network crate reports
/// those precisely later).
fn shape_facts(t: &BTreeMap<String, RawTensor>) -> BTreeMap<&'static str, Value> {
    let dim = |name: &str, axis: usize| t.get(name).and_then(|x| x.shape.get(axis).copied());
    let mut m = BTreeMap::new();
    let mut put = |k: &'static str, v: Option<usize>| {
        if let Some(v) = v {
            m.insert(k, Value::from(v));
        }
    };
    put("D", dim("pretrained.patch_embed.proj.weight", 0));
    put("C_in", dim("pretrained.patch_embed.proj.weight", 1));
    put("P", dim("pretrained.patch_embed.proj.weight", 2));
    put("M", dim("pretrained.blocks.0.mlp.fc1.weight", 0));
    put("F", dim("depth_head.scratch.layer1_rn.weight", 0));
    put("F_h", dim("depth_head.scratch.output_conv2.0.weight", 0));
    let blocks = t
        .keys()
        .filter_map(|k| {
            k.strip_prefix("pretrained.blocks.")?
                .split_once('.')?
                .0
                .parse::<usize>()
                .ok()
        })
        .max()
        .map(|l| l + 1);
    put("L", blocks);
    let cs: Option<Vec<usize>> = (0..4)
        .map(|k| dim(&format!("depth_head.projects.{k}.weight"), 0))
        .collect();
    if let Some(cs) = cs {
        m.insert("C", Value::from(cs));
    }
    m
}

/// `true` if a parsed `config.json` is a Hugging Face Depth Anything config.
pub(crate) fn is_hf_config(v: &Value) -> bool {
    v.get("model_type").and_then(Value::as_str) == Some("depth_anything")
}

/// Validates an HF `config.json` against spec 8.3 and the (original-layout) weights; returns
/// what it gives: heads, intermediate layers and head activation.
pub(crate) fn read_config(
    v: &Value,
    tensors: &BTreeMap<String, RawTensor>,
    path: &Path,
) -> Result<PartialConfig, Error> {
    let err = |field: &str, reason: String| Error::config(path, field, reason);
    let shapes = shape_facts(tensors);
    let backbone = match v.get("backbone_config") {
        None | Some(Value::Null) => None,
        Some(b @ Value::Object(_)) => Some(b),
        Some(other) => {
            return Err(err(
                "backbone_config",
                format!("must be an object, found {other}"),
            ))
        }
    };
    let field = |name: &str| -> Option<(String, &Value)> {
        let (obj, key) = match name.strip_prefix("backbone_config.") {
            Some(k) => (backbone?, k),
            None => (v, name),
        };
        match obj.get(key) {
            None | Some(Value::Null) => None,
            Some(x) => Some((name.to_owned(), x)),
        }
    };
    // Fixed architecture choices that must hold when present.
    let fixed: [(&str, Value); 7] = [
        (
            "reassemble_factors",
            serde_json::json!([4.0, 2.0, 1.0, 0.5]),
        ),
        ("head_in_index", Value::from(-1)),
        ("backbone_config.layer_norm_eps", Value::from(1e-6)),
        ("backbone_config.hidden_act", Value::from("gelu")),
        ("backbone_config.use_swiglu_ffn", Value::from(false)),
        ("backbone_config.apply_layernorm", Value::from(true)),
        ("backbone_config.qkv_bias", Value::from(true)),
    ];
    for (name, want) in &fixed {
        if let Some((name, got)) = field(name) {
            if !json_equal(got, want) {
                return Err(err(&name, format!("must be {want}, found {got}")));
            }
        }
    }
    // Fields restating shapes.
    let restated: [(&str, &str); 10] = [
        ("backbone_config.hidden_size", "D"),
        ("backbone_config.num_hidden_layers", "L"),
        ("backbone_config.num_channels", "C_in"),
        ("backbone_config.patch_size", "P"),
        ("reassemble_hidden_size", "D"),
        ("neck_hidden_sizes", "C"),
        ("fusion_hidden_size", "F"),
        ("head_hidden_size", "F_h"),
        ("patch_size", "P"),
        ("backbone_config.mlp_ratio", "M"),
    ];
    for (name, quantity) in restated {
        let (Some((name, got)), Some(shape)) = (field(name), shapes.get(quantity)) else {
            continue;
        };
        let agrees = if quantity == "M" {
            // mlp_ratio * D = M
            match (
                got.as_f64(),
                shapes.get("D").and_then(Value::as_f64),
                shape.as_f64(),
            ) {
                (Some(r), Some(d), Some(m)) => (r * d - m).abs() < 1e-6,
                _ => false,
            }
        } else {
            json_equal(got, shape)
        };
        if !agrees {
            let what = if quantity == "M" {
                format!(
                    "times D = {} must equal the MLP width M = {shape}",
                    shapes.get("D").cloned().unwrap_or(Value::Null)
                )
            } else {
                format!("must equal {quantity} = {shape} from the weights")
            };
            return Err(err(&name, format!("{got} {what}")));
        }
    }
    let mut out = PartialConfig::default();
    if let Some((name, x)) = field("backbone_config.num_attention_heads") {
        out.num_heads = Some(
            x.as_u64()
                .and_then(|n| usize::try_from(n).ok())
                .filter(|&n| n > 0)
                .ok_or_else(|| err(&name, format!("must be a positive integer, found {x}")))?,
        );
    }
    out.intermediate_layers = match (
        field("backbone_config.out_indices"),
        field("backbone_config.out_features"),
    ) {
        (Some((name, x)), _) => Some(stages_to_layers(&name, x, |s| s.as_i64(), &err)?),
        (None, Some((name, x))) => Some(stages_to_layers(
            &name,
            x,
            |s| s.as_str()?.strip_prefix("stage")?.parse().ok(),
            &err,
        )?),
        (None, None) => None,
    };
    if let Some((name, x)) = field("depth_estimation_type") {
        out.head = Some(match x.as_str() {
            Some("relative") => HeadActivation::Relu,
            Some("metric") => match field("max_depth") {
                None => HeadActivation::Sigmoid,
                Some((_, m)) if m.as_f64() == Some(1.0) => HeadActivation::Sigmoid,
                Some((mname, m)) => {
                    return Err(err(
                        &mname,
                        format!("{m} with depth_estimation_type \"metric\": metric DAV2 models (sigmoid times max_depth metres) are neither a dcomplete nor a relative model; only max_depth 1 is accepted"),
                    ))
                }
            },
            _ => return Err(err(&name, format!("must be \"relative\" or \"metric\", found {x}"))),
        });
    }
    Ok(out)
}

/// HF stage numbers (1-based; stage 0 is the embedding) -> 0-based block indices.
fn stages_to_layers(
    name: &str,
    x: &Value,
    stage: impl Fn(&Value) -> Option<i64>,
    err: &impl Fn(&str, String) -> Error,
) -> Result<[usize; 4], Error> {
    let items = x
        .as_array()
        .ok_or_else(|| err(name, format!("must be a list, found {x}")))?;
    let layers: Vec<usize> = items
        .iter()
        .map(|s| match stage(s) {
            Some(n) if n >= 1 => usize::try_from(n - 1).ok(),
            _ => None,
        })
        .collect::<Option<_>>()
        .ok_or_else(|| err(name, format!("{x}: every stage must be a block output (stage 1 or later; stage 0 is the embedding)")))?;
    layers.try_into().map_err(|l: Vec<usize>| {
        err(
            name,
            format!("{x}: needs exactly 4 stages, found {}", l.len()),
        )
    })
}

/// JSON equality that treats `4` and `4.0` as equal.
fn json_equal(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| json_equal(p, q))
        }
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(shape: &[usize], start: f32) -> RawTensor {
        let n = shape.iter().product();
        RawTensor {
            shape: shape.to_vec(),
            dtype: DType::F16,
            data: (0..n).map(|i| start + i as f32).collect(),
        }
    }

    fn whole(key: &str) -> String {
        match map_key(key) {
            Some(Target::Whole(s)) => s,
            _ => panic!("{key} did not map to a whole tensor"),
        }
    }

    #[test]
    fn every_table_row_maps() {
        let rows = [
            ("backbone.embeddings.mask_token", "pretrained.mask_token"),
            (
                "backbone.embeddings.patch_embeddings.projection.bias",
                "pretrained.patch_embed.proj.bias",
            ),
            (
                "backbone.encoder.layer.11.layer_scale2.lambda1",
                "pretrained.blocks.11.ls2.gamma",
            ),
            (
                "backbone.encoder.layer.3.attention.o_proj.weight",
                "pretrained.blocks.3.attn.proj.weight",
            ),
            (
                "backbone.encoder.layer.3.attention.output.dense.bias",
                "pretrained.blocks.3.attn.proj.bias",
            ),
            (
                "backbone.encoder.layer.0.mlp.fc2.bias",
                "pretrained.blocks.0.mlp.fc2.bias",
            ),
            (
                "neck.reassemble_stage.layers.3.resize.weight",
                "depth_head.resize_layers.3.weight",
            ),
            ("neck.convs.2.weight", "depth_head.scratch.layer3_rn.weight"),
            (
                "neck.fusion_stage.layers.0.residual_layer1.convolution2.bias",
                "depth_head.scratch.refinenet4.resConfUnit1.conv2.bias",
            ),
            (
                "neck.fusion_stage.layers.3.projection.weight",
                "depth_head.scratch.refinenet1.out_conv.weight",
            ),
            ("head.conv3.bias", "depth_head.scratch.output_conv2.2.bias"),
        ];
        for (hf, original) in rows {
            assert_eq!(whole(hf), original, "{hf}");
        }
        for key in [
            "neck.reassemble_stage.layers.2.resize.weight", // resize 2 is the identity
            "neck.convs.4.weight",
            "neck.convs.0.bias",
            "neck.fusion_stage.layers.4.projection.weight",
            "neck.fusion_stage.layers.1.residual_layer3.convolution1.weight",
            "backbone.encoder.layer.01.norm1.weight",
            "backbone.encoder.layer.0.mlp.w12.weight",
            "head.conv4.weight",
            "backbone.embeddings.register_tokens",
        ] {
            assert!(map_key(key).is_none(), "{key} should be unexpected");
        }
    }

    #[test]
    fn qkv_is_concatenated_in_query_key_value_order() {
        let mut hf = BTreeMap::new();
        let p = "backbone.encoder.layer.0.attention";
        hf.insert(format!("{p}.attention.key.weight"), t(&[2, 3], 100.0));
        hf.insert(format!("{p}.q_proj.weight"), t(&[2, 3], 0.0)); // transformers 5 alias
        hf.insert(format!("{p}.attention.value.weight"), t(&[2, 3], 200.0));
        let out = to_original(hf, Path::new("x")).unwrap();
        let qkv = &out["pretrained.blocks.0.attn.qkv.weight"];
        assert_eq!(qkv.shape, [6, 3]);
        assert_eq!(qkv.dtype, DType::F16);
        let expect: Vec<f32> = (0..6)
            .map(|i| i as f32)
            .chain((0..6).map(|i| 100.0 + i as f32))
            .chain((0..6).map(|i| 200.0 + i as f32))
            .collect();
        assert_eq!(qkv.data, expect);
    }

    #[test]
    fn missing_or_duplicate_parts_and_unexpected_keys_are_named() {
        let p = "backbone.encoder.layer.2.attention";
        let mut hf = BTreeMap::new();
        hf.insert(format!("{p}.attention.query.bias"), t(&[2], 0.0));
        hf.insert(format!("{p}.attention.key.bias"), t(&[2], 0.0));
        let msg = to_original(hf.clone(), Path::new("x"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("value") && msg.contains("pretrained.blocks.2.attn.qkv.bias"),
            "{msg}"
        );
        hf.insert(format!("{p}.q_proj.bias"), t(&[2], 0.0));
        let msg = to_original(hf.clone(), Path::new("x"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("both map"), "{msg}");
        hf.remove(&format!("{p}.q_proj.bias"));
        hf.insert(format!("{p}.attention.value.bias"), t(&[3], 0.0));
        let msg = to_original(hf.clone(), Path::new("x"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("must agree"), "{msg}");
        let mut hf = BTreeMap::new();
        hf.insert(
            "backbone.embeddings.register_tokens".to_owned(),
            t(&[1, 4, 2], 0.0),
        );
        let msg = to_original(hf, Path::new("x")).unwrap_err().to_string();
        assert!(
            msg.contains("unexpected tensor `backbone.embeddings.register_tokens`"),
            "{msg}"
        );
    }

    #[test]
    fn layout_detection() {
        let keys = |k: &[&str]| k.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let p = Path::new("f");
        let hf = keys(&["backbone.embeddings.cls_token", "head.conv1.weight"]);
        assert_eq!(detect_layout(hf.iter(), p).unwrap(), Layout::HuggingFace);
        let orig = keys(&["pretrained.cls_token", "depth_head.projects.0.weight"]);
        assert_eq!(detect_layout(orig.iter(), p).unwrap(), Layout::Original);
        let mixed = keys(&["pretrained.cls_token", "backbone.embeddings.cls_token"]);
        assert!(detect_layout(mixed.iter(), p)
            .unwrap_err()
            .to_string()
            .contains("mix"));
        let neither = keys(&["encoder.weight"]);
        assert!(detect_layout(neither.iter(), p)
            .unwrap_err()
            .to_string()
            .contains("neither"));
    }
}
