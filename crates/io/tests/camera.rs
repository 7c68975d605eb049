//! The shared camera model: projection vs OpenCV values, fold radii, undistortion.

mod common;

use dcomplete_io::camera::{inside_image, Distortion, Intrinsics, Projection, Projector};
use dcomplete_io::intrinsics::parse_intrinsics;
use dcomplete_io::points::parse_points_csv;
use serde_json::Value;

fn pinhole(distortion: Distortion) -> Intrinsics {
    Intrinsics {
        fx: 600.0,
        fy: 590.0,
        cx: 319.5,
        cy: 239.5,
        skew: 0.0,
        width: 640,
        height: 480,
        distortion,
    }
}

fn pixel(p: Projection) -> (f64, f64) {
    match p {
        Projection::Pixel { u, v } => (u, v),
        other => panic!("expected a pixel, got {other:?}"),
    }
}

#[test]
fn pinhole_hand_values() {
    let p = Projector::new(&pinhole(Distortion::None));
    // u = 600 * 0.3 / 3 + 319.5, v = 590 * 0.2 / 3 + 239.5.
    assert_eq!(
        pixel(p.project([0.3, 0.2, 3.0])),
        (379.5, 590.0 * (0.2 / 3.0) + 239.5)
    );
    assert_eq!(pixel(p.project([0.0, 0.0, 7.0])), (319.5, 239.5));
    assert_eq!(p.project([1.0, 1.0, 0.0]), Projection::Behind);
    assert_eq!(p.project([1.0, 1.0, -2.0]), Projection::Behind);
    assert_eq!(p.project([1.0, 1.0, f64::NAN]), Projection::Behind);
    assert_eq!(p.fold_radius(), f64::INFINITY);
    // Far off-axis points still project without distortion (no fold).
    assert!(matches!(
        p.project([1e6, 0.0, 1.0]),
        Projection::Pixel { .. }
    ));
}

#[test]
fn plumb_bob_hand_value() {
    let (k1, k2, p1, p2, k3) = (-0.28, 0.09, 0.0012, -0.0008, -0.012);
    let p = Projector::new(&pinhole(Distortion::PlumbBob([k1, k2, p1, p2, k3])));
    let (a, b) = (0.5f64 / 2.0, -0.25f64 / 2.0);
    let r2 = a * a + b * b;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    let xd = a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a);
    let yd = b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b;
    let (u, v) = pixel(p.project([0.5, -0.25, 2.0]));
    assert!((u - (600.0 * xd + 319.5)).abs() < 1e-12 && (v - (590.0 * yd + 239.5)).abs() < 1e-12);
}

/// The xyz cases of fixtures/preprocess/sparse_cases.json: u, v from cv2.projectPoints and
/// cv2.fisheye.projectPoints (agreeing with the spec formulas within 6e-14 px).
#[test]
fn opencv_projections_of_the_sparse_cases() {
    let text = std::fs::read_to_string(common::preprocess("sparse_cases.json")).unwrap();
    let cases: Value = serde_json::from_str(&text).unwrap();
    let mut checked = 0;
    for case in cases["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let csv = case["csv"].as_str().unwrap();
        let Ok(points) = parse_points_csv(csv.as_bytes(), name) else {
            continue;
        };
        if points.format != dcomplete_io::points::PointsFormat::Xyz {
            continue;
        }
        let intr = parse_intrinsics(&case["intrinsics"].to_string(), name).unwrap();
        let (w, h) = (
            case["image_width"].as_u64().unwrap() as u32,
            case["image_height"].as_u64().unwrap() as u32,
        );
        let projector = Projector::new(&intr.scaled_to(w, h));
        let data_lines: Vec<usize> = csv
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
            .map(|(i, _)| i + 1)
            .skip(1)
            .collect();
        for point in case["expected"]["points"].as_array().unwrap() {
            let (Some(u), Some(v)) = (point["u"].as_f64(), point["v"].as_f64()) else {
                continue;
            };
            let line = point["line"].as_u64().unwrap() as usize;
            let row = data_lines.iter().position(|&l| l == line).unwrap();
            let (gu, gv) = pixel(projector.project(points.rows[row]));
            assert!(
                (gu - u).abs() < 1e-9 && (gv - v).abs() < 1e-9,
                "{name} line {line}: ({gu}, {gv}) vs ({u}, {v})"
            );
            let inside = inside_image(gu, gv, w as usize, h as usize);
            assert_eq!(
                inside,
                point["status"] != "outside_image",
                "{name} line {line}"
            );
            checked += 1;
        }
    }
    eprintln!("checked {checked} projected points");
    assert!(checked >= 10, "only {checked} points checked");
}

#[test]
fn fisheye_with_skew_matches_opencv() {
    // cv2.fisheye.projectPoints(alpha = 0.01): u = fx (x_d + alpha y_d) + cx, so s = fx * alpha.
    let intr = Intrinsics {
        fx: 280.0,
        fy: 275.0,
        cx: 319.5,
        cy: 239.5,
        skew: 2.8,
        width: 640,
        height: 480,
        distortion: Distortion::Equidistant([0.05, -0.01, 0.002, -0.0003]),
    };
    let p = Projector::new(&intr);
    let want = [
        ((0.3, 0.2, 3.0), (347.5721269180335, 257.7588337333473)),
        ((-1.2, 0.8, 1.0), (87.5271512138404, 392.40636005799115)),
    ];
    for ((x, y, z), (u, v)) in want {
        let (gu, gv) = pixel(p.project([x, y, z]));
        assert!(
            (gu - u).abs() < 1e-9 && (gv - v).abs() < 1e-9,
            "({gu}, {gv}) vs ({u}, {v})"
        );
    }
}

#[test]
fn fold_radii() {
    let fold = |d| Projector::new(&pinhole(d)).fold_radius();
    // The camera of fixtures/mcap (spec/io.md 3.6: 2.225); samples are 0.001 k.
    assert_eq!(
        fold(Distortion::PlumbBob([
            -0.21, 0.045, 0.0012, -0.0008, -0.004
        ])),
        0.001 * 2225.0
    );
    // Values of an independent Python scan of the same rule.
    assert_eq!(
        fold(Distortion::PlumbBob([-0.28, 0.09, 0.0012, -0.0008, -0.012])),
        0.001 * 1862.0
    );
    assert_eq!(
        fold(Distortion::RationalPolynomial([
            0.8, -0.3, 0.001, 0.0005, 0.02, 1.1, -0.1, 0.05
        ])),
        0.001 * 1142.0
    );
    // Denominator 1 - 0.5 r^4 reaches 0 at r = 1.189...: the fold is the first sample past it.
    assert_eq!(
        fold(Distortion::RationalPolynomial([
            0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5, 0.0
        ])),
        0.001 * 1190.0
    );
    assert_eq!(
        fold(Distortion::Equidistant([0.05, -0.01, 0.002, -0.0003])),
        f64::INFINITY
    );
    assert_eq!(
        fold(Distortion::Equidistant([-0.5, 0.0, 0.0, 0.0])),
        0.001 * 817.0
    );
    assert_eq!(fold(Distortion::PlumbBob([0.0; 5])), f64::INFINITY);
}

#[test]
fn beyond_the_fold_is_reported() {
    let p = Projector::new(&pinhole(Distortion::PlumbBob([
        -0.21, 0.045, 0.0012, -0.0008, -0.004,
    ])));
    // r = 2.224 is kept, r = 2.225 is beyond.
    assert!(matches!(
        p.project([2.224, 0.0, 1.0]),
        Projection::Pixel { .. }
    ));
    assert_eq!(p.project([2.225, 0.0, 1.0]), Projection::BeyondFold);
    assert_eq!(p.project([0.0, -30.0, 2.0]), Projection::BeyondFold);
    let fisheye = Projector::new(&pinhole(Distortion::Equidistant([-0.5, 0.0, 0.0, 0.0])));
    let t = 0.817f64.tan();
    assert_eq!(
        fisheye.project([t * 1.000001, 0.0, 1.0]),
        Projection::BeyondFold
    );
    assert!(matches!(
        fisheye.project([t * 0.999, 0.0, 1.0]),
        Projection::Pixel { .. }
    ));
}

#[test]
fn all_zero_distortion_is_the_pinhole() {
    let plain = Projector::new(&pinhole(Distortion::None));
    let zero = Projector::new(&pinhole(Distortion::Equidistant([0.0; 4])));
    assert_eq!(
        plain.project([0.7, -0.4, 1.3]),
        zero.project([0.7, -0.4, 1.3])
    );
}

#[test]
fn inside_image_bounds() {
    assert!(inside_image(-0.5, -0.5, 7, 5));
    assert!(!inside_image(-0.5000001, 0.0, 7, 5));
    assert!(inside_image(6.4999999, 4.4999, 7, 5));
    assert!(!inside_image(6.5, 0.0, 7, 5));
    assert!(!inside_image(0.0, 4.5, 7, 5));
    assert!(!inside_image(f64::NAN, 0.0, 7, 5));
    assert!(!inside_image(0.0, f64::INFINITY, 7, 5));
}

#[test]
fn undistortion_round_trips() {
    let models = [
        Distortion::None,
        Distortion::PlumbBob([-0.21, 0.045, 0.0012, -0.0008, -0.004]),
        Distortion::PlumbBob([-0.28, 0.09, 0.0012, -0.0008, -0.012]),
        Distortion::RationalPolynomial([0.8, -0.3, 0.001, 0.0005, 0.02, 1.1, -0.1, 0.05]),
        Distortion::Equidistant([0.05, -0.01, 0.002, -0.0003]),
    ];
    for distortion in models {
        for skew in [0.0, 1.5] {
            let intr = Intrinsics {
                skew,
                ..pinhole(distortion)
            };
            let p = Projector::new(&intr);
            let mut worst = 0.0f64;
            // A grid over the whole image (corners included).
            for v in (0..480).step_by(37).chain([479]) {
                for u in (0..640).step_by(41).chain([639]) {
                    let (xn, yn) = p.unproject_normalised(f64::from(u), f64::from(v));
                    let (gu, gv) = pixel(p.project([xn * 2.5, yn * 2.5, 2.5]));
                    worst = worst
                        .max((gu - f64::from(u)).abs())
                        .max((gv - f64::from(v)).abs());
                }
            }
            eprintln!("{distortion:?} skew {skew}: worst round trip {worst:.2e} px");
            assert!(worst < 1e-9, "{distortion:?}: {worst}");
        }
    }
}
