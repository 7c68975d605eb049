//! DAV2+LS, median and nearest (spec/pipeline.md 6.6).

use dcomplete_eval::baselines::{dav2_ls, fit_inverse_affine, median_map, nearest_map};

/// Deterministic pseudo-random values in [0, 1) (64-bit LCG), to keep tests free of a rand API.
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// Independent reference: least squares through the 2x2 normal equations.
fn normal_equations(r: &[f64], y: &[f64]) -> (f64, f64) {
    let n = r.len() as f64;
    let (sr, sy) = (r.iter().sum::<f64>(), y.iter().sum::<f64>());
    let srr: f64 = r.iter().map(|r| r * r).sum();
    let sry: f64 = r.iter().zip(y).map(|(r, y)| r * y).sum();
    let det = n * srr - sr * sr;
    ((n * sry - sr * sy) / det, (srr * sy - sr * sry) / det)
}

#[test]
fn exact_affine_relation_is_recovered() {
    let (a, b) = (0.3, 0.05);
    let mut s = 7;
    let r: Vec<f64> = (0..10).map(|_| 0.5 + 5.0 * lcg(&mut s)).collect();
    let d: Vec<f64> = r.iter().map(|r| 1.0 / (a * r + b)).collect();
    let (fa, fb) = fit_inverse_affine(&r, &d).expect("fit");
    assert!(
        (fa - a).abs() < 1e-12 && (fb - b).abs() < 1e-12,
        "fit {fa} {fb}"
    );
}

#[test]
fn dav2_ls_map_inverts_the_fitted_inverse_depth() {
    let (w, h) = (13, 7);
    let (a, b) = (0.2, 0.01);
    let mut s = 11;
    let relative: Vec<f32> = (0..w * h)
        .map(|_| (0.1 + 3.0 * lcg(&mut s)) as f32)
        .collect();
    let at = |u: usize, v: usize| f64::from(relative[v * w + u]);
    // Sub-pixel positions: (u, v) reads column floor(u + 0.5), row floor(v + 0.5).
    let pts: Vec<(f64, f64, f64)> = [(0.0, 0.0), (3.49, 2.5), (12.4, 6.4), (7.0, 1.2)]
        .iter()
        .map(|&(u, v)| (u, v, 0.0))
        .collect();
    let cells = [(0, 0), (3, 3), (12, 6), (7, 1)];
    let points: Vec<_> = pts
        .iter()
        .zip(cells)
        .map(|(p, (cu, cv))| (p.0, p.1, 1.0 / (a * at(cu, cv) + b)))
        .collect();
    let map = dav2_ls(&relative, w, h, &points, 0.5, 80.0)
        .expect("shape")
        .expect("fit");
    let mut max_err = 0f64;
    for (i, (&r, &got)) in relative.iter().zip(&map).enumerate() {
        let want = (1.0 / (a * f64::from(r) + b)).clamp(0.5, 80.0);
        let err = (f64::from(got) - want).abs();
        assert!(err <= want * 1e-6, "pixel {i}: {got} vs {want}");
        max_err = max_err.max(err);
    }
    eprintln!(
        "dav2_ls exact affine: max abs err {max_err:e} m over {} px",
        map.len()
    );
}

#[test]
fn one_point_and_equal_r_fit_scale_only() {
    assert_eq!(fit_inverse_affine(&[2.0], &[4.0]), Some((0.125, 0.0)));
    // Three equal r: OLS is degenerate, scale only: a = sum r y / sum r^2.
    let (a, b) = fit_inverse_affine(&[2.0, 2.0, 2.0], &[1.0, 2.0, 4.0]).expect("scale");
    assert_eq!(b, 0.0);
    assert!((a - (2.0 * (1.0 + 0.5 + 0.25)) / 12.0).abs() < 1e-15);
}

#[test]
fn no_point_or_all_zero_r_is_no_fit() {
    assert_eq!(fit_inverse_affine(&[], &[]), None);
    assert_eq!(fit_inverse_affine(&[0.0, 0.0], &[1.0, 2.0]), None);
    assert_eq!(
        dav2_ls(&[1.0; 4], 2, 2, &[], 0.5, 80.0).expect("shape"),
        None
    );
    assert_eq!(
        dav2_ls(&[0.0; 4], 2, 2, &[(0.0, 0.0, 3.0)], 0.5, 80.0).expect("shape"),
        None
    );
}

#[test]
fn outliers_are_not_rejected() {
    let mut s = 3;
    let r: Vec<f64> = (0..8).map(|_| 1.0 + 4.0 * lcg(&mut s)).collect();
    let mut d: Vec<f64> = r.iter().map(|r| 1.0 / (0.25 * r + 0.1)).collect();
    d[3] *= 5.0; // a multipath return
    let (a, b) = fit_inverse_affine(&r, &d).expect("fit");
    let y: Vec<f64> = d.iter().map(|d| 1.0 / d).collect();
    let (ra, rb) = normal_equations(&r, &y);
    assert!(
        (a - ra).abs() < 1e-12 && (b - rb).abs() < 1e-12,
        "{a} {b} vs normal equations {ra} {rb}"
    );
    assert!(
        (a - 0.25).abs() > 1e-3,
        "the outlier moves the plain least-squares fit"
    );
}

#[test]
fn nonpositive_or_nonfinite_inverse_depth_gives_d_max_and_range_is_clamped() {
    // Fit through (r=1, d=1) and (r=2, d=0.5): q = r exactly (a = 1, b = 0).
    let relative = [1.0, 2.0, -1.0, f32::NAN, 0.0, 100.0];
    let map = dav2_ls(
        &relative,
        6,
        1,
        &[(0.0, 0.0, 1.0), (1.0, 0.0, 0.5)],
        0.5,
        80.0,
    )
    .expect("shape")
    .expect("fit");
    assert_eq!(map, vec![1.0, 0.5, 80.0, 80.0, 80.0, 0.5]);
}

#[test]
fn median_of_odd_and_even_counts() {
    let odd =
        median_map(&[(0.0, 0.0, 3.0), (0.0, 0.0, 1.0), (0.0, 0.0, 2.0)], 2, 2).expect("points");
    assert_eq!(odd, vec![2.0; 4]);
    let even = median_map(
        &[
            (0.0, 0.0, 4.0),
            (0.0, 0.0, 1.0),
            (0.0, 0.0, 2.0),
            (0.0, 0.0, 10.0),
        ],
        3,
        1,
    )
    .expect("points");
    assert_eq!(even, vec![3.0; 3]);
    assert_eq!(median_map(&[], 2, 2), None);
}

#[test]
fn nearest_ties_go_to_the_earlier_point() {
    // Pixel (1, 0) is 1 px from both points; the first in file order wins.
    let map = nearest_map(&[(0.0, 0.0, 5.0), (2.0, 0.0, 7.0)], 3, 1).expect("points");
    assert_eq!(map, vec![5.0, 5.0, 7.0]);
    let map = nearest_map(&[(2.0, 0.0, 7.0), (0.0, 0.0, 5.0)], 3, 1).expect("points");
    assert_eq!(map, vec![5.0, 7.0, 7.0]);
    assert_eq!(nearest_map(&[], 2, 2), None);
}

#[test]
fn nearest_matches_brute_force_and_is_fast_at_640x480() {
    let (w, h) = (640, 480);
    let mut s = 99;
    let points: Vec<(f64, f64, f64)> = (0..10)
        .map(|_| {
            (
                lcg(&mut s) * 639.0,
                lcg(&mut s) * 479.0,
                0.5 + 50.0 * lcg(&mut s),
            )
        })
        .collect();
    let start = std::time::Instant::now();
    let map = nearest_map(&points, w, h).expect("points");
    let elapsed = start.elapsed();
    eprintln!("nearest 640x480, 10 points: {elapsed:?}");
    assert!(elapsed.as_secs_f64() < 1.0);
    for (i, &got) in map.iter().enumerate().step_by(97) {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        let best = points
            .iter()
            .min_by(|a, b| {
                let da = (x - a.0).powi(2) + (y - a.1).powi(2);
                let db = (x - b.0).powi(2) + (y - b.1).powi(2);
                da.total_cmp(&db)
            })
            .expect("points");
        assert_eq!(got, best.2 as f32, "pixel ({x}, {y})");
    }
}
