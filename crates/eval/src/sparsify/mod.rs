//! `sparsify` (spec/pipeline.md 7): a sparse depth sensor simulated from dense GT, with the
//! Shi-Tomasi corners of OpenCV's `goodFeaturesToTrack` ([`good_features_to_track`]) on
//! OpenCV's grey image ([`decode_grey`]), drawn reproducibly per frame ([`frame_seed`]).

mod corners;
mod grey;
mod run;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

pub use corners::{corner_min_eigenvalues, good_features_to_track};
pub use grey::{decode_grey, read_grey, GreyImage};
pub use run::{points_path, sparsify_dataset, SparsifyFrame, SparsifyOutcome};

use crate::metrics::is_valid_gt;
use crate::Error;

/// The options of `dcomplete sparsify` (defaults: the paper's sampler, noise off).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SparsifyOptions {
    /// Smallest number of points per frame, N_min.
    pub n_min: u64,
    /// Largest number of points per frame, N_max (>= n_min).
    pub n_max: u64,
    /// Run seed, combined with each frame's stem.
    pub seed: u64,
    /// Probability that a point's depth gets multiplicative noise.
    pub noise_prob: f64,
    /// Noise factor range [n_low, n_high].
    pub noise_range: [f64; 2],
    /// goodFeaturesToTrack maxCorners (0 = no limit).
    pub max_corners: usize,
    /// goodFeaturesToTrack qualityLevel.
    pub quality: f64,
    /// goodFeaturesToTrack minDistance, pixels.
    pub min_distance: f64,
    /// Smallest usable GT depth, metres.
    pub d_min: f64,
    /// Largest usable GT depth, metres.
    pub d_max: f64,
}

impl Default for SparsifyOptions {
    fn default() -> Self {
        Self {
            n_min: 1,
            n_max: 10,
            seed: 0,
            noise_prob: 0.0,
            noise_range: [0.9, 1.1],
            max_corners: 100,
            quality: 0.01,
            min_distance: 10.0,
            d_min: 0.5,
            d_max: 80.0,
        }
    }
}

/// One simulated measurement: an integer pixel and its depth in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SparsePoint {
    /// Column.
    pub u: u32,
    /// Row.
    pub v: u32,
    /// Depth in metres: the GT value (f32 widened exactly to f64), times the noise factor
    /// (in f64) when noise was applied. Kept in f64 so that the CSV's shortest round-trip
    /// text parses back to exactly this value, and a noiseless depth to exactly the GT's.
    pub depth: f64,
}

/// The points of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled {
    /// The drawn points, in drawing order.
    pub points: Vec<SparsePoint>,
    /// Corners with usable GT (0: warning `no_candidates`).
    pub candidates: usize,
}

/// The generator seed of one frame: 64-bit FNV-1a of the run seed (8 bytes little-endian)
/// followed by the stem's UTF-8 bytes. Stable across machines, unlike std's hasher.
pub fn frame_seed(seed: u64, stem: &str) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    seed.to_le_bytes()
        .iter()
        .chain(stem.as_bytes())
        .fold(OFFSET, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// Runs steps 2-5 of section 7 on one frame: corners of `grey`, candidates with GT in
/// `[d_min, d_max]` (GT of another size is sampled at the scaled pixel), N uniform in
/// `[n_min, n_max]`, min(N, candidates) drawn without replacement, optional noise.
pub fn sparsify_frame(
    grey: &GreyImage,
    gt: &[f32],
    gt_w: usize,
    gt_h: usize,
    stem: &str,
    opts: &SparsifyOptions,
) -> Result<Sampled, Error> {
    crate::error::check_shape("ground truth", gt.len(), gt_w, gt_h)?;
    if opts.n_min > opts.n_max {
        return Err(Error::Options(format!(
            "--n-min {} is larger than --n-max {}",
            opts.n_min, opts.n_max
        )));
    }
    let corners = good_features_to_track(
        &grey.data,
        grey.width,
        grey.height,
        opts.max_corners,
        opts.quality,
        opts.min_distance,
    );
    let gt_at = |u: u32, v: u32| {
        // (u + 0.5) / W < 1, so both indices are below the GT size; min() guards rounding.
        let x = (((f64::from(u) + 0.5) * gt_w as f64 / grey.width as f64).floor() as usize)
            .min(gt_w.saturating_sub(1));
        let y = (((f64::from(v) + 0.5) * gt_h as f64 / grey.height as f64).floor() as usize)
            .min(gt_h.saturating_sub(1));
        gt.get(y * gt_w + x).copied()
    };
    let mut candidates: Vec<SparsePoint> = corners
        .into_iter()
        .filter_map(|(u, v)| {
            let g = gt_at(u, v)?;
            let usable = is_valid_gt(g) && (opts.d_min..=opts.d_max).contains(&f64::from(g));
            usable.then_some(SparsePoint {
                u,
                v,
                depth: f64::from(g),
            })
        })
        .collect();
    let count = candidates.len();
    let mut rng = ChaCha8Rng::seed_from_u64(frame_seed(opts.seed, stem));
    let n = rng.random_range(opts.n_min..=opts.n_max);
    let take = usize::try_from(n).map_or(count, |n| n.min(count));
    // Partial Fisher-Yates: position i receives a uniform pick among the remaining ones.
    for i in 0..take {
        let j = rng.random_range(i as u64..count as u64) as usize;
        candidates.swap(i, j);
    }
    candidates.truncate(take);
    if opts.noise_prob > 0.0 {
        let [low, high] = opts.noise_range;
        for p in &mut candidates {
            if rng.random::<f64>() < opts.noise_prob {
                let factor = low + (high - low) * rng.random::<f64>();
                p.depth *= factor;
            }
        }
    }
    Ok(Sampled {
        points: candidates,
        candidates: count,
    })
}

/// The points file of a frame: header `u,v,depth`, one row per point, numbers in Rust's
/// shortest round-trip form.
pub fn points_csv(points: &[SparsePoint]) -> String {
    let mut out = String::from("u,v,depth\n");
    for p in points {
        out.push_str(&format!("{},{},{}\n", p.u, p.v, p.depth));
    }
    out
}

/// `sparsify.json`: the options (with the seed) and the dcomplete version.
pub fn sparsify_json(opts: &SparsifyOptions, version: &str) -> String {
    let doc = serde_json::json!({ "dcomplete_version": version, "options": opts });
    let mut text = serde_json::to_string_pretty(&doc).unwrap_or_default();
    text.push('\n');
    text
}
