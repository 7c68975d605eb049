//! `dcomplete convert`, `inspect` and `parity` through the binary: a PyTorch checkpoint as a
//! user has it becomes a safetensors file that needs no flags and gives the same network.

mod common;
use common::{dcomplete, repo};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).to_string()
}

/// `dcomplete parity` of `model` on the tiny fixture's input and expected stages.
fn parity_on_tiny(model: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let (input, expected) = (
        repo().join("fixtures/tiny/input.safetensors"),
        repo().join("fixtures/tiny/expected.safetensors"),
    );
    let mut args = vec!["parity", "--model", model.to_str().unwrap()];
    args.extend([
        "--input",
        input.to_str().unwrap(),
        "--expected",
        expected.to_str().unwrap(),
    ]);
    args.extend_from_slice(extra);
    dcomplete(&args)
}

#[test]
fn converted_pth_passes_parity_without_flags() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny.safetensors");
    let pth = repo().join("fixtures/checkpoint/tiny_f16.pth");
    // A bare .pth carries no hyperparameters, and (D, L) = (48, 4) has no convention: the
    // error names the missing key.
    let r = dcomplete(&["convert", pth.to_str().unwrap(), out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(text(&r.stderr).contains("num_heads"), "{}", text(&r.stderr));
    assert!(!out.exists());
    // Beside its config.json (as a user keeps it), it converts; the result needs no flags.
    let beside = dir.path().join("tiny_f16.pth");
    std::fs::copy(&pth, &beside).unwrap();
    std::fs::copy(
        repo().join("fixtures/tiny/config.json"),
        dir.path().join("config.json"),
    )
    .unwrap();
    let r = dcomplete(&[
        "convert",
        beside.to_str().unwrap(),
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(summary["metadata"]["dcomplete.input_size"], "70");
    std::fs::remove_file(dir.path().join("config.json")).unwrap();
    let parity = parity_on_tiny(&out, &["--json"]);
    assert!(parity.status.success(), "{}", text(&parity.stderr));
    let report: serde_json::Value = serde_json::from_slice(&parity.stdout).unwrap();
    assert_eq!(report["pass"], true);
}

#[test]
fn hugging_face_folder_converts_and_matches_the_reference() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny.safetensors");
    let hf = repo().join("fixtures/checkpoint/tiny_hf");
    let r = dcomplete(&[
        "convert",
        hf.to_str().unwrap(),
        out.to_str().unwrap(),
        "--input-size",
        "70",
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    assert!(
        text(&r.stdout).contains("dcomplete.num_heads = 2"),
        "{}",
        text(&r.stdout)
    );
    let inspect = dcomplete(&["inspect", out.to_str().unwrap(), "--json"]);
    assert!(inspect.status.success(), "{}", text(&inspect.stderr));
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    assert_eq!(report["in_channels"], 4);
    assert_eq!(report["parameters"], 221_617);
    let parity = parity_on_tiny(&out, &[]);
    assert!(
        parity.status.success(),
        "{}{}",
        text(&parity.stdout),
        text(&parity.stderr)
    );
    assert!(
        text(&parity.stdout).contains("PASS"),
        "{}",
        text(&parity.stdout)
    );
}

#[test]
fn parity_fails_with_status_1_over_tolerance_and_2_on_bad_files() {
    let model = repo().join("fixtures/tiny/model.safetensors");
    let input = repo().join("fixtures/tiny/input.safetensors");
    let expected = repo().join("fixtures/tiny/expected.safetensors");
    let strict = dcomplete(&[
        "parity",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--expected",
        expected.to_str().unwrap(),
        "--tol",
        "1e-12",
        "--json",
    ]);
    assert_eq!(strict.status.code(), Some(1), "{}", text(&strict.stderr));
    let report: serde_json::Value = serde_json::from_slice(&strict.stdout).unwrap();
    assert_eq!(report["pass"], false);
    assert_eq!(
        report["final"],
        serde_json::json!(["depth", "depth_upsampled"])
    );
    assert_eq!(report["stages"].as_array().unwrap().len(), 25);
    let bad = dcomplete(&[
        "parity",
        "--model",
        model.to_str().unwrap(),
        "--input",
        expected.to_str().unwrap(),
        "--expected",
        expected.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("input"), "{}", text(&bad.stderr));
}

#[test]
fn malicious_checkpoint_is_refused() {
    let evil = repo().join("fixtures/checkpoint/evil_os_system.pth");
    let r = dcomplete(&["inspect", evil.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(text(&r.stderr).contains("system"), "{}", text(&r.stderr));
}
