//! The `sparsify` command's file work (spec/pipeline.md 7): the pre-check of existing
//! outputs, one points CSV per frame, `sparsify.json`; all writes atomic.

use std::path::{Path, PathBuf};

use dcomplete_io::atomic::write_atomic;
use dcomplete_io::depth::read_depth;

use super::{points_csv, read_grey, sparsify_frame, sparsify_json, Sampled, SparsifyOptions};
use crate::Error;

/// One frame of the dataset, as the caller lists it (6.1, stem order).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SparsifyFrame {
    /// The frame's stem.
    pub stem: String,
    /// `rgb/<stem>.*`.
    pub image: PathBuf,
    /// `gt/<stem>.*`, `None` when the dataset has no GT for the frame.
    pub gt: Option<PathBuf>,
}

/// What became of one frame.
#[derive(Debug)]
pub struct SparsifyOutcome {
    /// The frame's stem.
    pub stem: String,
    /// Its points (written to [`points_path`]) or why the frame failed (nothing written).
    pub result: Result<Sampled, Error>,
}

/// `DIR/sparse/<stem>.csv`.
pub fn points_path(out: &Path, stem: &str) -> PathBuf {
    out.join("sparse").join(format!("{stem}.csv"))
}

/// Sparsifies `frames` into `out`: fails before any frame (the CLI's exit 2) when a points
/// file already exists and `force` is false, or when `sparsify.json` cannot be written;
/// otherwise returns each frame's outcome in order (an unreadable image or GT fails that
/// frame only; `candidates == 0` is the warning `no_candidates`).
pub fn sparsify_dataset(
    frames: &[SparsifyFrame],
    out: &Path,
    opts: &SparsifyOptions,
    force: bool,
    version: &str,
) -> Result<Vec<SparsifyOutcome>, Error> {
    if !force {
        if let Some(existing) = frames
            .iter()
            .map(|f| points_path(out, &f.stem))
            .find(|p| p.exists())
        {
            return Err(Error::Options(format!(
                "{}: already exists (use --force to replace it)",
                existing.display()
            )));
        }
    }
    if opts.n_min > opts.n_max {
        return Err(Error::Options(format!(
            "--n-min {} is larger than --n-max {}",
            opts.n_min, opts.n_max
        )));
    }
    write_atomic(
        &out.join("sparsify.json"),
        sparsify_json(opts, version).as_bytes(),
    )?;
    Ok(frames
        .iter()
        .map(|f| SparsifyOutcome {
            stem: f.stem.clone(),
            result: sparsify_one(f, out, opts),
        })
        .collect())
}

fn sparsify_one(
    frame: &SparsifyFrame,
    out: &Path,
    opts: &SparsifyOptions,
) -> Result<Sampled, Error> {
    let grey = read_grey(&frame.image)?;
    let gt_path = frame.gt.as_ref().ok_or_else(|| Error::Image {
        file: frame.image.display().to_string(),
        reason: format!("no ground truth gt/{}.*", frame.stem),
    })?;
    let gt = read_depth(gt_path, None)?;
    let sampled = sparsify_frame(&grey, &gt.data, gt.width, gt.height, &frame.stem, opts)?;
    write_atomic(
        &points_path(out, &frame.stem),
        points_csv(&sampled.points).as_bytes(),
    )?;
    Ok(sampled)
}
