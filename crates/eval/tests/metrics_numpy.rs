//! Metrics against numpy (fixtures/eval/metrics.json, made by tools/make_eval_metrics.py).

use dcomplete_eval::metrics::{
    resize_bilinear, score_frame, score_missing, summarize, FrameScore, Metrics,
};
use serde_json::Value;

fn fixture() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/eval/metrics.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("metrics.json")).expect("parses")
}

fn map(v: &Value) -> (Vec<f32>, usize, usize) {
    let data = v["bits"]
        .as_array()
        .expect("bits")
        .iter()
        .map(|b| f32::from_bits(b.as_u64().expect("u32") as u32))
        .collect();
    (
        data,
        v["width"].as_u64().expect("width") as usize,
        v["height"].as_u64().expect("height") as usize,
    )
}

fn close(what: &str, got: f64, want: f64) {
    let err = (got - want).abs();
    assert!(
        err <= 1e-12 * want.abs().max(1.0),
        "{what}: {got} vs numpy {want} (abs err {err:e})"
    );
}

fn check_metrics(stem: &str, got: &Metrics, want: &Value) {
    for (name, g) in [
        ("mae", got.mae),
        ("rmse", got.rmse),
        ("absrel", got.absrel),
        ("delta1", got.delta1),
    ] {
        close(
            &format!("{stem} {name}"),
            g,
            want[name].as_f64().expect(name),
        );
    }
}

#[test]
fn frames_and_dataset_match_numpy() {
    let doc = fixture();
    let mut scored: Vec<FrameScore> = Vec::new();
    let mut resized_checked = 0;
    for frame in doc["frames"].as_array().expect("frames") {
        let stem = frame["stem"].as_str().expect("stem");
        let (gt, gw, gh) = map(&frame["gt"]);
        let score = match frame.get("pred") {
            Some(pred) => {
                let (p, pw, ph) = map(pred);
                if let Some(resized) = frame.get("resized") {
                    let got = resize_bilinear(&p, pw, ph, gw, gh).expect("shape");
                    let want = resized.as_array().expect("resized");
                    assert_eq!(got.len(), want.len());
                    let (mut max_err, mut sum_err) = (0f64, 0f64);
                    for (i, (g, w)) in got.iter().zip(want).enumerate() {
                        match w.as_f64() {
                            None => assert!(g.is_nan(), "{stem}: resized[{i}] = {g}, numpy NaN"),
                            Some(w) => {
                                let e = (g - w).abs();
                                assert!(
                                    e <= 1e-12 * w.abs(),
                                    "{stem}: first outlier resized[{i}] {g} vs {w}"
                                );
                                max_err = max_err.max(e);
                                sum_err += e;
                            }
                        }
                    }
                    eprintln!(
                        "{stem}: resize max abs err {max_err:e}, mean {:e}",
                        sum_err / got.len() as f64
                    );
                    resized_checked += 1;
                }
                score_frame(&p, pw, ph, &gt, gw, gh).expect("shapes")
            }
            None => score_missing(&gt),
        };
        match (&score, frame["expected"].is_null()) {
            (None, true) => {}
            (Some(s), false) => {
                let want = &frame["expected"];
                assert_eq!(
                    s.n_valid as u64,
                    want["n_valid"].as_u64().expect("n_valid"),
                    "{stem} n_valid"
                );
                assert_eq!(
                    s.nonfinite as u64,
                    want["nonfinite"].as_u64().expect("nonfinite"),
                    "{stem} nonfinite"
                );
                check_metrics(stem, &s.metrics, want);
                scored.push(*s);
            }
            (s, _) => panic!("{stem}: got {s:?}, numpy expected {}", frame["expected"]),
        }
    }
    assert_eq!(resized_checked, 2);
    let want = &doc["dataset"];
    let got = summarize(&scored).expect("frames");
    assert_eq!(got.frames as u64, want["frames"].as_u64().expect("frames"));
    check_metrics("dataset mean", &got.mean, &want["mean"]);
    check_metrics("dataset pooled", &got.pooled, &want["pooled"]);
    assert_eq!(
        got.nonfinite as u64,
        want["pooled"]["nonfinite"].as_u64().expect("nonfinite")
    );
    assert!(
        got.nonfinite >= 4,
        "the fixture has NaN, inf and missing predictions"
    );
}

#[test]
fn nonfinite_prediction_scores_as_zero() {
    // One valid pixel g = 2 and a NaN prediction: |0 - 2| = 2, AbsRel 1, delta1 fails.
    let s = score_frame(&[f32::NAN, 1.0], 2, 1, &[2.0, 0.0], 2, 1)
        .expect("shapes")
        .expect("valid GT");
    assert_eq!((s.n_valid, s.nonfinite), (1, 1));
    assert_eq!(
        (
            s.metrics.mae,
            s.metrics.rmse,
            s.metrics.absrel,
            s.metrics.delta1
        ),
        (2.0, 2.0, 1.0, 0.0)
    );
    // Exactly right: all perfect.
    let s = score_frame(&[3.0], 1, 1, &[3.0], 1, 1)
        .expect("shapes")
        .expect("valid GT");
    assert_eq!(
        (s.metrics.mae, s.metrics.delta1, s.nonfinite),
        (0.0, 1.0, 0)
    );
}

#[test]
fn shape_mismatch_is_an_error_naming_the_map() {
    let err = score_frame(&[1.0; 5], 2, 2, &[1.0; 4], 2, 2).expect_err("5 values for 2x2");
    assert_eq!(err.to_string(), "prediction: 5 values for a 2x2 map");
}

#[test]
fn resize_spreads_nan_only_to_pixels_whose_taps_include_it() {
    // 2x1 -> 4x1: x = max(0, (i + 0.5) / 2 - 0.5) = 0, 0.25, 0.75, 1.25 -> taps (0,1) except the last (1,1).
    let out = resize_bilinear(&[f32::NAN, 4.0], 2, 1, 4, 1).expect("shape");
    assert!(out[0].is_nan() && out[1].is_nan() && out[2].is_nan());
    assert_eq!(out[3], 4.0);
    let out = resize_bilinear(&[0.0, 4.0], 2, 1, 4, 1).expect("shape");
    assert_eq!(out, vec![0.0, 1.0, 3.0, 4.0]);
}
