//! Parity against the reference fixtures: every stored stage within a margin of the float32
//! noise PyTorch itself shows (fixtures/README.md, "Observed float noise").

use std::path::{Path, PathBuf};

use dcomplete_net::parity::{self, ParityReport};
use dcomplete_net::{DepthModel, PartialConfig, Tensor, WeightMap};

/// Allowed max abs error = MARGIN x the max abs error of PyTorch float32 (README table).
const MARGIN: f64 = 5.0;

fn repo_fixture(rel: &str) -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures")).join(rel)
}

fn shared_fixture(rel: &str) -> PathBuf {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures"
    ))
    .join(rel)
}

fn input(path: &Path) -> Tensor {
    let mut map = WeightMap::read_safetensors(path).expect("input file");
    map.tensors.remove("input").expect("tensor `input`")
}

/// Runs parity, prints the table and checks each stage against `noise` (name, max abs).
fn check(dir: &Path, model_file: &str, noise: &[(&str, f64)]) -> ParityReport {
    let (model, warnings) =
        DepthModel::load(&dir.join(model_file), &PartialConfig::default()).expect("model loads");
    assert!(warnings.is_empty(), "unexpected warnings: {warnings:?}");
    let expected =
        WeightMap::read_safetensors(&dir.join("expected.safetensors")).expect("expected file");
    let report = parity::run(
        &model,
        &input(&dir.join("input.safetensors")),
        &expected,
        1e-4,
    )
    .expect("parity runs");
    println!("{} / {model_file}", dir.display());
    println!(
        "{:<18} {:>10} {:>10} {:>10} {:>10}",
        "stage", "max_abs", "mean_abs", "rel", "allowed"
    );
    let mut failures = Vec::new();
    for stage in &report.stages {
        let observed = noise
            .iter()
            .find(|(n, _)| *n == stage.name)
            .unwrap_or_else(|| panic!("no noise figure for {}", stage.name))
            .1;
        let allowed = observed * MARGIN;
        println!(
            "{:<18} {:>10.3e} {:>10.3e} {:>10.3e} {:>10.3e}",
            stage.name, stage.max_abs, stage.mean_abs, stage.rel, allowed
        );
        if stage.max_abs > allowed {
            failures.push(format!(
                "{}: max_abs {:.3e} > {:.3e} (first worst element at flat index {})",
                stage.name, stage.max_abs, allowed, stage.worst_index
            ));
        }
    }
    assert_eq!(
        report.stages.len(),
        expected.tensors.len(),
        "every stored stage compared"
    );
    assert!(
        failures.is_empty(),
        "stages over tolerance:\n{}",
        failures.join("\n")
    );
    assert!(report.pass, "final output over 1e-4");
    report
}

const TINY_NOISE: [(&str, f64); 25] = [
    ("encoder.embed", 2.60e-06),
    ("encoder.feature0", 2.79e-06),
    ("encoder.feature1", 3.61e-06),
    ("encoder.feature2", 3.45e-06),
    ("encoder.feature3", 2.80e-06),
    ("dpt.project0", 1.50e-06),
    ("dpt.project1", 1.48e-06),
    ("dpt.project2", 3.16e-06),
    ("dpt.project3", 2.32e-06),
    ("dpt.resize0", 2.04e-06),
    ("dpt.resize1", 2.51e-06),
    ("dpt.resize2", 3.16e-06),
    ("dpt.resize3", 1.64e-06),
    ("dpt.layer_rn0", 2.45e-06),
    ("dpt.layer_rn1", 2.45e-06),
    ("dpt.layer_rn2", 1.72e-06),
    ("dpt.layer_rn3", 1.20e-06),
    ("dpt.path4", 1.51e-06),
    ("dpt.path3", 2.52e-06),
    ("dpt.path2", 3.81e-06),
    ("dpt.path1", 7.63e-06),
    ("head.conv1", 5.70e-06),
    ("head.logits", 1.37e-05),
    ("depth", 2.68e-06),
    ("depth_upsampled", 5.26e-06),
];

const RELATIVE_NOISE: [(&str, f64); 25] = [
    ("encoder.embed", 2.64e-06),
    ("encoder.feature0", 2.60e-06),
    ("encoder.feature1", 2.56e-06),
    ("encoder.feature2", 2.39e-06),
    ("encoder.feature3", 2.45e-06),
    ("dpt.project0", 1.88e-06),
    ("dpt.project1", 2.60e-06),
    ("dpt.project2", 1.82e-06),
    ("dpt.project3", 2.46e-06),
    ("dpt.resize0", 3.82e-06),
    ("dpt.resize1", 2.61e-06),
    ("dpt.resize2", 1.82e-06),
    ("dpt.resize3", 1.74e-06),
    ("dpt.layer_rn0", 3.36e-06),
    ("dpt.layer_rn1", 2.51e-06),
    ("dpt.layer_rn2", 1.67e-06),
    ("dpt.layer_rn3", 1.04e-06),
    ("dpt.path4", 6.66e-07),
    ("dpt.path3", 2.27e-06),
    ("dpt.path2", 3.47e-06),
    ("dpt.path1", 5.07e-06),
    ("head.conv1", 5.10e-06),
    ("head.logits", 7.42e-06),
    ("depth", 7.42e-06),
    ("depth_upsampled", 6.78e-06),
];

const VITS_NOISE: [(&str, f64); 8] = [
    ("encoder.embed", 7.33e-06),
    ("encoder.feature0", 4.07e-06),
    ("encoder.feature3", 5.26e-06),
    ("dpt.resize3", 3.84e-06),
    ("dpt.path4", 4.14e-06),
    ("head.logits", 6.60e-05),
    ("depth", 1.43e-05),
    ("depth_upsampled", 2.14e-05),
];

#[test]
fn tiny_all_stages_all_dtypes() {
    let dir = repo_fixture("tiny");
    let reports: Vec<ParityReport> = [
        "model.safetensors",
        "model_f16.safetensors",
        "model_bf16.safetensors",
    ]
    .iter()
    .map(|f| check(&dir, f, &TINY_NOISE))
    .collect();
    assert_eq!(reports[0].stages.len(), 25);
    // The three files decode to identical f32 weights, so every stage agrees exactly.
    for other in &reports[1..] {
        assert_eq!(
            other.stages, reports[0].stages,
            "F16/BF16 stages differ from F32"
        );
    }
}

#[test]
fn tiny_dtypes_give_bitwise_identical_depth() {
    let dir = repo_fixture("tiny");
    let x = input(&dir.join("input.safetensors"));
    let depths: Vec<Tensor> = [
        "model.safetensors",
        "model_f16.safetensors",
        "model_bf16.safetensors",
    ]
    .iter()
    .map(|f| {
        let (model, _) = DepthModel::load(&dir.join(f), &PartialConfig::default()).unwrap();
        model.forward(&x).unwrap()
    })
    .collect();
    for d in &depths[1..] {
        let max_diff = d
            .data()
            .iter()
            .zip(depths[0].data())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert_eq!(max_diff, 0.0, "max abs diff between dtypes");
        assert_eq!(d, &depths[0]);
    }
}

#[test]
fn tiny_relative_all_stages() {
    let report = check(
        &repo_fixture("tiny/relative"),
        "model.safetensors",
        &RELATIVE_NOISE,
    );
    assert_eq!(report.stages.len(), 25);
}

#[test]
fn vits_stored_stages() {
    let dir = shared_fixture("vits");
    if !dir.is_dir() {
        println!("skipped: {} is absent", dir.display());
        return;
    }
    let report = check(&dir, "model.safetensors", &VITS_NOISE);
    let depth = report
        .stages
        .iter()
        .find(|s| s.name == "depth")
        .expect("depth stored");
    assert!(
        depth.max_abs <= 1e-4,
        "vits depth max abs {}",
        depth.max_abs
    );
}

#[test]
fn alternating_input_sizes_match_fresh_models() {
    // The resampled positional embedding is cached per grid: switching sizes back and forth
    // on one model must give exactly what a model that never saw another size gives.
    let dir = repo_fixture("tiny");
    let load = || {
        DepthModel::load(&dir.join("model.safetensors"), &PartialConfig::default())
            .unwrap()
            .0
    };
    let x = input(&dir.join("input.safetensors"));
    let [_, c, h, w] = x.shape().try_into().expect("NCHW input");
    let p = 14;
    let crop = |hh: usize, ww: usize| {
        let mut data = Vec::with_capacity(c * hh * ww);
        for plane in x.data().chunks_exact(h * w) {
            for row in plane.chunks_exact(w).take(hh) {
                data.extend_from_slice(&row[..ww]);
            }
        }
        Tensor::new(vec![1, c, hh, ww], data).unwrap()
    };
    let (a, b) = (crop(h, w), crop(h - p, w - 2 * p));
    let shared = load();
    let first = [
        shared.forward(&a).unwrap(),
        shared.forward(&b).unwrap(),
        shared.forward(&a).unwrap(),
    ];
    assert_eq!(first[0], first[2], "size A after size B");
    assert_eq!(
        first[1],
        load().forward(&b).unwrap(),
        "size B on a fresh model"
    );
    assert_ne!(first[0].shape(), first[1].shape());
}
