//! End-to-end tests of `dcomplete sparsify` (pipeline.md 7): reproducible files, per-frame
//! independence of the draws, the --force pre-check, depths read from GT, noise, a frame
//! without candidates, and the output feeding `eval` directly.

use std::path::{Path, PathBuf};
use std::process::Output;

use dcomplete_io::depth::{encode_png16, read_depth};

mod common;
use common::{copy_tree, dcomplete, repo, stderr};

/// fixtures/demo without its sparse/ folder, plus 000003 whose GT has no valid pixel.
fn dataset(root: &Path) -> PathBuf {
    let ds = root.join("yard");
    copy_tree(&repo().join("fixtures/demo"), &ds);
    std::fs::remove_dir_all(ds.join("sparse")).unwrap();
    std::fs::copy(ds.join("rgb/000000.png"), ds.join("rgb/000003.png")).unwrap();
    let zeros = encode_png16(160, 120, &vec![0.0; 160 * 120]).unwrap().0;
    std::fs::write(ds.join("gt/000003.png"), zeros).unwrap();
    ds
}

fn sparsify(ds: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sparsify",
        ds.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    dcomplete(&args)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The (u, v, depth) rows of a written points file, checking the header.
fn rows(path: &Path) -> Vec<(usize, usize, f64)> {
    let text = read(path);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("u,v,depth"), "{}", path.display());
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            assert_eq!(c.len(), 3, "{l}");
            (
                c[0].parse().unwrap(),
                c[1].parse().unwrap(),
                c[2].parse().unwrap(),
            )
        })
        .collect()
}

const STEMS: [&str; 4] = ["000000", "000001", "000002", "000003"];

#[test]
fn points_come_from_gt_reproducibly_and_per_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    let run = sparsify(&ds, &one, &["--seed", "7", "--n-min", "2", "--n-max", "6"]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(err.contains("000003.png: no_candidates"), "{err}");
    let again = sparsify(&ds, &two, &["--seed", "7", "--n-min", "2", "--n-max", "6"]);
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    for stem in STEMS {
        let file = format!("sparse/{stem}.csv");
        assert_eq!(read(&one.join(&file)), read(&two.join(&file)), "{stem}");
    }
    assert_eq!(
        read(&one.join("sparsify.json")),
        read(&two.join("sparsify.json"))
    );
    let meta: serde_json::Value = serde_json::from_str(&read(&one.join("sparsify.json"))).unwrap();
    assert_eq!(meta["options"]["seed"], 7);
    assert_eq!(meta["options"]["n_max"], 6);
    assert_eq!(meta["dcomplete_version"], env!("CARGO_PKG_VERSION"));

    assert!(rows(&one.join("sparse/000003.csv")).is_empty());
    for stem in &STEMS[..3] {
        let points = rows(&one.join(format!("sparse/{stem}.csv")));
        assert!((2..=6).contains(&points.len()), "{stem}: {points:?}");
        let gt = read_depth(&ds.join(format!("gt/{stem}.png")), None).unwrap();
        for &(u, v, depth) in &points {
            let g = gt.data[v * gt.width + u];
            assert_eq!(
                depth,
                f64::from(g),
                "{stem} ({u}, {v}): the GT value, read back exactly"
            );
            assert!((0.5..=80.0).contains(&depth));
        }
        let mut unique = points.clone();
        unique.dedup();
        assert_eq!(unique.len(), points.len(), "drawn without replacement");
    }

    // A frame's draws depend on the seed and its stem only, not on the other frames.
    let alone = tmp.path().join("alone");
    copy_tree(&ds, &alone);
    for stem in ["000000", "000002", "000003"] {
        std::fs::remove_file(alone.join(format!("rgb/{stem}.png"))).unwrap();
    }
    let out = tmp.path().join("alone-out");
    let run = sparsify(
        &alone,
        &out,
        &["--seed", "7", "--n-min", "2", "--n-max", "6"],
    );
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert_eq!(
        read(&out.join("sparse/000001.csv")),
        read(&one.join("sparse/000001.csv"))
    );
    // Another seed draws other points somewhere.
    let other = tmp.path().join("other");
    let run = sparsify(
        &ds,
        &other,
        &["--seed", "8", "--n-min", "2", "--n-max", "6"],
    );
    assert_eq!(run.status.code(), Some(0));
    assert!(STEMS[..3].iter().any(|s| {
        let file = format!("sparse/{s}.csv");
        read(&other.join(&file)) != read(&one.join(&file))
    }));
}

#[test]
fn existing_points_need_force_and_nothing_is_written_before() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let out = tmp.path().join("out");
    assert_eq!(sparsify(&ds, &out, &[]).status.code(), Some(0));
    let first = read(&out.join("sparse/000001.csv"));
    // 000000 is gone, 000001 exists: the run must stop before writing any frame.
    std::fs::remove_file(out.join("sparse/000000.csv")).unwrap();
    std::fs::write(out.join("sparse/000001.csv"), "u,v,depth\n").unwrap();
    let run = sparsify(&ds, &out, &[]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(
        err.contains("000001.csv: already exists (use --force"),
        "{err}"
    );
    assert!(!out.join("sparse/000000.csv").exists());
    assert_eq!(read(&out.join("sparse/000001.csv")), "u,v,depth\n");
    let run = sparsify(&ds, &out, &["--force"]);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert_eq!(read(&out.join("sparse/000001.csv")), first);
    assert!(out.join("sparse/000000.csv").exists());
}

#[test]
fn full_noise_multiplies_every_depth() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let (plain, noisy) = (tmp.path().join("plain"), tmp.path().join("noisy"));
    assert_eq!(
        sparsify(&ds, &plain, &["--seed", "3"]).status.code(),
        Some(0)
    );
    let run = sparsify(
        &ds,
        &noisy,
        &["--seed", "3", "--noise-prob", "1", "--noise-range", "2,2"],
    );
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    for stem in STEMS {
        let file = format!("sparse/{stem}.csv");
        let (p, n) = (rows(&plain.join(&file)), rows(&noisy.join(&file)));
        assert_eq!(
            p.len(),
            n.len(),
            "{stem}: the noise draws come after the points"
        );
        for (a, b) in p.iter().zip(&n) {
            assert_eq!((a.0, a.1), (b.0, b.1));
            assert_eq!(b.2, a.2 * 2.0, "{stem}");
        }
    }
}

#[test]
fn sparsify_into_the_dataset_feeds_eval() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let run = sparsify(&ds, &ds, &[]);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    let report = tmp.path().join("report");
    let eval = dcomplete(&[
        "eval",
        ds.to_str().unwrap(),
        "--method",
        "median",
        "-o",
        report.to_str().unwrap(),
    ]);
    assert_eq!(eval.status.code(), Some(0), "{}", stderr(&eval));
    let json: serde_json::Value = serde_json::from_str(&read(&report.join("report.json"))).unwrap();
    assert_eq!(json["datasets"][0]["frames"], 3);
    assert_eq!(
        json["datasets"][0]["excluded"],
        serde_json::json!(["000003"])
    );
}

#[test]
fn bad_options_and_datasets_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let out = tmp.path().join("out");
    let cases: [(&[&str], &str); 6] = [
        (
            &["--n-min", "5", "--n-max", "2"],
            "--n-min 5 is larger than --n-max 2",
        ),
        (&["--noise-prob", "1.5"], "--noise-prob"),
        (&["--noise-range", "1.2,1.1"], "--noise-range"),
        (&["--noise-range", "1.2"], "LOW,HIGH"),
        (&["--quality", "0"], "--quality"),
        (&["--d-min", "9", "--d-max", "1"], "--d-min"),
    ];
    for (extra, message) in cases {
        let run = sparsify(&ds, &out, extra);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(message), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?} wrote output");
    }
    std::fs::remove_dir_all(ds.join("gt")).unwrap();
    let run = sparsify(&ds, &out, &[]);
    assert_eq!(run.status.code(), Some(2));
    assert!(stderr(&run).contains("no gt/ folder"), "{}", stderr(&run));
    let run = sparsify(tmp.path(), &out, &[]);
    assert_eq!(run.status.code(), Some(2));
    assert!(stderr(&run).contains("not a dataset"));
}
