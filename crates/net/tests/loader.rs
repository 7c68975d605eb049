//! Loader and configuration errors: each names the tensor or key at fault.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dcomplete_net::parity;
use dcomplete_net::{
    DepthModel, Error, HeadActivation, ModelKind, PartialConfig, Tensor, WeightMap,
};

fn tiny_dir() -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/tiny")).to_path_buf()
}

fn tiny_weights() -> WeightMap {
    WeightMap::read_safetensors(&tiny_dir().join("model.safetensors")).unwrap()
}

fn tiny_config() -> PartialConfig {
    let path = tiny_dir().join("config.json");
    let value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (config, warnings) = PartialConfig::from_config_json(&value, &path).unwrap();
    assert!(warnings.is_empty());
    config
}

fn load_err(w: WeightMap) -> Error {
    match DepthModel::from_weights(w, &[tiny_config()]) {
        Ok(_) => panic!("loading should fail"),
        Err(e) => e,
    }
}

fn meta(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn meta_err(pairs: &[(&str, &str)]) -> String {
    PartialConfig::from_metadata(&meta(pairs))
        .expect_err("metadata should be rejected")
        .to_string()
}

#[test]
fn tiny_loads_through_config_json_with_shape_derived_sizes() {
    let (model, warnings) = DepthModel::from_weights(tiny_weights(), &[tiny_config()]).unwrap();
    assert!(warnings.is_empty());
    let c = model.config();
    assert_eq!(
        (c.embed_dim, c.depth, c.num_heads, c.mlp_dim),
        (48, 4, 2, 192)
    );
    assert_eq!((c.in_channels, c.patch_size, c.pos_grid), (4, 14, 6));
    assert_eq!(
        (c.features, c.out_channels, c.head_hidden),
        (16, [8, 16, 24, 32], 32)
    );
    assert_eq!(
        (c.kind, c.head, c.input_size),
        (ModelKind::Dc, HeadActivation::Sigmoid, 70)
    );
    assert_eq!(model.parameter_count(), 221_617);
}

#[test]
fn missing_tensor_is_named_with_its_shape() {
    let mut w = tiny_weights();
    w.tensors.remove("pretrained.blocks.1.attn.proj.bias");
    let e = load_err(w);
    assert!(
        matches!(&e, Error::MissingTensor { tensor, .. } if tensor == "pretrained.blocks.1.attn.proj.bias"),
        "{e}"
    );
    assert!(e.to_string().contains("[48]"), "{e}");
}

#[test]
fn unexpected_tensor_is_named() {
    let mut w = tiny_weights();
    w.tensors.insert(
        "depth_head.scratch.extra.weight".into(),
        Tensor::new(vec![2], vec![0.0; 2]).unwrap(),
    );
    let e = load_err(w);
    assert!(
        e.to_string()
            .contains("unexpected tensor `depth_head.scratch.extra.weight`"),
        "{e}"
    );
    // A SwiGLU MLP tensor (ViT-G) is unexpected as well.
    let mut w = tiny_weights();
    w.tensors.insert(
        "pretrained.blocks.0.mlp.w12.weight".into(),
        Tensor::new(vec![1], vec![0.0]).unwrap(),
    );
    assert!(load_err(w)
        .to_string()
        .contains("pretrained.blocks.0.mlp.w12.weight"));
}

#[test]
fn misshaped_tensor_names_both_shapes() {
    let mut w = tiny_weights();
    w.tensors.insert(
        "depth_head.scratch.output_conv1.bias".into(),
        Tensor::new(vec![7], vec![0.0; 7]).unwrap(),
    );
    let e = load_err(w).to_string();
    assert!(
        e.contains("depth_head.scratch.output_conv1.bias")
            && e.contains("[8]")
            && e.contains("[7]"),
        "{e}"
    );
    // Optional tensors are shape-checked when present ...
    let mut w = tiny_weights();
    w.tensors.insert(
        "pretrained.mask_token".into(),
        Tensor::new(vec![1, 3], vec![0.0; 3]).unwrap(),
    );
    assert!(load_err(w).to_string().contains("pretrained.mask_token"));
}

#[test]
fn optional_tensors_may_be_absent() {
    let mut w = tiny_weights();
    let before = w.tensors.len();
    w.tensors
        .retain(|k, _| k != "pretrained.mask_token" && !k.contains("refinenet4.resConfUnit1"));
    assert_eq!(w.tensors.len(), before - 5);
    let (model, _) = DepthModel::from_weights(w, &[tiny_config()]).unwrap();
    let x = WeightMap::read_safetensors(&tiny_dir().join("input.safetensors")).unwrap();
    let (full, _) = DepthModel::from_weights(tiny_weights(), &[tiny_config()]).unwrap();
    let input = &x.tensors["input"];
    assert_eq!(model.forward(input).unwrap(), full.forward(input).unwrap());
}

#[test]
fn shape_rules_of_spec_2_1_are_enforced() {
    // A gap in the block indices.
    let mut w = tiny_weights();
    w.tensors
        .retain(|k, _| !k.starts_with("pretrained.blocks.2."));
    assert!(load_err(w).to_string().contains("block 2 is missing"));
    // pos_embed rows - 1 not a perfect square.
    let mut w = tiny_weights();
    w.tensors.insert(
        "pretrained.pos_embed".into(),
        Tensor::new(vec![1, 36, 48], vec![0.0; 36 * 48]).unwrap(),
    );
    assert!(load_err(w).to_string().contains("pretrained.pos_embed"));
    // Odd F.
    let mut w = tiny_weights();
    w.tensors.insert(
        "depth_head.scratch.layer1_rn.weight".into(),
        Tensor::new(vec![15, 8, 3, 3], vec![0.0; 15 * 72]).unwrap(),
    );
    assert!(load_err(w)
        .to_string()
        .contains("depth_head.scratch.layer1_rn.weight"));
}

#[test]
fn unsupported_dtype_and_truncated_file_are_errors() {
    let bytes = [0u8; 8];
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::I32, vec![2], &bytes).unwrap();
    let file = safetensors::serialize([("weird", view)], None).unwrap();
    let e = WeightMap::from_safetensors_bytes(&file, "t.safetensors")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`weird`") && e.contains("I32") && e.contains("t.safetensors"),
        "{e}"
    );
    let good = std::fs::read(tiny_dir().join("model.safetensors")).unwrap();
    let e =
        WeightMap::from_safetensors_bytes(&good[..good.len() / 2], "half.safetensors").unwrap_err();
    assert!(matches!(e, Error::Safetensors { .. }), "{e}");
    assert!(WeightMap::from_safetensors_bytes(&[1, 2, 3], "tiny").is_err());
}

#[test]
fn hyperparameters_without_any_source_are_an_error_naming_d_and_l() {
    let e = DepthModel::from_weights(tiny_weights(), &[])
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("num_heads") && e.contains("D = 48") && e.contains("L = 4"),
        "{e}"
    );
}

#[test]
fn resolved_values_are_validated() {
    let with = |f: &dyn Fn(&mut PartialConfig)| {
        let mut c = tiny_config();
        f(&mut c);
        DepthModel::from_weights(tiny_weights(), &[c])
            .err()
            .map(|e| e.to_string())
    };
    assert!(with(&|c| c.num_heads = Some(5))
        .unwrap()
        .contains("num_heads"));
    assert!(with(&|c| c.intermediate_layers = Some([0, 1, 2, 4]))
        .unwrap()
        .contains("intermediate_layers"));
    assert!(with(&|c| c.model_kind = Some(ModelKind::Relative))
        .unwrap()
        .contains("model_kind"));
    assert!(with(&|c| c.patch_size = Some(16))
        .unwrap()
        .contains("patch_size"));
    // Overrides come first and win key by key.
    let overrides = PartialConfig {
        head: Some(HeadActivation::Relu),
        ..Default::default()
    };
    let (model, _) = DepthModel::from_weights(tiny_weights(), &[overrides, tiny_config()]).unwrap();
    assert_eq!(model.config().head, HeadActivation::Relu);
    assert_eq!(model.config().num_heads, 2);
}

#[test]
fn metadata_values_are_typed_and_checked() {
    let (c, warnings) = PartialConfig::from_metadata(&meta(&[
        ("format", "pt"),
        ("dcomplete.format_version", "1"),
        ("dcomplete.num_heads", "4"),
        ("dcomplete.intermediate_layers", "[0, 2,3,4]"),
        ("dcomplete.head", "relu"),
        ("dcomplete.d_min", "0.25"),
        ("dcomplete.colour", "blue"),
    ]))
    .unwrap();
    assert_eq!(c.num_heads, Some(4));
    assert_eq!(c.intermediate_layers, Some([0, 2, 3, 4]));
    assert_eq!(c.head, Some(HeadActivation::Relu));
    assert_eq!(c.d_min, Some(0.25));
    assert_eq!(warnings.len(), 1);
    assert!(warnings[0].contains("dcomplete.colour"));

    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.num_heads", "abc"),
    ]);
    assert!(
        e.contains("dcomplete.num_heads") && e.contains("abc"),
        "{e}"
    );
    let e = meta_err(&[("dcomplete.num_heads", "4")]);
    assert!(e.contains("format_version"), "{e}");
    let e = meta_err(&[
        ("dcomplete.format_version", "2"),
        ("dcomplete.num_heads", "4"),
    ]);
    assert!(e.contains("format_version") && e.contains('2'), "{e}");
    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.intermediate_layers", "[3,2,5,8]"),
    ]);
    assert!(
        e.contains("intermediate_layers") && e.contains("[3,2,5,8]"),
        "{e}"
    );
    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.head", "tanh"),
    ]);
    assert!(e.contains("dcomplete.head") && e.contains("tanh"), "{e}");
    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.input_size", "13"),
    ]);
    assert!(e.contains("input_size"), "{e}");
    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.d_min", "5"),
        ("dcomplete.d_max", "2"),
    ]);
    assert!(e.contains("d_max"), "{e}");
    let e = meta_err(&[
        ("dcomplete.format_version", "1"),
        ("dcomplete.source_sha256", "ABC"),
    ]);
    assert!(e.contains("source_sha256"), "{e}");
}

#[test]
fn config_json_kinds_and_merge_warnings() {
    let file = Path::new("dir/config.json");
    let hf = serde_json::json!({"model_type": "depth_anything", "num_attention_heads": 6});
    let (c, warnings) = PartialConfig::from_config_json(&hf, file).unwrap();
    assert_eq!(c, PartialConfig::default());
    assert!(warnings[0].contains("Hugging Face"));
    let (_, warnings) =
        PartialConfig::from_config_json(&serde_json::json!({"num_heads": 6}), file).unwrap();
    assert!(warnings[0].contains("ignored"));
    let bad = serde_json::json!({"format_version": 1, "num_heads": 6.5});
    let e = PartialConfig::from_config_json(&bad, file)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dir/config.json") && e.contains("num_heads") && e.contains("6.5"),
        "{e}"
    );

    let meta_cfg = PartialConfig {
        num_heads: Some(4),
        ..Default::default()
    };
    let file_cfg = PartialConfig {
        num_heads: Some(2),
        input_size: Some(70),
        ..Default::default()
    };
    let (merged, warnings) = meta_cfg.merge(&file_cfg, "metadata", "config.json");
    assert_eq!((merged.num_heads, merged.input_size), (Some(4), Some(70)));
    assert_eq!(warnings.len(), 1);
    assert!(
        warnings[0].contains("num_heads") && warnings[0].contains('4') && warnings[0].contains('2')
    );
}

#[test]
fn relative_model_loads_from_metadata_only() {
    let path = tiny_dir().join("relative/model.safetensors");
    let (model, warnings) = DepthModel::load(&path, &PartialConfig::default()).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    let c = model.config();
    assert_eq!(
        (c.kind, c.head, c.num_heads, c.intermediate_layers),
        (ModelKind::Relative, HeadActivation::Relu, 4, [0, 2, 3, 4])
    );
    assert_eq!(model.parameter_count(), 110_573);
}

#[test]
fn input_shape_is_checked() {
    let (model, _) = DepthModel::from_weights(tiny_weights(), &[tiny_config()]).unwrap();
    let e = model
        .forward(&Tensor::new(vec![1, 4, 70, 97], vec![0.0; 4 * 70 * 97]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("70") && e.contains("97"), "{e}");
    let e = model
        .forward(&Tensor::new(vec![1, 3, 70, 98], vec![0.0; 3 * 70 * 98]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 channels"), "{e}");
}

#[test]
fn parity_rejects_unknown_stages_and_wrong_shapes() {
    let (model, _) = DepthModel::from_weights(tiny_weights(), &[tiny_config()]).unwrap();
    let input = WeightMap::read_safetensors(&tiny_dir().join("input.safetensors"))
        .unwrap()
        .tensors
        .remove("input")
        .unwrap();
    let stage = |name: &str, shape: Vec<usize>| {
        let n = shape.iter().product();
        WeightMap {
            tensors: [(name.to_string(), Tensor::new(shape, vec![0.0; n]).unwrap())].into(),
            metadata: BTreeMap::new(),
        }
    };
    let e = parity::run(&model, &input, &stage("dpt.path5", vec![1]), 1e-4)
        .unwrap_err()
        .to_string();
    assert!(e.contains("dpt.path5"), "{e}");
    let e = parity::run(&model, &input, &stage("dpt.path4", vec![1, 16, 5, 8]), 1e-4)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dpt.path4") && e.contains("[1, 16, 5, 8]") && e.contains("[1, 16, 5, 7]"),
        "{e}"
    );
    // Only intermediate stages: the last one present is the final output, judged by tol.
    let report = parity::run(&model, &input, &stage("dpt.path4", vec![1, 16, 5, 7]), 1e-4).unwrap();
    assert_eq!(report.final_stages, ["dpt.path4"]);
    assert!(!report.pass);
    let json = serde_json::to_value(&report).unwrap();
    let keys: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        keys,
        ["final", "input_shape", "model", "pass", "stages", "tol"]
    );
    assert_eq!(json["stages"][0].as_object().unwrap().len(), 5);
}

#[test]
fn extreme_input_sizes_run_without_panicking() {
    let (model, _) = DepthModel::from_weights(tiny_weights(), &[tiny_config()]).unwrap();
    for (h, w) in [(14, 14), (14, 140), (126, 14)] {
        let x = Tensor::new(vec![1, 4, h, w], vec![0.25; 4 * h * w]).unwrap();
        let depth = model.forward(&x).unwrap();
        assert_eq!(depth.shape(), &[1, 1, h, w]);
        assert!(depth
            .data()
            .iter()
            .all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
    }
}
