//! `intrinsics.json` (spec/pipeline.md 1.2): every error, distortion models, scaling.

use dcomplete_io::camera::{Distortion, Intrinsics};
use dcomplete_io::intrinsics::{parse_intrinsics, read_intrinsics};
use dcomplete_io::Error;

fn parse(text: &str) -> Result<Intrinsics, Error> {
    parse_intrinsics(text, "K.json")
}

/// The example object of 1.2 with `distortion` replaced by `extra` (a JSON fragment or "").
fn with(fields: &str) -> String {
    format!("{{{fields}}}")
}

const BASE: &str =
    r#""fx": 600.0, "fy": 610, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480"#;

#[test]
fn example_parses() {
    let k = parse(&with(&format!(
        r#"{BASE}, "distortion": {{"model": "plumb_bob", "coeffs": [-0.28, 0.09, 0.0012, -0.0008, -0.012]}}, "note": "ignored""#
    )))
    .unwrap();
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy, k.skew),
        (600.0, 610.0, 319.5, 239.5, 0.0)
    );
    assert_eq!((k.width, k.height), (640, 480));
    assert_eq!(
        k.distortion,
        Distortion::PlumbBob([-0.28, 0.09, 0.0012, -0.0008, -0.012])
    );
}

#[test]
fn distortion_models() {
    let model =
        |d: &str| parse(&with(&format!(r#"{BASE}, "distortion": {d}"#))).map(|k| k.distortion);
    assert_eq!(model("null").unwrap(), Distortion::None);
    assert_eq!(parse(&with(BASE)).unwrap().distortion, Distortion::None);
    assert_eq!(model(r#"{"model": "none"}"#).unwrap(), Distortion::None);
    assert_eq!(
        model(r#"{"model": "none", "coeffs": []}"#).unwrap(),
        Distortion::None
    );
    assert_eq!(
        model(r#"{"model": "plumb_bob", "coeffs": [0.1, 0.2, 0.3, 0.4]}"#).unwrap(),
        Distortion::PlumbBob([0.1, 0.2, 0.3, 0.4, 0.0])
    );
    assert_eq!(
        model(r#"{"model": "rational_polynomial", "coeffs": [1, 2, 3, 4, 5, 6, 7, 8]}"#).unwrap(),
        Distortion::RationalPolynomial([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    );
    assert_eq!(
        model(r#"{"model": "equidistant", "coeffs": [0.1, 0, 0, -0.01]}"#).unwrap(),
        Distortion::Equidistant([0.1, 0.0, 0.0, -0.01])
    );
    // All-zero coefficients are no distortion, for every model.
    for zero in [
        r#"{"model": "plumb_bob", "coeffs": [0, 0, 0, 0, 0]}"#,
        r#"{"model": "equidistant", "coeffs": [0, 0, 0, 0]}"#,
        r#"{"model": "rational_polynomial", "coeffs": [0, 0, 0, 0, 0, 0, 0, 0]}"#,
    ] {
        assert_eq!(model(zero).unwrap(), Distortion::None, "{zero}");
    }
}

#[test]
fn integral_sizes_with_zero_fraction_are_accepted() {
    let k = parse(r#"{"fx": 1, "fy": 1, "cx": -5, "cy": 1e3, "width": 640.0, "height": 4.8e2}"#)
        .unwrap();
    assert_eq!((k.width, k.height, k.cy), (640, 480, 1000.0));
}

#[test]
fn every_error_names_the_file_and_the_field() {
    let cases: &[(&str, &str)] = &[
        ("not json", "not valid JSON"),
        ("[1, 2]", "expected a JSON object"),
        (
            r#"{"fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2}"#,
            "missing key \"fx\"",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2}"#,
            "missing key \"height\"",
        ),
        (
            r#"{"fx": "600", "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2}"#,
            "\"fx\" must be a number, found a string",
        ),
        (
            r#"{"fx": 0, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2}"#,
            "\"fx\" must be finite and > 0",
        ),
        (
            r#"{"fx": 1, "fy": -3, "cx": 1, "cy": 1, "width": 2, "height": 2}"#,
            "\"fy\" must be finite and > 0",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": null, "cy": 1, "width": 2, "height": 2}"#,
            "\"cx\" must be a number, found null",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 0, "height": 2}"#,
            "\"width\" must be a positive integer",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2.5, "height": 2}"#,
            "\"width\" must be a positive integer",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": -480}"#,
            "\"height\" must be a positive integer",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": 5}"#,
            "\"distortion\" must be an object or null",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"coeffs": []}}"#,
            "missing key \"distortion.model\"",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "kb8", "coeffs": [1]}}"#,
            "unknown distortion model \"kb8\"",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "plumb_bob", "coeffs": [1, 2, 3]}}"#,
            "needs 5 (or 4) coefficients, found 3",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "equidistant", "coeffs": [1, 2, 3, 4, 5]}}"#,
            "needs 4 coefficients, found 5",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "rational_polynomial"}}"#,
            "needs 8 coefficients, found 0",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "none", "coeffs": [0.1]}}"#,
            "needs 0 coefficients, found 1",
        ),
        (
            r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2, "distortion": {"model": "plumb_bob", "coeffs": [1, "a", 0, 0, 0]}}"#,
            "distortion coefficient 2 must be a number",
        ),
        // JSON has no infinity; 1e999 is out of range and rejected as invalid JSON.
        (
            r#"{"fx": 1e999, "fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2}"#,
            "not valid JSON",
        ),
    ];
    for (text, reason) in cases {
        match parse(text) {
            Err(e @ Error::Intrinsics { .. }) => {
                let message = e.to_string();
                assert!(message.starts_with("K.json: "), "{text}: {message}");
                assert!(message.contains(reason), "{text}: {message} lacks {reason}");
            }
            other => panic!("{text}: expected an intrinsics error, got {other:?}"),
        }
    }
    let invalid_utf8 = parse_intrinsics_bytes(b"{\"fx\": \xff}");
    assert!(invalid_utf8.contains("not valid JSON"), "{invalid_utf8}");
}

/// Invalid UTF-8 can only come from a file.
fn parse_intrinsics_bytes(bytes: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.json");
    std::fs::write(&path, bytes).unwrap();
    read_intrinsics(&path).unwrap_err().to_string()
}

#[test]
fn missing_file_is_an_io_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("intrinsics.json");
    let e = read_intrinsics(&path).unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
    assert!(e.to_string().starts_with(&path.display().to_string()));
}

#[test]
fn resolution_scaling_example_and_aspect() {
    let k = parse(
        r#"{"fx": 1200, "fy": 1100, "cx": 639.5, "cy": 479.5, "width": 1280, "height": 960,
        "distortion": {"model": "equidistant", "coeffs": [0.1, 0, 0, 0]}}"#,
    )
    .unwrap();
    let s = k.scaled_to(640, 480);
    assert_eq!((s.fx, s.fy, s.cx, s.cy), (600.0, 550.0, 319.5, 239.5));
    assert_eq!((s.width, s.height), (640, 480));
    assert_eq!(s.distortion, k.distortion, "distortion is unchanged");
    assert!(!k.aspect_differs(640, 480));
    // Per axis: (cx + 0.5) * sx - 0.5 with sx = 1000 / 1280.
    let t = k.scaled_to(1000, 960);
    assert_eq!(t.fx, 1200.0 * (1000.0 / 1280.0));
    assert_eq!(t.cx, (639.5 + 0.5) * (1000.0 / 1280.0) - 0.5);
    assert_eq!((t.fy, t.cy), (1100.0, 479.5));
    assert!(k.aspect_differs(1000, 960));
    // Same size: bit-identical, no +0.5/-0.5 rounding.
    let odd = Intrinsics { cx: 0.1 + 0.2, ..k };
    assert_eq!(odd.scaled_to(1280, 960), odd);
}
