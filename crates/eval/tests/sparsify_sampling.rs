//! sparsify steps 3-6 (spec/pipeline.md 7): candidates, reproducible drawing, noise, CSV.

use dcomplete_eval::sparsify::{
    frame_seed, good_features_to_track, points_csv, sparsify_frame, sparsify_json, GreyImage,
    SparsePoint, SparsifyOptions,
};

/// A 96x64 image of bright squares on dark ground: many well separated corners.
fn squares() -> GreyImage {
    let (w, h) = (96, 64);
    let data = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            if (x % 16) >= 4 && (x % 16) < 11 && (y % 16) >= 5 && (y % 16) < 12 {
                220
            } else {
                30
            }
        })
        .collect();
    GreyImage {
        width: w,
        height: h,
        data,
    }
}

/// GT: depth 1 + u/10 + v/100 (so a depth identifies its pixel), 0 (invalid) in the left
/// quarter, 100 m (beyond d_max) in the bottom rows.
fn gt(w: usize, h: usize, sx: f64, sy: f64) -> Vec<f32> {
    (0..w * h)
        .map(|i| {
            let (u, v) = ((i % w) as f64 * sx, (i / w) as f64 * sy);
            if u < 24.0 {
                0.0
            } else if v >= 56.0 {
                100.0
            } else {
                (1.0 + u / 10.0 + v / 100.0) as f32
            }
        })
        .collect()
}

#[test]
fn frame_seed_is_fnv1a_of_seed_and_stem() {
    // Values from an independent Python FNV-1a.
    assert_eq!(frame_seed(0, "000123"), 0xb672_71e8_ecaa_8499);
    assert_eq!(frame_seed(42, "é"), 0x490b_287e_d5e0_6137);
}

#[test]
fn points_are_usable_distinct_corners_and_reproducible() {
    let grey = squares();
    let depth = gt(96, 64, 1.0, 1.0);
    let opts = SparsifyOptions {
        n_min: 3,
        n_max: 8,
        ..SparsifyOptions::default()
    };
    let corners = good_features_to_track(&grey.data, 96, 64, 100, 0.01, 10.0);
    let usable = corners.iter().filter(|&&(u, v)| u >= 24 && v < 56).count();
    let mut sizes = std::collections::BTreeSet::new();
    for stem in ["a", "b", "c", "d", "e", "f", "g", "h"] {
        let s = sparsify_frame(&grey, &depth, 96, 64, stem, &opts).expect("frame");
        assert_eq!(s.candidates, usable);
        assert!(
            (3..=8).contains(&s.points.len()),
            "{stem}: {} points",
            s.points.len()
        );
        let mut seen = std::collections::HashSet::new();
        for p in &s.points {
            assert!(corners.contains(&(p.u, p.v)), "{p:?} is a corner");
            assert!(p.u >= 24 && p.v < 56, "{p:?} has usable GT");
            assert_eq!(p.depth, f64::from(depth[p.v as usize * 96 + p.u as usize]));
            assert!(seen.insert((p.u, p.v)), "drawn without replacement");
        }
        assert_eq!(
            s,
            sparsify_frame(&grey, &depth, 96, 64, stem, &opts).expect("frame"),
            "reproducible"
        );
        sizes.insert(s.points.len());
    }
    assert!(sizes.len() > 1, "N varies between frames: {sizes:?}");
    let other_seed = SparsifyOptions {
        seed: 1,
        ..opts.clone()
    };
    let draws = |o: &SparsifyOptions| {
        ["a", "b", "c"].map(|s| {
            sparsify_frame(&grey, &depth, 96, 64, s, o)
                .expect("frame")
                .points
        })
    };
    assert_ne!(
        draws(&opts),
        draws(&other_seed),
        "the seed changes the draw"
    );
}

#[test]
fn gt_of_another_size_is_sampled_at_the_scaled_pixel() {
    let grey = squares();
    // GT at half resolution: pixel (u, v) reads GT (floor((u + 0.5) / 2), floor((v + 0.5) / 2)).
    let depth = gt(48, 32, 2.0, 2.0);
    let opts = SparsifyOptions {
        n_min: 10,
        n_max: 10,
        ..SparsifyOptions::default()
    };
    let s = sparsify_frame(&grey, &depth, 48, 32, "x", &opts).expect("frame");
    assert!(!s.points.is_empty());
    for p in &s.points {
        let (gx, gy) = ((p.u as usize * 2 + 1) / 4, (p.v as usize * 2 + 1) / 4);
        assert_eq!(p.depth, f64::from(depth[gy * 48 + gx]), "{p:?}");
    }
}

#[test]
fn noise_multiplies_by_a_factor_in_range() {
    let grey = squares();
    let depth = gt(96, 64, 1.0, 1.0);
    let base = SparsifyOptions {
        n_min: 10,
        n_max: 10,
        ..SparsifyOptions::default()
    };
    let clean = sparsify_frame(&grey, &depth, 96, 64, "n", &base).expect("frame");
    let fixed = SparsifyOptions {
        noise_prob: 1.0,
        noise_range: [2.0, 2.0],
        ..base.clone()
    };
    let doubled = sparsify_frame(&grey, &depth, 96, 64, "n", &fixed).expect("frame");
    for (c, d) in clean.points.iter().zip(&doubled.points) {
        assert_eq!(
            (c.u, c.v),
            (d.u, d.v),
            "noise draws come after the sampling"
        );
        assert_eq!(d.depth, c.depth * 2.0);
    }
    let ranged = SparsifyOptions {
        noise_prob: 0.5,
        noise_range: [0.9, 1.1],
        ..base
    };
    let noisy = sparsify_frame(&grey, &depth, 96, 64, "n", &ranged).expect("frame");
    let changed = noisy
        .points
        .iter()
        .zip(&clean.points)
        .filter(|(n, c)| n.depth != c.depth)
        .count();
    for (n, c) in noisy.points.iter().zip(&clean.points) {
        let f = n.depth / c.depth;
        assert!((0.9 - 1e-6..=1.1 + 1e-6).contains(&f), "factor {f}");
    }
    assert!(
        changed > 0 && changed < noisy.points.len(),
        "{changed} of {} changed",
        noisy.points.len()
    );
}

#[test]
fn no_candidates_and_bad_options() {
    let grey = squares();
    let s = sparsify_frame(
        &grey,
        &vec![0.0; 96 * 64],
        96,
        64,
        "z",
        &SparsifyOptions::default(),
    )
    .expect("frame");
    assert_eq!((s.candidates, s.points.len()), (0, 0));
    let bad = SparsifyOptions {
        n_min: 5,
        n_max: 2,
        ..SparsifyOptions::default()
    };
    let err =
        sparsify_frame(&grey, &vec![1.0; 96 * 64], 96, 64, "z", &bad).expect_err("n_min > n_max");
    assert_eq!(err.to_string(), "--n-min 5 is larger than --n-max 2");
    let err = sparsify_frame(&grey, &[1.0; 3], 2, 2, "z", &SparsifyOptions::default())
        .expect_err("shape");
    assert_eq!(err.to_string(), "ground truth: 3 values for a 2x2 map");
}

#[test]
fn csv_and_json_outputs() {
    let csv = points_csv(&[
        SparsePoint {
            u: 12,
            v: 3,
            depth: 2.35,
        },
        SparsePoint {
            u: 0,
            v: 40,
            depth: 10.0,
        },
    ]);
    assert_eq!(csv, "u,v,depth\n12,3,2.35\n0,40,10\n");
    let json: serde_json::Value =
        serde_json::from_str(&sparsify_json(&SparsifyOptions::default(), "0.1.0")).expect("json");
    assert_eq!(json["dcomplete_version"], "0.1.0");
    assert_eq!(json["options"]["n_max"], 10);
    assert_eq!(
        json["options"]["noise_range"],
        serde_json::json!([0.9, 1.1])
    );
}

#[test]
fn tiny_images_have_no_corners() {
    assert!(good_features_to_track(&[10, 200, 10, 200], 2, 2, 10, 0.01, 1.0).is_empty());
    assert!(
        good_features_to_track(&[0; 5], 2, 2, 10, 0.01, 1.0).is_empty(),
        "length mismatch"
    );
}

#[test]
fn dataset_run_writes_csvs_and_json_and_refuses_to_overwrite() {
    use dcomplete_eval::sparsify::{points_path, sparsify_dataset, SparsifyFrame};
    let dir = tempfile::tempdir().expect("tempdir");
    let grey = squares();
    let img = image::GrayImage::from_raw(96, 64, grey.data.clone()).expect("image");
    img.save(dir.path().join("a.png")).expect("png");
    let depth = gt(96, 64, 1.0, 1.0);
    std::fs::write(
        dir.path().join("a.npy"),
        dcomplete_io::depth::encode_npy(96, 64, &depth),
    )
    .expect("npy");
    let frames = vec![
        SparsifyFrame {
            stem: "a".into(),
            image: dir.path().join("a.png"),
            gt: Some(dir.path().join("a.npy")),
        },
        SparsifyFrame {
            stem: "b".into(),
            image: dir.path().join("a.png"),
            gt: None,
        },
    ];
    let out = dir.path().join("out");
    let opts = SparsifyOptions::default();
    let results = sparsify_dataset(&frames, &out, &opts, false, "0.1.0").expect("run");
    let a = results[0].result.as_ref().expect("frame a");
    assert_eq!(results[0].stem, "a");
    let direct = sparsify_frame(&grey, &depth, 96, 64, "a", &opts).expect("frame");
    assert_eq!(a, &direct, "the decoded PNG gives the in-memory result");
    assert_eq!(
        std::fs::read_to_string(points_path(&out, "a")).expect("csv"),
        points_csv(&direct.points)
    );
    let err = results[1].result.as_ref().expect_err("no GT");
    assert!(err.to_string().contains("no ground truth gt/b.*"), "{err}");
    assert!(
        !points_path(&out, "b").exists(),
        "a failed frame writes nothing"
    );
    assert!(out.join("sparsify.json").is_file());
    let err = sparsify_dataset(&frames, &out, &opts, false, "0.1.0").expect_err("existing CSV");
    assert!(err.to_string().contains("already exists"), "{err}");
    sparsify_dataset(&frames, &out, &opts, true, "0.1.0").expect("--force");
}

#[test]
fn corners_at_640x480_take_milliseconds() {
    let (w, h) = (640, 480);
    let grey: Vec<u8> = (0..w * h)
        .map(|i| (((i % w) / 7 + (i / w) / 5) % 2 * 180 + (i * 7919 % 31)) as u8)
        .collect();
    let start = std::time::Instant::now();
    let corners = good_features_to_track(&grey, w, h, 100, 0.01, 10.0);
    let elapsed = start.elapsed();
    eprintln!(
        "goodFeaturesToTrack 640x480: {elapsed:?}, {} corners",
        corners.len()
    );
    assert_eq!(corners.len(), 100);
    assert!(elapsed.as_secs_f64() < 2.0);
}
