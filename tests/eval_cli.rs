//! End-to-end tests of `dcomplete eval` (pipeline.md 6.8): the binary on small datasets built
//! in temporary folders, report.json / report.md / frames.csv checked against metrics
//! computed by hand or by naive loops here, and every usage error.

use std::path::{Path, PathBuf};

use dcomplete_io::depth::{encode_exr, encode_npy, encode_png16, encode_preview, read_depth};
use serde_json::Value;

mod common;
use common::{copy_tree, dcomplete, repo, stderr, tiny_model};

fn relative_model() -> String {
    repo()
        .join("fixtures/tiny/relative/model.safetensors")
        .display()
        .to_string()
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn report_json(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The entry of method `name` in dataset `d` of report.json.
fn method<'a>(report: &'a Value, d: usize, name: &str) -> &'a Value {
    report["datasets"][d]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("no method {name} in {report}"))
}

fn method_names(report: &Value, d: usize) -> Vec<String> {
    report["datasets"][d]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap().to_string())
        .collect()
}

fn close(actual: &Value, expected: f64, what: &str) {
    let a = actual
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: {actual} is not a number"));
    assert!(
        (a - expected).abs() <= 1e-12 * expected.abs().max(1.0),
        "{what}: {a} != {expected} (abs err {})",
        (a - expected).abs()
    );
}

/// frames.csv rows as (dataset, method, stem) -> the remaining cells.
fn frames_csv(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("frames.csv"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// A 4x2 dataset whose GT and predictions are chosen so that every metric is a fraction
/// computed by hand (see `pred_methods_score_as_computed_by_hand`).
fn hand_dataset(root: &Path) -> PathBuf {
    let ds = root.join("hand");
    write(
        &ds.join("dataset.json"),
        br#"{"name": "Hand, \"made\"", "notes": "4x2"}"#,
    );
    let rgb = encode_preview(4, 2, &[1.0; 8]).unwrap();
    for stem in ["a", "b", "c", "d", "e"] {
        write(&ds.join(format!("rgb/{stem}.png")), &rgb);
    }
    let nan = f32::NAN;
    write(
        &ds.join("gt/a.npy"),
        &encode_npy(4, 2, &[1.0, 2.0, 4.0, 0.0, nan, 5.0, 2.0, 8.0]),
    );
    write(
        &ds.join("gt/b.npy"),
        &encode_npy(4, 2, &[2.0, 3.0, 5.0, 6.0, 1.0, 1.0, 1.0, 1.0]),
    );
    write(
        &ds.join("gt/c.png"),
        &encode_png16(4, 2, &[0.0; 8]).unwrap().0,
    );
    // d: no GT at all.
    let gt_e = [1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 3.0];
    write(&ds.join("gt/e.npy"), &encode_npy(4, 2, &gt_e));

    let pred_a = [1.5, 2.0, 3.0, 7.0, 7.0, nan, 2.5, 8.0];
    // "mine": a (npy), b at half size (EXR, resized to 4x2), c (excluded anyway), no e.
    write(&root.join("mine/a.npy"), &encode_npy(4, 2, &pred_a));
    write(
        &root.join("mine/b.exr"),
        &encode_exr(2, 1, &[2.0, 6.0]).unwrap(),
    );
    write(&root.join("mine/c.npy"), &encode_npy(4, 2, &[1.0; 8]));
    // "twin": a as a 16-bit PNG (NaN -> 0 = no prediction), b twice (ambiguous), e = GT.
    write(
        &root.join("twin/a.png"),
        &encode_png16(4, 2, &pred_a).unwrap().0,
    );
    write(&root.join("twin/b.npy"), &encode_npy(4, 2, &[1.0; 8]));
    write(
        &root.join("twin/b.exr"),
        &encode_exr(4, 2, &[1.0; 8]).unwrap(),
    );
    write(&root.join("twin/e.npy"), &encode_npy(4, 2, &gt_e));
    ds
}

#[test]
fn pred_methods_score_as_computed_by_hand() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = hand_dataset(tmp.path());
    let out = tmp.path().join("report");
    let (mine, twin) = (tmp.path().join("mine"), tmp.path().join("twin"));
    let run = dcomplete(&[
        "eval",
        ds.to_str().unwrap(),
        "--pred",
        &format!("mine={}", mine.display()),
        "--pred",
        &format!("twin={}", twin.display()),
        "--pred",
        &format!("copy={}", mine.display()),
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(
        err.contains("c.png: excluded: no valid ground-truth pixel"),
        "{err}"
    );
    assert!(err.contains("d.png: excluded: no ground truth"), "{err}");
    assert!(
        err.contains("no_prediction: mine: no e.exr|png|npy"),
        "{err}"
    );
    assert!(err.contains("no_prediction: twin: ambiguous stem"), "{err}");

    // Frame a (valid pixels 0, 1, 2, 5, 6, 7; the NaN prediction at 5 scores as p = 0):
    // |err| = .5, 0, 1, 5, .5, 0; |err|/g = .5, 0, .25, 1, .25, 0; delta1 holds at 1 and 7.
    let a = (7.0 / 6.0, (26.5f64 / 6.0).sqrt(), 2.0 / 6.0, 2.0 / 6.0);
    // Frame b: the 2x1 prediction [2, 6] resized with half-pixel centres is [2, 3, 5, 6] in
    // both rows; row 0 is exact, row 1 (g = 1) errs by 1, 2, 4, 5.
    let b = (12.0 / 8.0, (46.0f64 / 8.0).sqrt(), 12.0 / 8.0, 4.0 / 8.0);
    // No prediction: every valid pixel scores p = 0.
    let missing_b = (20.0 / 8.0, (78.0f64 / 8.0).sqrt(), 1.0, 0.0);
    let missing_e = (16.0 / 8.0, (40.0f64 / 8.0).sqrt(), 1.0, 0.0);
    let perfect = (0.0, 0.0, 0.0, 1.0);
    let mean = |f: [(f64, f64, f64, f64); 3]| {
        let m = |g: fn(&(f64, f64, f64, f64)) -> f64| f.iter().map(g).sum::<f64>() / 3.0;
        [m(|x| x.0), m(|x| x.1), m(|x| x.2), m(|x| x.3)]
    };
    let expected_mine = mean([a, b, missing_e]);
    let expected_twin = mean([a, missing_b, perfect]);

    let report = report_json(&out);
    let stdout = String::from_utf8_lossy(&run.stdout).to_string();
    assert_eq!(
        stdout,
        std::fs::read_to_string(out.join("report.json")).unwrap(),
        "--json prints report.json"
    );
    let d = &report["datasets"][0];
    assert_eq!(d["name"], "Hand, \"made\"");
    assert_eq!(d["frames"], 3);
    assert_eq!(d["excluded"], serde_json::json!(["c", "d"]));
    assert_eq!(method_names(&report, 0), ["mine", "twin", "copy"]);
    for (name, expected) in [("mine", expected_mine), ("twin", expected_twin)] {
        let m = method(&report, 0, name);
        for (key, value) in ["mae", "rmse", "absrel", "delta1"].iter().zip(expected) {
            close(&m[key], value, &format!("{name} {key}"));
        }
        assert_eq!(
            m["latency_s"],
            Value::Null,
            "no latency for saved predictions"
        );
    }
    let mine = method(&report, 0, "mine");
    // Pooled over the 6 + 8 + 8 valid pixels of a, b, e.
    close(&mine["pooled"]["mae"], 35.0 / 22.0, "pooled mae");
    close(
        &mine["pooled"]["rmse"],
        (112.5f64 / 22.0).sqrt(),
        "pooled rmse",
    );
    close(&mine["pooled"]["absrel"], 22.0 / 22.0, "pooled absrel");
    close(&mine["pooled"]["delta1"], 6.0 / 22.0, "pooled delta1");
    assert_eq!(mine["nonfinite"], 1 + 8);
    assert_eq!(mine["missing"], serde_json::json!(["e"]));
    assert_eq!(mine["failed"], serde_json::json!([]));
    assert_eq!(
        method(&report, 0, "twin")["missing"],
        serde_json::json!(["b"])
    );
    // twin wins both columns; mine and copy tie on places 2 and 3 and keep their order.
    assert_eq!(
        report["ranking"],
        serde_json::json!([
            {"method": "twin", "avg_rank": 1.0},
            {"method": "mine", "avg_rank": 2.5},
            {"method": "copy", "avg_rank": 2.5}
        ])
    );

    let csv = frames_csv(&out);
    assert_eq!(
        csv[0],
        "dataset,method,stem,status,n_valid,nonfinite,mae,rmse,absrel,delta1"
    );
    assert_eq!(csv.len(), 1 + 3 * 5, "one row per (method, frame)");
    let q = "\"Hand, \"\"made\"\"\"";
    assert_eq!(
        csv[1],
        format!("{q},mine,a,ok,6,1,{},{},{},{}", a.0, a.1, a.2, a.3)
    );
    assert_eq!(
        csv[2],
        format!("{q},mine,b,ok,8,0,{},{},{},{}", b.0, b.1, b.2, b.3)
    );
    assert_eq!(csv[3], format!("{q},mine,c,excluded,,,,,,"));
    assert_eq!(csv[4], format!("{q},mine,d,excluded,,,,,,"));
    assert_eq!(
        csv[5],
        format!("{q},mine,e,missing,8,8,{},{},1,0", missing_e.0, missing_e.1)
    );
    assert!(
        csv[6].starts_with(&format!("{q},twin,a,ok,6,1,")),
        "{}",
        csv[6]
    );
    assert!(
        csv[7].starts_with(&format!("{q},twin,b,missing,8,8,")),
        "{}",
        csv[7]
    );
    assert_eq!(csv[10], format!("{q},twin,e,ok,8,0,0,0,0,1"));
    assert!(csv[11].starts_with(&format!("{q},copy,a,ok,")));

    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let lines: Vec<&str> = md.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.starts_with("| Method |"))
        .unwrap();
    assert_eq!(
        lines[header],
        "| Method | Hand, \"made\" MAE | Hand, \"made\" RMSE | Avg. rank |"
    );
    assert_eq!(lines[header + 1], "|---|---:|---:|---:|");
    let row = |name: &str, e: [f64; 4], rank: &str| {
        format!("| {name} | {:.3} | {:.3} | {rank} |", e[0], e[1])
    };
    assert_eq!(lines[header + 2], row("twin", expected_twin, "1.00"));
    assert_eq!(lines[header + 3], row("mine", expected_mine, "2.50"));
    assert_eq!(lines[header + 4], row("copy", expected_mine, "2.50"));
}

/// A copy of fixtures/demo as `<root>/<name>` plus: 000003 (GT without a valid pixel:
/// excluded), 000004 (malformed CSV: fails), 000005 (header-only CSV: no used point).
fn demo_dataset(root: &Path, name: &str) -> PathBuf {
    let ds = root.join(name);
    copy_tree(&repo().join("fixtures/demo"), &ds);
    let copy = |from: &str, to: &str| std::fs::copy(ds.join(from), ds.join(to)).unwrap();
    copy("rgb/000000.png", "rgb/000003.png");
    copy("sparse/000000.csv", "sparse/000003.csv");
    write(
        &ds.join("gt/000003.png"),
        &encode_png16(160, 120, &vec![0.0; 160 * 120]).unwrap().0,
    );
    copy("rgb/000001.png", "rgb/000004.png");
    copy("gt/000001.png", "gt/000004.png");
    write(&ds.join("sparse/000004.csv"), b"u,v,depth\n10,20,abc\n");
    copy("rgb/000002.png", "rgb/000005.png");
    copy("gt/000002.png", "gt/000005.png");
    write(&ds.join("sparse/000005.csv"), b"u,v,depth\n");
    ds
}

/// (u, v, depth) rows of a demo points file.
fn demo_points(ds: &Path, stem: &str) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(ds.join(format!("sparse/{stem}.csv"))).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (c[0], c[1], c[2])
        })
        .collect()
}

/// MAE of a prediction function over the valid GT pixels, in a plain loop.
fn naive_mae(gt: &Path, predict: impl Fn(usize, usize) -> f32) -> f64 {
    let gt = read_depth(gt, None).unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for y in 0..gt.height {
        for x in 0..gt.width {
            let g = gt.data[y * gt.width + x];
            if g.is_finite() && g > 0.0 {
                sum += (f64::from(predict(x, y)) - f64::from(g)).abs();
                n += 1;
            }
        }
    }
    sum / n as f64
}

/// The `mae` cell of a frames.csv row.
fn csv_mae(csv: &[String], method: &str, stem: &str) -> f64 {
    let prefix = format!("Demo yard,{method},{stem},");
    let row = csv
        .iter()
        .find(|r| r.starts_with(&prefix))
        .unwrap_or_else(|| panic!("no row {prefix}"));
    row.split(',').nth(6).unwrap().parse().unwrap()
}

#[test]
fn dc_and_baselines_on_the_demo_dataset_match_infer_and_naive_references() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demo_dataset(tmp.path(), "yard");
    let inferred = tmp.path().join("inferred");
    let infer = dcomplete(&[
        "infer",
        "--model",
        &tiny_model(),
        ds.to_str().unwrap(),
        "-o",
        inferred.to_str().unwrap(),
    ]);
    assert_eq!(
        infer.status.code(),
        Some(1),
        "000004 fails: {}",
        stderr(&infer)
    );
    let out = tmp.path().join("report");
    let run = dcomplete(&[
        "eval",
        ds.to_str().unwrap(),
        "--model",
        &tiny_model(),
        "--method",
        "dc,median",
        "--method",
        "nearest",
        "--pred",
        &format!("infer={}", inferred.join("depth").display()),
        "--plot",
        "--threads",
        "2",
        "-o",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(err.contains("000003.png: excluded"), "{err}");
    assert!(
        err.contains("error: ") && err.contains("\"abc\" is not a number"),
        "{err}"
    );
    assert!(err.contains("000005.png: no_points"), "{err}");
    assert!(
        err.contains("no_prediction: median: the frame has no used point"),
        "{err}"
    );

    let report = report_json(&out);
    let d = &report["datasets"][0];
    assert_eq!(d["name"], "Demo yard");
    assert_eq!(d["frames"], 5);
    assert_eq!(d["excluded"], serde_json::json!(["000003"]));
    assert_eq!(
        method_names(&report, 0),
        ["dc", "median", "nearest", "infer"]
    );
    let none = serde_json::json!([]);
    assert_eq!(
        method(&report, 0, "dc")["failed"],
        serde_json::json!(["000004"])
    );
    assert_eq!(method(&report, 0, "dc")["missing"], none);
    for baseline in ["median", "nearest"] {
        let m = method(&report, 0, baseline);
        assert_eq!(m["failed"], serde_json::json!(["000004"]), "{baseline}");
        assert_eq!(m["missing"], serde_json::json!(["000005"]), "{baseline}");
        assert!(m["latency_s"].as_f64().unwrap() > 0.0);
    }
    assert!(method(&report, 0, "dc")["latency_s"].as_f64().unwrap() > 0.0);
    assert_eq!(
        method(&report, 0, "infer")["missing"],
        serde_json::json!(["000004"])
    );

    // dc runs the pipeline of infer: infer's EXRs score exactly like it, pooled values too.
    let (dc, infer) = (method(&report, 0, "dc"), method(&report, 0, "infer"));
    for key in ["mae", "rmse", "absrel", "delta1", "pooled", "nonfinite"] {
        assert_eq!(dc[key], infer[key], "{key}");
    }

    let csv = frames_csv(&out);
    // median of 000000: mean of the middle depths 2.8415 and 4.1551, as a constant f32 map.
    let median = ((2.8415 + 4.1551) / 2.0) as f32;
    let gt0 = ds.join("gt/000000.png");
    let expected = naive_mae(&gt0, |_, _| median);
    close(
        &Value::from(csv_mae(&csv, "median", "000000")),
        expected,
        "median mae",
    );
    // nearest of 000002: the first point of smallest squared pixel distance.
    let points = demo_points(&ds, "000002");
    let nearest = |x: usize, y: usize| {
        let dist = |p: &(f64, f64, f64)| (x as f64 - p.0).powi(2) + (y as f64 - p.1).powi(2);
        let mut best = points[0];
        for p in &points {
            if dist(p) < dist(&best) {
                best = *p;
            }
        }
        best.2 as f32
    };
    let expected = naive_mae(&ds.join("gt/000002.png"), nearest);
    close(
        &Value::from(csv_mae(&csv, "nearest", "000002")),
        expected,
        "nearest mae",
    );
    assert!(csv
        .iter()
        .any(|r| r == "Demo yard,dc,000003,excluded,,,,,,"));
    assert!(csv
        .iter()
        .any(|r| r.starts_with("Demo yard,dc,000004,failed,")));

    let plot = std::fs::read(out.join("yard.png")).unwrap();
    assert_eq!(&plot[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn dav2_ls_runs_the_relative_model_with_the_run_depth_range() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demo_dataset(tmp.path(), "yard");
    let out = tmp.path().join("report");
    let run = dcomplete(&[
        "eval",
        ds.to_str().unwrap(),
        "--method",
        "nearest,dav2-ls",
        "--relative-model",
        &relative_model(),
        "--d-max",
        "24",
        "-o",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    // 000001 has three points at 25 m, dropped by --d-max 24 for every method.
    assert!(
        err.contains("000001.png: dropped_out_of_range: 3 point(s)"),
        "{err}"
    );
    assert!(err.contains("000005.png: no_fit: dav2-ls"), "{err}");
    let report = report_json(&out);
    assert_eq!(method_names(&report, 0), ["nearest", "dav2-ls"]);
    let m = method(&report, 0, "dav2-ls");
    // 000005 has no point; a frame whose points all sit where the ReLU output is 0 has no
    // fit either (here 000001 after the drops). Each one is warned about.
    let missing = m["missing"].as_array().unwrap();
    assert!(missing.contains(&Value::from("000005")), "{m}");
    for stem in missing {
        let stem = stem.as_str().unwrap();
        assert!(
            err.contains(&format!("{stem}.png: no_fit: dav2-ls")),
            "{stem}: {err}"
        );
    }
    assert!(missing.len() < 4, "most frames fit: {m}");
    assert_eq!(m["failed"], serde_json::json!(["000004"]));
    let mae = m["mae"].as_f64().unwrap();
    assert!(mae.is_finite() && mae > 0.0, "{m}");
    // Every map is clamped to [0.5, 24], so no pixel of an ok frame is non-finite.
    let csv = frames_csv(&out);
    for row in csv
        .iter()
        .filter(|r| r.contains(",dav2-ls,") && r.contains(",ok,"))
    {
        assert_eq!(row.split(',').nth(5), Some("0"), "{row}");
    }
}

#[test]
fn several_datasets_read_predictions_from_subfolders_in_method_order() {
    let tmp = tempfile::tempdir().unwrap();
    let yard = tmp.path().join("yard");
    let field = tmp.path().join("field");
    copy_tree(&repo().join("fixtures/demo"), &yard);
    copy_tree(&repo().join("fixtures/demo"), &field);
    write(&field.join("dataset.json"), br#"{"name": "Field"}"#);
    let pred = tmp.path().join("pred");
    for stem in ["000000", "000001", "000002"] {
        let gt = read_depth(&yard.join(format!("gt/{stem}.png")), None).unwrap();
        let npy = encode_npy(gt.width, gt.height, &gt.data);
        write(&pred.join(format!("yard/{stem}.npy")), &npy);
        // With two datasets, files in DIR itself are not used.
        write(&pred.join(format!("{stem}.npy")), &npy);
        if stem != "000001" {
            write(&pred.join(format!("field/{stem}.npy")), &npy);
        }
    }
    let pred_arg = format!("gt={}", pred.display());
    let (y, f) = (yard.to_str().unwrap(), field.to_str().unwrap());
    let tiny = tiny_model();
    let cases: [(Vec<&str>, [&str; 2]); 3] = [
        (
            vec!["--pred", &pred_arg, "--method", "median"],
            ["gt", "median"],
        ),
        (
            vec!["--method", "median", "--pred", &pred_arg],
            ["median", "gt"],
        ),
        (vec!["--pred", &pred_arg, "--model", &tiny], ["dc", "gt"]),
    ];
    for (i, (options, order)) in cases.iter().enumerate() {
        let out = tmp.path().join(format!("report{i}"));
        let mut args = vec!["eval", y, f, "-o", out.to_str().unwrap()];
        args.extend(options);
        let run = dcomplete(&args);
        assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
        let report = report_json(&out);
        assert_eq!(report["datasets"][0]["name"], "Demo yard");
        assert_eq!(report["datasets"][1]["name"], "Field");
        assert_eq!(method_names(&report, 0), order, "{options:?}");
        let gt_yard = method(&report, 0, "gt");
        assert_eq!(gt_yard["mae"], 0.0);
        assert_eq!(gt_yard["delta1"], 1.0);
        assert_eq!(
            method(&report, 1, "gt")["missing"],
            serde_json::json!(["000001"])
        );
    }
}

#[test]
fn usage_errors_exit_2_without_a_report() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = demo_dataset(tmp.path(), "yard");
    let twin = tmp.path().join("other/yard");
    copy_tree(&repo().join("fixtures/demo"), &twin);
    let out = tmp.path().join("report");
    let (ds, twin, o) = (
        ds.to_str().unwrap(),
        twin.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    let dir = tmp.path().to_str().unwrap();
    let pred_dc = format!("dc={dir}");
    let pred_missing = format!("x={dir}/no-such-folder");
    let pred_empty_name = format!("={dir}");
    let (tiny, rel) = (tiny_model(), relative_model());
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec![], "DATASET"),
        (vec![ds], "no method"),
        (vec![ds, "--method", "bogus"], "unknown method \"bogus\""),
        (
            vec![ds, "--method", "median,,nearest"],
            "unknown method \"\"",
        ),
        (
            vec![ds, "--method", "median", "--method", "median"],
            "two methods named \"median\"",
        ),
        (
            vec![ds, "--model", &tiny, "--method", "dc", "--pred", &pred_dc],
            "two methods named \"dc\"",
        ),
        (vec![ds, "--pred", "noequals"], "expected NAME=DIR"),
        (vec![ds, "--pred", &pred_empty_name], "expected NAME=DIR"),
        (vec![ds, "--pred", &pred_missing], "not a folder"),
        (vec![ds, "--method", "dc"], "--method dc needs --model"),
        (
            vec![ds, "--method", "dav2-ls"],
            "--method dav2-ls needs --relative-model",
        ),
        (vec![ds, "--model", &rel], "--method dc needs a 4-channel"),
        (
            vec![ds, "--method", "dav2-ls", "--relative-model", &tiny],
            "--method dav2-ls needs a 3-channel",
        ),
        (
            vec![ds, "--model", "/no/such/model.safetensors"],
            "--method dc",
        ),
        (vec![dir, "--method", "median"], "not a dataset"),
        (
            vec![ds, twin, "--method", "median"],
            "two datasets named \"yard\"",
        ),
        (
            vec![ds, "--method", "median", "--d-min", "5", "--d-max", "1"],
            "d_min",
        ),
    ];
    for (args, message) in cases {
        let mut full = vec!["eval", "-o", o];
        full.extend(&args);
        let run = dcomplete(&full);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(message),
            "{args:?}: expected {message:?} in {err}"
        );
        assert!(!out.exists(), "{args:?} wrote a report");
    }
}
