//! `dcomplete sparsify` (pipeline.md 7): arguments; the work is in `dcomplete::sparsify`.

use std::path::PathBuf;

use clap::Args;
use dcomplete::sparsify::{self, SparsifyRun};
use dcomplete_eval::sparsify::SparsifyOptions;

/// Simulate an extremely sparse depth sensor from dense ground truth.
///
/// Simulates an extremely sparse depth sensor from dense ground truth, as the paper's
/// training sampler: Shi-Tomasi corners of the image (OpenCV goodFeaturesToTrack), N points
/// uniform in [n-min, n-max] drawn among the corners with valid GT, optional multiplicative
/// noise; writes DIR/sparse/<stem>.csv (u,v,depth) and DIR/sparsify.json. Reproducible: every
/// frame's draws depend only on --seed and its stem.
#[derive(Args)]
pub struct SparsifyArgs {
    /// Dataset folder with rgb/ and gt/.
    #[arg(value_name = "DATASET")]
    dataset: PathBuf,
    /// Output folder (may be DATASET itself).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Fewest points per frame.
    #[arg(long, value_name = "N", default_value_t = SparsifyOptions::default().n_min)]
    n_min: u64,
    /// Most points per frame.
    #[arg(long, value_name = "N", default_value_t = SparsifyOptions::default().n_max)]
    n_max: u64,
    /// Seed of the draws (combined with each frame's stem).
    #[arg(long, default_value_t = SparsifyOptions::default().seed)]
    seed: u64,
    /// Probability that a point's depth is multiplied by a noise factor.
    #[arg(long, value_name = "P", default_value_t = SparsifyOptions::default().noise_prob)]
    noise_prob: f64,
    /// Range of the noise factor, uniform in [LOW, HIGH].
    #[arg(long, value_name = "LOW,HIGH", default_value = "0.9,1.1", value_parser = noise_range)]
    noise_range: NoiseRange,
    /// goodFeaturesToTrack maxCorners (0: no limit).
    #[arg(long, value_name = "N", default_value_t = SparsifyOptions::default().max_corners)]
    max_corners: usize,
    /// goodFeaturesToTrack qualityLevel.
    #[arg(long, value_name = "Q", default_value_t = SparsifyOptions::default().quality)]
    quality: f64,
    /// goodFeaturesToTrack minDistance in pixels.
    #[arg(long, value_name = "PX", default_value_t = SparsifyOptions::default().min_distance)]
    min_distance: f64,
    /// Smallest usable GT depth in metres.
    #[arg(long, value_name = "M", default_value_t = SparsifyOptions::default().d_min)]
    d_min: f64,
    /// Largest usable GT depth in metres.
    #[arg(long, value_name = "M", default_value_t = SparsifyOptions::default().d_max)]
    d_max: f64,
    /// Replace existing DIR/sparse/<stem>.csv files.
    #[arg(long)]
    force: bool,
}

/// `--noise-range LOW,HIGH`.
#[derive(Clone, Copy, Debug)]
struct NoiseRange([f64; 2]);

fn noise_range(value: &str) -> Result<NoiseRange, String> {
    let parse = |s: &str| s.trim().parse::<f64>().map_err(|e| format!("{s:?}: {e}"));
    let (low, high) = value
        .split_once(',')
        .ok_or_else(|| format!("{value:?}: expected LOW,HIGH"))?;
    Ok(NoiseRange([parse(low)?, parse(high)?]))
}

/// Runs the command; returns the exit status.
pub fn run(args: SparsifyArgs) -> i32 {
    let options = SparsifyOptions {
        n_min: args.n_min,
        n_max: args.n_max,
        seed: args.seed,
        noise_prob: args.noise_prob,
        noise_range: args.noise_range.0,
        max_corners: args.max_corners,
        quality: args.quality,
        min_distance: args.min_distance,
        d_min: args.d_min,
        d_max: args.d_max,
    };
    sparsify::run(&SparsifyRun {
        dataset: args.dataset,
        out: args.out,
        options,
        force: args.force,
    })
}
