//! End-to-end tests of `dcomplete infer`: the binary on the demo dataset against depth maps
//! computed independently with the PyTorch reference (tools/make_infer_expected.py), and the
//! documented behaviour on bad input.

use std::process::Command;

use dcomplete_io::depth::read_depth;

mod common;
use common::{copy_tree, dcomplete, jsonl, read_exr_y, repo, stderr, tiny_model};

/// A copy of fixtures/demo in a fresh temporary folder.
fn demo_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    copy_tree(&repo().join("fixtures/demo"), dir.path());
    dir
}

#[test]
fn demo_matches_the_pytorch_reference() {
    let out = tempfile::tempdir().unwrap();
    let result = dcomplete(&[
        "infer",
        repo().join("fixtures/demo").to_str().unwrap(),
        "--model",
        &tiny_model(),
        "-o",
        out.path().to_str().unwrap(),
        "--format",
        "exr,npy",
        "--threads",
        "2",
    ]);
    assert!(result.status.success(), "{}", stderr(&result));
    assert!(
        stderr(&result).contains("3 frames (0 failed), 15 points used, 0 dropped"),
        "{}",
        stderr(&result)
    );
    let expected_points: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("fixtures/infer_expected/points.json")).unwrap(),
    )
    .unwrap();
    let lines = jsonl(out.path());
    assert_eq!(lines.len(), 3);
    for line in &lines {
        let stem = line["stem"].as_str().unwrap();
        assert_eq!(line["ok"], true);
        assert_eq!(line["points_used"], expected_points[stem]["points_used"]);
        assert_eq!(line["patches"], expected_points[stem]["patches"]);
        assert_eq!(line["input_width"], 98);
        assert_eq!(line["input_height"], 70);
        let (w, h, depth) = read_exr_y(&out.path().join(format!("depth/{stem}.exr")));
        assert_eq!((w, h), (160, 120));
        let expected = read_depth(
            &repo().join(format!("fixtures/infer_expected/{stem}.npy")),
            None,
        )
        .unwrap();
        let npy = read_depth(&out.path().join(format!("depth/{stem}.npy")), None).unwrap();
        // The EXR and the npy hold the same f32 bits.
        assert!(depth
            .iter()
            .zip(&npy.data)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        // Float64 reference vs our f32 forward: observed max relative error 4.7e-6.
        let mut worst = (0.0f64, 0usize);
        for (i, (a, e)) in depth.iter().zip(&expected.data).enumerate() {
            let rel = ((a - e).abs() / e) as f64;
            if rel > worst.0 {
                worst = (rel, i);
            }
        }
        assert!(
            worst.0 < 5e-5,
            "{stem}: max relative error {:.3e} at pixel ({}, {}): {} vs {}",
            worst.0,
            worst.1 % w,
            worst.1 / w,
            depth[worst.1],
            expected.data[worst.1]
        );
        let min = line["depth_min"].as_f64().unwrap();
        let max = line["depth_max"].as_f64().unwrap();
        assert!((0.5..=80.0).contains(&min) && (0.5..=80.0).contains(&max));
    }
}

/// `dcomplete infer DATA --model tiny -o OUT EXTRA...`.
fn infer_dataset(
    data: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    let model = tiny_model();
    let mut args = vec![
        "infer",
        data.to_str().unwrap(),
        "--model",
        &model,
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    dcomplete(&args)
}

#[test]
fn missing_run_wide_intrinsics_is_fatal() {
    let data = demo_copy();
    std::fs::remove_file(data.path().join("intrinsics.json")).unwrap();
    let out = tempfile::tempdir().unwrap();
    let r = infer_dataset(data.path(), out.path(), &[]);
    // Without any intrinsics every frame fails (pipeline.md 6.1).
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(stderr(&r).contains("no intrinsics"), "{}", stderr(&r));
    assert!(jsonl(out.path()).iter().all(|l| l["ok"] == false));
    assert!(std::fs::read_dir(out.path().join("depth"))
        .unwrap()
        .next()
        .is_none());
}

#[test]
fn zero_focal_in_run_wide_intrinsics_exits_2_before_any_frame() {
    let data = demo_copy();
    std::fs::write(
        data.path().join("intrinsics.json"),
        r#"{"fx": 0, "fy": 130, "cx": 79.5, "cy": 59.5, "width": 160, "height": 120}"#,
    )
    .unwrap();
    let out = tempfile::tempdir().unwrap();
    let r = infer_dataset(data.path(), out.path(), &[]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("intrinsics.json"), "{}", stderr(&r));
    assert!(!out.path().join("frames.jsonl").exists());
}

#[test]
fn bad_points_and_images_fail_or_warn_per_frame() {
    let data = demo_copy();
    let d = data.path();
    // frame 0: a text cell -> frame error with line and column
    std::fs::write(
        d.join("sparse/000000.csv"),
        "u,v,depth\n10,10,2\n20,20,abc\n",
    )
    .unwrap();
    // frame 1: NaN depth and a point outside the image -> dropped with warnings
    std::fs::write(
        d.join("sparse/000001.csv"),
        "u,v,depth\n10,10,NaN\n500,10,3\n30,30,4\n",
    )
    .unwrap();
    // frame 2: empty file -> no_points warning, processed
    std::fs::write(d.join("sparse/000002.csv"), "").unwrap();
    // frame 3: truncated PNG -> frame error
    let png = std::fs::read(d.join("rgb/000000.png")).unwrap();
    std::fs::write(d.join("rgb/000003.png"), &png[..png.len() / 2]).unwrap();
    std::fs::write(d.join("sparse/000003.csv"), "1,1,1\n").unwrap();
    let out = tempfile::tempdir().unwrap();
    let r = dcomplete(&[
        "infer",
        d.to_str().unwrap(),
        "--model",
        &tiny_model(),
        "-o",
        out.path().to_str().unwrap(),
        "--json",
    ]);
    let err = stderr(&r);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("sparse/000000.csv line 3, column 3 (\"depth\"): \"abc\" is not a number"),
        "{err}"
    );
    assert!(err.contains("dropped_non_finite: 1 point(s)"), "{err}");
    assert!(err.contains("dropped_outside_image: 1 point(s)"), "{err}");
    assert!(err.contains("no_points"), "{err}");
    assert!(err.contains("000003.png"), "{err}");
    assert!(err.contains("4 frames (2 failed)"), "{err}");
    let lines = jsonl(out.path());
    let ok: Vec<bool> = lines.iter().map(|l| l["ok"].as_bool().unwrap()).collect();
    assert_eq!(ok, [false, true, true, false]);
    assert_eq!(lines[1]["drop_reasons"]["non_finite"], 1);
    assert_eq!(lines[1]["points_used"], 1);
    assert_eq!(lines[0]["outputs"], serde_json::json!({}));
    assert!(lines[0]["error"].as_str().unwrap().contains("abc"));
    // --json prints the same lines on stdout.
    assert_eq!(String::from_utf8_lossy(&r.stdout).lines().count(), 4);
    // Failed frames leave nothing, not even temporaries.
    let names: Vec<String> = std::fs::read_dir(out.path().join("depth"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(sorted, ["000001.exr", "000002.exr"]);
}

#[test]
fn unwritable_output_folder_exits_2() {
    let data = demo_copy();
    let blocker = data.path().join("a-file");
    std::fs::write(&blocker, b"x").unwrap();
    let out = blocker.join("out");
    let r = dcomplete(&[
        "infer",
        data.path().to_str().unwrap(),
        "--model",
        &tiny_model(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("a-file"), "{}", stderr(&r));
}

#[test]
fn image_file_inputs_need_intrinsics() {
    let image = repo().join("fixtures/demo/rgb/000000.png");
    let r = dcomplete(&["infer", image.to_str().unwrap(), "--model", &tiny_model()]);
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("--intrinsics"), "{}", stderr(&r));
}

#[test]
fn single_image_with_points_file_writes_every_format() {
    let out = tempfile::tempdir().unwrap();
    let demo = repo().join("fixtures/demo");
    let r = dcomplete(&[
        "infer",
        demo.join("rgb/000001.png").to_str().unwrap(),
        "--intrinsics",
        demo.join("intrinsics.json").to_str().unwrap(),
        "--points",
        demo.join("sparse/000001.csv").to_str().unwrap(),
        "--model",
        &tiny_model(),
        "-o",
        out.path().to_str().unwrap(),
        "--format",
        "png16,exr",
        "--format",
        "npy",
        "--preview",
        "--pointcloud",
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    let line = &jsonl(out.path())[0];
    assert_eq!(line["dataset"], serde_json::Value::Null);
    assert_eq!(line["file"], "depth/000001.exr");
    for rel in [
        "depth/000001.exr",
        "depth/000001.npy",
        "depth/000001.png",
        "preview/000001.png",
        "pointcloud/000001.ply",
    ] {
        assert!(out.path().join(rel).is_file(), "{rel}");
    }
    let expected = read_depth(&repo().join("fixtures/infer_expected/000001.npy"), None).unwrap();
    let png16 = read_depth(&out.path().join("depth/000001.png"), None).unwrap();
    for (mm, e) in png16.data.iter().zip(&expected.data) {
        assert!((mm - e).abs() <= 0.0005 + 1e-4 * e, "{mm} vs {e}");
    }
}

#[test]
fn skip_existing_redoes_only_missing_frames() {
    let out = tempfile::tempdir().unwrap();
    let demo = repo().join("fixtures/demo");
    let model = tiny_model();
    let args = |extra: &[&str]| {
        let mut a = vec![
            "infer",
            demo.to_str().unwrap(),
            "--model",
            model.as_str(),
            "-o",
            out.path().to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let first = Command::new(env!("CARGO_BIN_EXE_dcomplete"))
        .args(args(&[]))
        .output()
        .unwrap();
    assert!(first.status.success());
    std::fs::remove_file(out.path().join("depth/000001.exr")).unwrap();
    std::fs::write(out.path().join("depth/.000002.exr.tmp-1-0"), b"stale").unwrap();
    let second = Command::new(env!("CARGO_BIN_EXE_dcomplete"))
        .args(args(&["--skip-existing"]))
        .output()
        .unwrap();
    assert!(second.status.success(), "{}", stderr(&second));
    assert!(
        stderr(&second).contains("1 frames (0 failed, 2 skipped)")
            || stderr(&second).contains("3 frames (0 failed, 2 skipped)"),
        "{}",
        stderr(&second)
    );
    assert!(out.path().join("depth/000001.exr").is_file());
    assert!(!out.path().join("depth/.000002.exr.tmp-1-0").exists());
    assert_eq!(jsonl(out.path()).len(), 3);
}
