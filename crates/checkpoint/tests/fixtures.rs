//! The torch / transformers fixtures of `fixtures/checkpoint/` (made by
//! `tools/make_checkpoint_fixtures.py`) against the safetensors tiny models of
//! `shared/fixtures/tiny/`: same tensors bit for bit, same forward output (max abs diff 0).

use std::path::{Path, PathBuf};

use dcomplete_checkpoint::{
    convert, inspect, load_checkpoint, load_model, DType, Error, FetchOptions, FileFormat, Layout,
};
use dcomplete_net::{DepthModel, PartialConfig, Tensor, WeightMap};

fn ours(name: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/checkpoint"
    ))
    .join(name)
}

fn shared(name: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/tiny"
    ))
    .join(name)
}

/// The tiny model's hyperparameters, from its `config.json` (the `.pth` files carry none).
fn tiny_config() -> PartialConfig {
    let path = shared("config.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    PartialConfig::from_config_json(&v, &path).unwrap().0
}

fn input(dir: &str) -> Tensor {
    let w = WeightMap::read_safetensors(&shared(&format!("{dir}input.safetensors"))).unwrap();
    w.tensors["input"].clone()
}

/// Max abs difference and the index of the first element that attains it.
fn max_abs_diff(a: &Tensor, b: &Tensor) -> (f32, usize) {
    assert_eq!(a.shape(), b.shape());
    let mut worst = (0.0f32, 0usize);
    for (i, (x, y)) in a.data().iter().zip(b.data()).enumerate() {
        let d = (x - y).abs();
        if d > worst.0 || d.is_nan() {
            worst = (d, i);
        }
    }
    worst
}

/// Every tensor of `file` equals the reference safetensors file bit for bit.
fn assert_same_tensors(got: &dcomplete_checkpoint::RawWeights, reference: &Path, file: &str) {
    let want = WeightMap::read_safetensors(reference).unwrap();
    let got_keys: Vec<_> = got.tensors.keys().collect();
    let want_keys: Vec<_> = want.tensors.keys().collect();
    assert_eq!(got_keys, want_keys, "{file}: key sets differ");
    for (k, w) in &want.tensors {
        let g = &got.tensors[k];
        assert_eq!(g.shape, w.shape(), "{file}: `{k}` shape");
        let first_bad = g
            .data
            .iter()
            .zip(w.data())
            .position(|(a, b)| a.to_bits() != b.to_bits());
        assert_eq!(
            first_bad, None,
            "{file}: `{k}` differs at element {first_bad:?}"
        );
    }
}

/// Runs `model` and the reference model on the fixture input; asserts max abs diff 0.
fn assert_same_forward(model: &DepthModel, reference: &DepthModel, dir: &str, what: &str) {
    let x = input(dir);
    let got = model.forward(&x).unwrap();
    let want = reference.forward(&x).unwrap();
    let (max, at) = max_abs_diff(&got, &want);
    let mean: f32 = got
        .data()
        .iter()
        .zip(want.data())
        .map(|(a, b)| (a - b).abs())
        .sum::<f32>()
        / got.len() as f32;
    println!(
        "{what}: depth {:?} max abs diff {max:e} (at {at}), mean abs {mean:e}",
        got.shape()
    );
    assert_eq!(max, 0.0, "{what}: first outlier at flat index {at}");
}

fn reference_model(dir: &str) -> DepthModel {
    DepthModel::load(
        &shared(&format!("{dir}model.safetensors")),
        &PartialConfig::default(),
    )
    .unwrap()
    .0
}

#[test]
fn pth_fixtures_decode_exactly_and_run_identically() {
    let reference = reference_model("");
    let cases = [
        ("tiny_f32.pth", DType::F32, FileFormat::TorchZip),
        ("tiny_f16.pth", DType::F16, FileFormat::TorchZip),
        ("tiny_wrapped_bf16.pth", DType::BF16, FileFormat::TorchZip),
        ("tiny_views_f16.pth", DType::F16, FileFormat::TorchZip),
        ("tiny_legacy_f16.pth", DType::F16, FileFormat::TorchLegacy),
    ];
    for (file, dtype, format) in cases {
        let ckpt = load_checkpoint(&ours(file)).unwrap();
        assert_eq!(ckpt.format, format, "{file}");
        assert_eq!(ckpt.layout, Layout::Original, "{file}");
        assert_eq!(
            ckpt.weights
                .dtype_counts()
                .keys()
                .copied()
                .collect::<Vec<_>>(),
            [dtype]
        );
        assert_same_tensors(&ckpt.weights, &shared("model.safetensors"), file);
        let (model, source, _) = load_model(
            ours(file).to_str().unwrap(),
            &tiny_config(),
            &FetchOptions::default(),
        )
        .unwrap();
        assert!(!source.downloaded);
        assert_eq!(source.sha256, ckpt.sha256);
        assert_same_forward(&model, &reference, "", file);
    }
}

#[test]
fn hf_folder_and_file_load_with_their_config_and_run_identically() {
    let cases = [
        ("tiny_hf", "model.safetensors", "", 221_617),
        ("relative_hf", "model.safetensors", "relative/", 110_573),
        ("relative_hf_bin", "pytorch_model.bin", "relative/", 110_573),
    ];
    for (dir, file, shared_dir, params) in cases {
        let reference = reference_model(shared_dir);
        for spec in [ours(dir), ours(dir).join(file)] {
            let ckpt = load_checkpoint(&spec).unwrap();
            assert_eq!(ckpt.layout, Layout::HuggingFace, "{spec:?}");
            assert_eq!(ckpt.weights.parameter_count(), params, "{spec:?}");
            assert_same_tensors(
                &ckpt.weights,
                &shared(&format!("{shared_dir}model.safetensors")),
                dir,
            );
            // No overrides: heads, layers and head activation come from the HF config.json.
            let (model, source, warnings) = load_model(
                spec.to_str().unwrap(),
                &PartialConfig::default(),
                &FetchOptions::default(),
            )
            .unwrap();
            assert_eq!(source.layout, Layout::HuggingFace);
            assert!(warnings.is_empty(), "{warnings:?}");
            assert_eq!(model.config().head, reference.config().head, "{dir}");
            assert_eq!(
                model.config().intermediate_layers,
                reference.config().intermediate_layers
            );
            assert_eq!(model.config().num_heads, reference.config().num_heads);
            assert_same_forward(&model, &reference, shared_dir, dir);
        }
    }
}

#[test]
fn convert_writes_a_file_that_needs_no_flags() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference_model("");
    let cases = [
        ("tiny_f16.pth", tiny_config(), DType::F16),
        ("tiny_wrapped_bf16.pth", tiny_config(), DType::BF16),
        (
            "tiny_hf",
            PartialConfig {
                input_size: Some(70),
                ..PartialConfig::default()
            },
            DType::F32,
        ),
    ];
    let written_files = cases.len();
    for (file, overrides, dtype) in cases {
        let out = dir.path().join(format!("{file}.safetensors"));
        let summary = convert(&ours(file), &out, &overrides).unwrap();
        assert_eq!(summary.tensors, 127, "{file}");
        assert_eq!(
            summary.dtypes.keys().copied().collect::<Vec<_>>(),
            [dtype],
            "{file}"
        );
        let sha = load_checkpoint(&ours(file)).unwrap().sha256;
        let written = WeightMap::read_safetensors(&out).unwrap();
        let meta = &written.metadata;
        assert_eq!(meta["dcomplete.source_sha256"], sha);
        assert_eq!(meta["dcomplete.format_version"], "1");
        assert_eq!(meta["dcomplete.model_kind"], "dc");
        assert_eq!(meta["dcomplete.head"], "sigmoid");
        assert_eq!(meta["dcomplete.num_heads"], "2");
        assert_eq!(meta["dcomplete.intermediate_layers"], "[0,1,2,3]");
        assert_eq!(meta["dcomplete.input_size"], "70");
        assert_eq!(meta["dcomplete.focal_reference"], "image");
        assert_same_tensors(
            &load_checkpoint(&out).unwrap().weights,
            &shared("model.safetensors"),
            file,
        );
        // The converted file alone (no config.json beside it, no flags) gives the same model.
        let (model, warnings) = DepthModel::load(&out, &PartialConfig::default()).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        assert_eq!(model.config(), &{
            let mut c = reference.config().clone();
            c.source_sha256 = Some(sha.clone());
            c
        });
        assert_same_forward(&model, &reference, "", &format!("converted {file}"));
    }
    // Nothing but the outputs was left in the directory (the temporary files were renamed).
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        written_files
    );
}

#[test]
fn relative_convert_writes_no_dc_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rel.safetensors");
    let s = convert(&ours("relative_hf"), &out, &PartialConfig::default()).unwrap();
    assert_eq!(s.metadata["dcomplete.model_kind"], "relative");
    assert_eq!(s.metadata["dcomplete.head"], "relu");
    assert_eq!(s.metadata["dcomplete.intermediate_layers"], "[0,2,3,4]");
    assert!(
        !s.metadata.contains_key("dcomplete.d_min"),
        "{:?}",
        s.metadata
    );
    assert_eq!(s.dtypes.keys().copied().collect::<Vec<_>>(), [DType::F16]);
}

#[test]
fn inspect_reports_layout_kind_and_config() {
    let r = inspect(&ours("tiny_hf")).unwrap();
    assert_eq!(r.layout, Layout::HuggingFace);
    assert_eq!(r.format, FileFormat::Safetensors);
    assert_eq!(r.in_channels, Some(4));
    assert_eq!(r.kind, "depth completion (4-channel)");
    assert_eq!((r.tensors, r.parameters), (127, 221_617));
    let c = r.config.as_ref().unwrap();
    assert_eq!(
        (c.embed_dim, c.depth, c.num_heads, c.input_size),
        (48, 4, 2, 518)
    );
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["layout"], "hugging_face");
    assert_eq!(json["dtypes"]["F32"], 127);

    let r = inspect(&ours("relative_hf")).unwrap();
    assert_eq!(r.kind, "relative DAV2 (3-channel)");
    assert_eq!(r.parameters, 110_573);

    // A .pth without any config: readable, but the tiny (D, L) has no convention.
    let r = inspect(&ours("tiny_f16.pth")).unwrap();
    assert_eq!(r.format, FileFormat::TorchZip);
    assert!(r.config.is_none());
    let why = r.config_error.unwrap();
    assert!(why.contains("num_heads"), "{why}");
}

#[test]
fn malicious_pickles_are_refused_by_name() {
    for (file, culprit) in [
        // os.system pickles under its implementation module, `posix` on Linux.
        ("evil_os_system.pth", "posix.system"),
        ("evil_eval.pth", "__builtin__.eval"), // protocol 2 spells builtins so
    ] {
        match load_checkpoint(&ours(file)) {
            Err(e @ Error::Unsafe { .. }) => {
                let msg = e.to_string();
                println!("{file}: {msg}");
                assert!(msg.contains(culprit) && msg.contains(file), "{msg}");
            }
            other => panic!("{file}: expected a refusal, got {other:?}"),
        }
    }
}

#[test]
fn truncated_legacy_files_are_errors() {
    let bytes = std::fs::read(ours("tiny_legacy_f16.pth")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.pth");
    let n = bytes.len();
    for cut in (0..4096).chain((4096..n).step_by(4999)).chain(n - 64..n) {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        assert!(
            load_checkpoint(&path).is_err(),
            "a file cut at {cut} of {n} bytes was accepted"
        );
    }
}

#[test]
fn truncated_or_corrupted_archives_are_errors() {
    let bytes = std::fs::read(ours("tiny_f16.pth")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.pth");
    // Cuts everywhere in the first and last kilobytes (headers, pickle, central directory)
    // and at coarse steps in between.
    let n = bytes.len();
    let cuts = (0..1024)
        .chain((1024..n - 1024).step_by(9973))
        .chain(n - 1024..n);
    for cut in cuts {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let r = load_checkpoint(&path);
        assert!(r.is_err(), "a file cut at {cut} of {n} bytes was accepted");
    }
    // Overwrite single bytes: either a clean error or (bytes the format ignores) success.
    for at in (0..n).step_by(1013) {
        let mut b = bytes.clone();
        b[at] ^= 0x5a;
        std::fs::write(&path, &b).unwrap();
        if let Ok(ckpt) = load_checkpoint(&path) {
            assert_eq!(
                ckpt.weights.tensors.len(),
                127,
                "corruption at {at} changed the key set"
            );
        }
    }
    std::fs::write(&path, &bytes[..n / 2]).unwrap();
    let msg = load_checkpoint(&path).unwrap_err().to_string();
    println!("half file: {msg}");
    assert!(msg.contains("cut.pth") && msg.contains("zip"), "{msg}");
}

/// Copies a fixture folder into a temp dir with `edit` applied to its config.json.
fn hf_with_config(edit: impl Fn(&mut serde_json::Value)) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        ours("tiny_hf/model.safetensors"),
        dir.path().join("model.safetensors"),
    )
    .unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ours("tiny_hf/config.json")).unwrap())
            .unwrap();
    edit(&mut v);
    std::fs::write(dir.path().join("config.json"), v.to_string()).unwrap();
    dir
}

#[test]
fn hf_config_checks_name_the_field() {
    use serde_json::json;
    // (field named in the error, JSON pointer of the edited value, new value)
    let cases = [
        (
            "backbone_config.hidden_size",
            "/backbone_config/hidden_size",
            json!(64),
        ),
        (
            "backbone_config.num_hidden_layers",
            "/backbone_config/num_hidden_layers",
            json!(5),
        ),
        (
            "backbone_config.num_channels",
            "/backbone_config/num_channels",
            json!(3),
        ),
        (
            "backbone_config.mlp_ratio",
            "/backbone_config/mlp_ratio",
            json!(3.5),
        ),
        (
            "neck_hidden_sizes",
            "/neck_hidden_sizes",
            json!([8, 16, 24, 48]),
        ),
        ("fusion_hidden_size", "/fusion_hidden_size", json!(32)),
        ("head_hidden_size", "/head_hidden_size", json!(16)),
        (
            "reassemble_factors",
            "/reassemble_factors",
            json!([4, 2, 1, 1]),
        ),
        ("head_in_index", "/head_in_index", json!(0)),
        (
            "backbone_config.layer_norm_eps",
            "/backbone_config/layer_norm_eps",
            json!(1e-5),
        ),
        (
            "backbone_config.hidden_act",
            "/backbone_config/hidden_act",
            json!("relu"),
        ),
        (
            "backbone_config.use_swiglu_ffn",
            "/backbone_config/use_swiglu_ffn",
            json!(true),
        ),
        ("max_depth", "/max_depth", json!(20)),
        (
            "depth_estimation_type",
            "/depth_estimation_type",
            json!("absolute"),
        ),
        (
            "backbone_config.out_indices",
            "/backbone_config/out_indices",
            json!([0, 1, 2, 3]),
        ),
        (
            "backbone_config.out_indices",
            "/backbone_config/out_indices",
            json!([1, 2, 3]),
        ),
    ];
    for (field, pointer, value) in cases {
        let dir = hf_with_config(|v| *v.pointer_mut(pointer).unwrap() = value.clone());
        let msg = load_checkpoint(dir.path()).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("{field}:")),
            "expected an error naming {field}, got: {msg}"
        );
    }
}

#[test]
fn hf_config_fallbacks_and_relative_head() {
    use serde_json::json;
    // out_features when out_indices is absent; "relative" gives ReLU.
    let dir = hf_with_config(|v| {
        v["backbone_config"]
            .as_object_mut()
            .unwrap()
            .remove("out_indices");
        v["backbone_config"]["out_features"] = json!(["stage1", "stage2", "stage3", "stage4"]);
        v["depth_estimation_type"] = json!("relative");
    });
    let ckpt = load_checkpoint(dir.path()).unwrap();
    let hf = &ckpt.sources[2];
    assert_eq!(hf.intermediate_layers, Some([0, 1, 2, 3]));
    assert_eq!(hf.head, Some(dcomplete_net::HeadActivation::Relu));
    assert_eq!(hf.num_heads, Some(2));
    // Without heads or stages, the tiny (D, L) has no convention: the error names the key.
    let dir = hf_with_config(|v| {
        let b = v["backbone_config"].as_object_mut().unwrap();
        b.remove("num_attention_heads");
    });
    let Err(err) = load_model(
        dir.path().to_str().unwrap(),
        &PartialConfig::default(),
        &FetchOptions::default(),
    ) else {
        panic!("loaded without num_heads");
    };
    let err = err.to_string();
    assert!(err.contains("num_heads"), "{err}");
}

#[test]
fn full_size_vits_converts_losslessly_with_its_metadata() {
    let vits = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/vits/model.safetensors"
    ));
    if !vits.exists() {
        println!("skipped: {} is absent", vits.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vits.safetensors");
    let s = convert(vits, &out, &PartialConfig::default()).unwrap();
    assert_eq!((s.tensors, s.parameters), (239, 24_860_353));
    assert_eq!(s.dtypes.keys().copied().collect::<Vec<_>>(), [DType::F16]);
    let source = WeightMap::read_safetensors(vits).unwrap();
    let written = load_checkpoint(&out).unwrap();
    assert_same_tensors(&written.weights, vits, "vits");
    // Every dcomplete key of the source comes back with the same JSON value, plus the hash.
    for (k, v) in source
        .metadata
        .iter()
        .filter(|(k, _)| k.starts_with("dcomplete."))
    {
        let got = &written.weights.metadata[k];
        let same = got == v
            || serde_json::from_str::<serde_json::Value>(got)
                .ok()
                .and_then(|g| g.as_f64())
                == serde_json::from_str::<serde_json::Value>(v)
                    .ok()
                    .and_then(|w| w.as_f64());
        assert!(same, "{k}: source {v}, converted {got}");
    }
    assert_eq!(
        written.weights.metadata["dcomplete.source_sha256"],
        load_checkpoint(vits).unwrap().sha256
    );
    // F16 in, F16 out: the file is no larger than the source plus metadata.
    let (a, b) = (
        std::fs::metadata(vits).unwrap().len(),
        std::fs::metadata(&out).unwrap().len(),
    );
    println!("vits: source {a} bytes, converted {b} bytes");
    assert!(b < a + 4096, "{b} vs {a}");
}
