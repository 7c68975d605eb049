//! The baselines of spec/pipeline.md 6.6. Points are the frame's *used* points (1.5) as
//! `(u, v, depth)`, in image pixels and metres; maps are row-major `width x height` f32.
//! `None` means "no prediction for the frame" (6.3).

use crate::error::{check_shape, Error};

/// Fits the inverse depth `1/d ≈ a * r + b` (6.6) to relative values `r` and depths `d`
/// (equal lengths; extra values of the longer slice are ignored): ordinary least squares
/// when n >= 2 and the r are not (numerically) all equal, else scale only (`b = 0`), else
/// `None` (no point, or every r = 0: the `no_fit` case).
pub fn fit_inverse_affine(r: &[f64], depths: &[f64]) -> Option<(f64, f64)> {
    let n = r.len().min(depths.len());
    let (r, y): (&[f64], Vec<f64>) = (&r[..n], depths[..n].iter().map(|d| 1.0 / d).collect());
    let sum_r2: f64 = r.iter().map(|r| r * r).sum();
    if n >= 2 {
        let mean_r = r.iter().sum::<f64>() / n as f64;
        let mean_y = y.iter().sum::<f64>() / n as f64;
        let srr: f64 = r.iter().map(|r| (r - mean_r) * (r - mean_r)).sum();
        if srr > 1e-12 * sum_r2.max(1.0) {
            let sry: f64 = r
                .iter()
                .zip(&y)
                .map(|(r, y)| (r - mean_r) * (y - mean_y))
                .sum();
            let a = sry / srr;
            return Some((a, mean_y - a * mean_r));
        }
    }
    if sum_r2 > 0.0 {
        let sry: f64 = r.iter().zip(&y).map(|(r, y)| r * y).sum();
        return Some((sry / sum_r2, 0.0));
    }
    None
}

/// The pixel index of a point: row floor(v + 0.5), column floor(u + 0.5). Used points are
/// inside the image (1.5); the clamp only keeps a caller's stray point from indexing out.
fn pixel_index(u: f64, v: f64, width: usize, height: usize) -> usize {
    let clamp = |x: f64, n: usize| ((x + 0.5).floor().max(0.0) as usize).min(n - 1);
    clamp(v, height) * width + clamp(u, width)
}

/// DAV2+LS: fits the relative map `relative` (the 3-channel model's output upsampled to
/// the image size) to the points on inverse depth and converts every pixel to metric depth
/// (`d_max` where the fitted inverse depth is <= 0 or non-finite, else `1/q` clamped to
/// `[d_min, d_max]`). `Ok(None)`: no fit (warning `no_fit`).
pub fn dav2_ls(
    relative: &[f32],
    width: usize,
    height: usize,
    points: &[(f64, f64, f64)],
    d_min: f64,
    d_max: f64,
) -> Result<Option<Vec<f32>>, Error> {
    check_shape("relative depth", relative.len(), width, height)?;
    if relative.is_empty() {
        return Ok(None);
    }
    let r: Vec<f64> = points
        .iter()
        .map(|&(u, v, _)| f64::from(relative[pixel_index(u, v, width, height)]))
        .collect();
    let d: Vec<f64> = points.iter().map(|p| p.2).collect();
    let Some((a, b)) = fit_inverse_affine(&r, &d) else {
        return Ok(None);
    };
    let depth = |r: f32| {
        let q = a * f64::from(r) + b;
        if q.is_finite() && q > 0.0 {
            (1.0 / q).clamp(d_min, d_max) as f32
        } else {
            d_max as f32
        }
    };
    Ok(Some(relative.iter().map(|&r| depth(r)).collect()))
}

/// The median of the used depths (mean of the two middle values for an even count) as a
/// constant map; `None` without points.
pub fn median_map(points: &[(f64, f64, f64)], width: usize, height: usize) -> Option<Vec<f32>> {
    let mut d: Vec<f64> = points.iter().map(|p| p.2).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    let mid = d.len() / 2;
    let median = if d.len() % 2 == 1 {
        d[mid]
    } else {
        (d[mid - 1] + d[mid]) / 2.0
    };
    Some(vec![median as f32; width * height])
}

/// Nearest-measurement fill: each pixel (x, y) takes the depth of the point minimising
/// (x - u)^2 + (y - v)^2, ties to the earlier point; `None` without points.
pub fn nearest_map(points: &[(f64, f64, f64)], width: usize, height: usize) -> Option<Vec<f32>> {
    let first = points.first()?;
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        let y = y as f64;
        for x in 0..width {
            let x = x as f64;
            let mut best = (f64::INFINITY, first.2);
            for &(u, v, d) in points {
                let dist = (x - u) * (x - u) + (y - v) * (y - v);
                if dist < best.0 {
                    best = (dist, d);
                }
            }
            out.push(best.1 as f32);
        }
    }
    Some(out)
}
