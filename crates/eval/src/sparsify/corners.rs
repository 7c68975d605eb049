//! Shi-Tomasi corners exactly as OpenCV 5.1's `goodFeaturesToTrack(grey, maxCorners,
//! qualityLevel, minDistance, blockSize = 3, useHarrisDetector = false)` computes them on
//! x86-64 (opencv-python wheels, AVX2 dispatch), down to the f32 rounding of every step, so
//! that exactly tied and near-threshold responses resolve as OpenCV resolves them. The
//! rounding sequence was established against `cv2.Sobel` / `cv2.cornerMinEigenVal` outputs
//! bit for bit (tools/make_eval_fixtures.py; fixtures/eval/corners.json checks the result).

/// Sobel kernel weights: the smoothing kernel [1, 2, 1] times cornerMinEigenVal's scale
/// 1 / (2^(ksize-1) * blockSize * 255) = 1 / 3060, as f32.
const K1: f32 = (1.0 / 3060.0) as f32;
const K0: f32 = 2.0 * K1;

/// OpenCV's vectorised row filter handles blocks of 32 pixels (AVX2 u8 lanes) with fused
/// multiply-adds; the remaining columns of a row take the scalar path without them.
const ROW_BLOCK: usize = 32;

/// BORDER_REFLECT_101 for an index at most one step outside `0..n` (n >= 1).
fn reflect(i: isize, n: usize) -> usize {
    if n == 1 {
        0
    } else if i < 0 {
        (-i) as usize
    } else if i as usize >= n {
        2 * n - 2 - i as usize
    } else {
        i as usize
    }
}

/// `Sobel(grey, CV_32F, 1, 0, 3, K)` and `Sobel(grey, CV_32F, 0, 1, 3, K)`.
fn sobel(grey: &[u8], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let px = |x: isize, y: usize| f32::from(grey[y * w + reflect(x, w)]);
    // Row passes over the reflected rows: the x difference for Dx, the smoothing for Dy.
    let mut diff = vec![0f32; w * h];
    let mut smooth = vec![0f32; w * h];
    let vector_cols = w / ROW_BLOCK * ROW_BLOCK;
    for y in 0..h {
        for x in 0..w {
            let xi = x as isize;
            let (p0, p1, p2) = (px(xi - 1, y), px(xi, y), px(xi + 1, y));
            diff[y * w + x] = p2 - p0;
            smooth[y * w + x] = if x < vector_cols {
                p2.mul_add(K1, p1.mul_add(K0, p0 * K1))
            } else {
                p0 * K1 + p1 * K0 + p2 * K1
            };
        }
    }
    // Column passes: smoothing (Dx, kernel scaled) and the y difference (Dy).
    let mut dx = vec![0f32; w * h];
    let mut dy = vec![0f32; w * h];
    for y in 0..h {
        let up = reflect(y as isize - 1, h) * w;
        let down = reflect(y as isize + 1, h) * w;
        let row = y * w;
        for x in 0..w {
            dx[row + x] = (diff[up + x] + diff[down + x]).mul_add(K1, diff[row + x] * K0);
            dy[row + x] = smooth[down + x] - smooth[up + x];
        }
    }
    (dx, dy)
}

/// Unnormalised 3x3 `boxFilter` of an f32 map, BORDER_REFLECT_101, as OpenCV computes it
/// for f32 input: row sums in f64, then a running column sum in f64, rounded to f32.
fn box3(src: &[f32], w: usize, h: usize) -> Vec<f32> {
    let rows: Vec<f64> = (0..h)
        .flat_map(|y| {
            (0..w).map(move |x| {
                let at = |x: isize| f64::from(src[y * w + reflect(x, w)]);
                let xi = x as isize;
                at(xi - 1) + at(xi) + at(xi + 1)
            })
        })
        .collect();
    let row = |y: isize| &rows[reflect(y, h) * w..][..w];
    let mut sum = vec![0f64; w];
    for (s, (a, b)) in sum.iter_mut().zip(row(-1).iter().zip(row(0))) {
        *s += a;
        *s += b;
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        let (entering, leaving) = (row(y as isize + 1), row(y as isize - 1));
        for x in 0..w {
            let s0 = sum[x] + entering[x];
            out[y * w + x] = s0 as f32;
            sum[x] = s0 - leaving[x];
        }
    }
    out
}

/// OpenCV's `cornerMinEigenVal(grey, blockSize = 3, ksize = 3)` (the Shi-Tomasi response):
/// the smaller eigenvalue of the 3x3 box-summed structure tensor of the Sobel derivatives,
/// bit for bit. `grey` is row-major `w x h`.
pub fn corner_min_eigenvalues(grey: &[u8], w: usize, h: usize) -> Result<Vec<f32>, crate::Error> {
    crate::error::check_shape("grey image", grey.len(), w, h)?;
    Ok(min_eigenvalues(grey, w, h))
}

/// [`corner_min_eigenvalues`] on a slice of the right length.
fn min_eigenvalues(grey: &[u8], w: usize, h: usize) -> Vec<f32> {
    let (dx, dy) = sobel(grey, w, h);
    let product = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(a, b)| a * b).collect::<Vec<f32>>();
    let cxx = box3(&product(&dx, &dx), w, h);
    let cxy = box3(&product(&dx, &dy), w, h);
    let cyy = box3(&product(&dy, &dy), w, h);
    cxx.iter()
        .zip(&cxy)
        .zip(&cyy)
        .map(|((&xx, &b), &yy)| {
            let (a, c) = (xx * 0.5, yy * 0.5);
            let t = a - c;
            (a + c) - (b * b + t * t).sqrt()
        })
        .collect()
}

/// OpenCV's goodFeaturesToTrack with blockSize 3 and the min-eigenvalue response: corners
/// `(u, v)` strongest first (equal responses: the later pixel in raster order first, as
/// OpenCV's sort does), at most `max_corners` (0 = no limit), responses above
/// `quality * max` that are 3x3 local maxima away from the image border, each at least
/// `min_distance` from every stronger corner kept (checked on OpenCV's grid of
/// round(min_distance) cells; no distance rule when min_distance < 1).
/// `grey` must hold `w * h` samples; images narrower or lower than 3 pixels have no corner.
pub fn good_features_to_track(
    grey: &[u8],
    w: usize,
    h: usize,
    max_corners: usize,
    quality: f64,
    min_distance: f64,
) -> Vec<(u32, u32)> {
    if w < 3 || h < 3 || w.checked_mul(h) != Some(grey.len()) {
        return Vec::new();
    }
    let mut eig = min_eigenvalues(grey, w, h);
    let max = eig
        .iter()
        .fold(f64::NEG_INFINITY, |m, &e| m.max(f64::from(e)));
    // cv::threshold(THRESH_TOZERO) compares against the threshold cast to f32.
    let threshold = (max * quality) as f32;
    for e in &mut eig {
        // Eigenvalues are never NaN (sqrt of a sum of squares), so `<=` is "not above".
        if *e <= threshold {
            *e = 0.0;
        }
    }
    let mut found: Vec<(f32, usize)> = Vec::new();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let val = eig[i];
            let dilated = (y - 1..=y + 1)
                .flat_map(|yy| (x - 1..=x + 1).map(move |xx| (yy, xx)))
                .fold(f32::NEG_INFINITY, |m, (yy, xx)| m.max(eig[yy * w + xx]));
            if val != 0.0 && val == dilated {
                found.push((val, i));
            }
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    let limit = if max_corners == 0 {
        usize::MAX
    } else {
        max_corners
    };
    let mut kept: Vec<(u32, u32)> = Vec::new();
    let mut grid = DistanceGrid::new(w, h, min_distance);
    for &(_, i) in &found {
        if kept.len() == limit {
            break;
        }
        let (x, y) = (i % w, i / w);
        if grid.as_mut().is_none_or(|g| g.accept(x, y)) {
            // x < w and y < h come from a usize index of a u8 slice; images are far below 2^32.
            kept.push((x as u32, y as u32));
        }
    }
    kept
}

/// OpenCV's minimum-distance bookkeeping: kept corners bucketed in square cells of
/// round(min_distance) pixels; a new corner is checked against the 3x3 neighbouring cells.
struct DistanceGrid {
    cell: usize,
    cols: usize,
    rows: usize,
    min_sq: f64,
    cells: Vec<Vec<(f32, f32)>>,
}

impl DistanceGrid {
    /// `None` when the rule is off (min_distance < 1, or NaN).
    fn new(w: usize, h: usize, min_distance: f64) -> Option<Self> {
        if min_distance.is_nan() || min_distance < 1.0 {
            return None;
        }
        // cvRound rounds half to even; the saturating cast keeps an infinite distance sane.
        let cell = (min_distance.round_ties_even() as usize).max(1);
        let (cols, rows) = (w.div_ceil(cell), h.div_ceil(cell));
        Some(Self {
            cell,
            cols,
            rows,
            min_sq: min_distance * min_distance,
            cells: vec![Vec::new(); cols * rows],
        })
    }

    /// Keeps (x, y) unless a kept corner lies closer than min_distance (distances in f32
    /// like OpenCV).
    fn accept(&mut self, x: usize, y: usize) -> bool {
        let (cx, cy) = (x / self.cell, y / self.cell);
        let (fx, fy) = (x as f32, y as f32);
        for yy in cy.saturating_sub(1)..=(cy + 1).min(self.rows - 1) {
            for xx in cx.saturating_sub(1)..=(cx + 1).min(self.cols - 1) {
                for &(px, py) in &self.cells[yy * self.cols + xx] {
                    let (dx, dy) = (fx - px, fy - py);
                    if f64::from(dx * dx + dy * dy) < self.min_sq {
                        return false;
                    }
                }
            }
        }
        self.cells[cy * self.cols + cx].push((fx, fy));
        true
    }
}
