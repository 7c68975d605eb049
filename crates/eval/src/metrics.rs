//! Metrics of spec/pipeline.md 6.4 and 6.5: per frame over the valid GT pixels, per dataset
//! as the mean over frames, and pooled over all pixels.

use crate::error::{check_shape, Error};

/// Running sums over valid GT pixels (one frame, or a pool of frames), all in f64.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PixelSums {
    /// Valid GT pixels.
    pub n: usize,
    /// Of those, pixels whose prediction was non-finite or absent (scored as p = 0).
    pub nonfinite: usize,
    /// sum |p - g|.
    pub abs: f64,
    /// sum (p - g)^2.
    pub sq: f64,
    /// sum |p - g| / g.
    pub rel: f64,
    /// #{p > 0 and max(p/g, g/p) < 1.25}.
    pub delta1: usize,
}

impl PixelSums {
    /// Adds one valid GT pixel `g` (finite, > 0) with prediction `p` (any value).
    fn add(&mut self, p: f64, g: f64) {
        let p = if p.is_finite() {
            p
        } else {
            self.nonfinite += 1;
            0.0
        };
        let err = (p - g).abs();
        self.n += 1;
        self.abs += err;
        self.sq += (p - g) * (p - g);
        self.rel += err / g;
        if p > 0.0 && (p / g).max(g / p) < 1.25 {
            self.delta1 += 1;
        }
    }

    /// Adds the sums of another frame (pooling).
    pub fn merge(&mut self, other: &PixelSums) {
        self.n += other.n;
        self.nonfinite += other.nonfinite;
        self.abs += other.abs;
        self.sq += other.sq;
        self.rel += other.rel;
        self.delta1 += other.delta1;
    }

    /// The four metrics of these sums, or `None` when `n` is 0.
    pub fn metrics(&self) -> Option<Metrics> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some(Metrics {
            mae: self.abs / n,
            rmse: (self.sq / n).sqrt(),
            absrel: self.rel / n,
            delta1: self.delta1 as f64 / n,
        })
    }
}

/// MAE, RMSE (metres), AbsRel and delta1 (fractions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    /// Mean absolute error.
    pub mae: f64,
    /// Root mean squared error.
    pub rmse: f64,
    /// Mean absolute relative error.
    pub absrel: f64,
    /// Fraction of pixels within a factor 1.25.
    pub delta1: f64,
}

/// The score of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameScore {
    /// Valid GT pixels (n >= 1).
    pub n_valid: usize,
    /// Valid GT pixels with a non-finite or absent prediction.
    pub nonfinite: usize,
    /// The frame's metrics.
    pub metrics: Metrics,
    /// The sums behind them, for the pooled variants.
    pub sums: PixelSums,
}

impl FrameScore {
    fn from_sums(sums: PixelSums) -> Option<Self> {
        Some(Self {
            n_valid: sums.n,
            nonfinite: sums.nonfinite,
            metrics: sums.metrics()?,
            sums,
        })
    }
}

/// Whether a GT value is valid ground truth (6.2): finite and > 0.
pub fn is_valid_gt(g: f32) -> bool {
    g.is_finite() && g > 0.0
}

/// Scores a prediction of `pred_w x pred_h` against GT of `gt_w x gt_h` (6.5), resizing the
/// prediction first when the sizes differ (6.4). `Ok(None)`: the GT has no valid pixel (the
/// frame is excluded). Errors only when a slice does not hold width x height values.
pub fn score_frame(
    pred: &[f32],
    pred_w: usize,
    pred_h: usize,
    gt: &[f32],
    gt_w: usize,
    gt_h: usize,
) -> Result<Option<FrameScore>, Error> {
    check_shape("prediction", pred.len(), pred_w, pred_h)?;
    check_shape("ground truth", gt.len(), gt_w, gt_h)?;
    let mut sums = PixelSums::default();
    if (pred_w, pred_h) == (gt_w, gt_h) {
        for (&p, &g) in pred.iter().zip(gt) {
            if is_valid_gt(g) {
                sums.add(f64::from(p), f64::from(g));
            }
        }
    } else {
        let resized = resize_bilinear(pred, pred_w, pred_h, gt_w, gt_h)?;
        for (&p, &g) in resized.iter().zip(gt) {
            if is_valid_gt(g) {
                sums.add(p, f64::from(g));
            }
        }
    }
    Ok(FrameScore::from_sums(sums))
}

/// Scores a frame without prediction (6.3): every valid GT pixel counts as non-finite.
/// `None`: the GT has no valid pixel.
pub fn score_missing(gt: &[f32]) -> Option<FrameScore> {
    let mut sums = PixelSums::default();
    for &g in gt.iter().filter(|&&g| is_valid_gt(g)) {
        sums.add(f64::NAN, f64::from(g));
    }
    FrameScore::from_sums(sums)
}

/// Taps and weight of one output index along an axis with half-pixel centres (6.4).
fn half_pixel_taps(i: usize, n_src: usize, n_dst: usize) -> (usize, usize, f64) {
    let s = n_src as f64 / n_dst as f64;
    let x = ((i as f64 + 0.5) * s - 0.5).max(0.0);
    // x >= 0 and finite, so the cast is a floor.
    let i0 = (x.floor() as usize).min(n_src - 1);
    let lam = x - i0 as f64;
    (i0, (i0 + 1).min(n_src - 1), lam)
}

/// Bilinear resize with half-pixel centres, no antialiasing, in f64 (6.4; PyTorch
/// `align_corners=False`). All four taps are evaluated, so non-finite values spread.
pub fn resize_bilinear(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    dst_w: usize,
    dst_h: usize,
) -> Result<Vec<f64>, Error> {
    check_shape("prediction", src.len(), src_w, src_h)?;
    if src.is_empty() {
        return Ok(vec![f64::NAN; dst_w * dst_h]);
    }
    let xs: Vec<_> = (0..dst_w)
        .map(|x| half_pixel_taps(x, src_w, dst_w))
        .collect();
    let mut out = Vec::with_capacity(dst_w * dst_h);
    for y in 0..dst_h {
        let (y0, y1, ly) = half_pixel_taps(y, src_h, dst_h);
        let row0 = &src[y0 * src_w..(y0 + 1) * src_w];
        let row1 = &src[y1 * src_w..(y1 + 1) * src_w];
        for &(x0, x1, lx) in &xs {
            let top = (1.0 - lx) * f64::from(row0[x0]) + lx * f64::from(row0[x1]);
            let bottom = (1.0 - lx) * f64::from(row1[x0]) + lx * f64::from(row1[x1]);
            out.push((1.0 - ly) * top + ly * bottom);
        }
    }
    Ok(out)
}

/// A method's values on one dataset: the per-frame means (the paper's protocol) and the
/// pooled values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetScore {
    /// Evaluated frames.
    pub frames: usize,
    /// Non-finite or absent predictions over all frames.
    pub nonfinite: usize,
    /// Arithmetic means of the per-frame metrics.
    pub mean: Metrics,
    /// The metrics over the union of all valid pixels.
    pub pooled: Metrics,
}

/// Aggregates frame scores; `None` for no frame.
pub fn summarize<'a>(frames: impl IntoIterator<Item = &'a FrameScore>) -> Option<DatasetScore> {
    let mut pool = PixelSums::default();
    let (mut mae, mut rmse, mut absrel, mut delta1) = (0.0, 0.0, 0.0, 0.0);
    let mut count = 0usize;
    for f in frames {
        pool.merge(&f.sums);
        mae += f.metrics.mae;
        rmse += f.metrics.rmse;
        absrel += f.metrics.absrel;
        delta1 += f.metrics.delta1;
        count += 1;
    }
    let pooled = pool.metrics()?;
    let n = count as f64;
    Some(DatasetScore {
        frames: count,
        nonfinite: pool.nonfinite,
        mean: Metrics {
            mae: mae / n,
            rmse: rmse / n,
            absrel: absrel / n,
            delta1: delta1 / n,
        },
        pooled,
    })
}
