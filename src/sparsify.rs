//! `dcomplete sparsify` (pipeline.md 7): the dataset's frames in stem order through the
//! simulated sparse sensor of `dcomplete_eval::sparsify`, with the messages and exit status
//! of the other commands.

use std::path::{Path, PathBuf};

use dcomplete_eval::sparsify::{sparsify_dataset, SparsifyFrame, SparsifyOptions};

use crate::dataset::{open_dataset, Cameras, Dataset};
use crate::{EXIT_FATAL, EXIT_FRAME_FAILED, EXIT_OK};

/// Everything `sparsify` needs.
pub struct SparsifyRun {
    pub dataset: PathBuf,
    /// Receives `sparse/<stem>.csv` and `sparsify.json`; may be the dataset itself.
    pub out: PathBuf,
    pub options: SparsifyOptions,
    /// Replace existing points files.
    pub force: bool,
}

/// Checks the option values the sampler cannot work with (usage errors, exit 2).
pub fn check_options(o: &SparsifyOptions) -> Result<(), String> {
    let [low, high] = o.noise_range;
    if o.n_min > o.n_max {
        return Err(format!(
            "--n-min {} is larger than --n-max {}",
            o.n_min, o.n_max
        ));
    }
    if !(0.0..=1.0).contains(&o.noise_prob) {
        return Err(format!("--noise-prob {}: must lie in [0, 1]", o.noise_prob));
    }
    if !(low.is_finite() && high.is_finite() && low > 0.0 && low <= high) {
        return Err(format!(
            "--noise-range {low},{high}: needs finite factors 0 < n_low <= n_high"
        ));
    }
    // OpenCV's goodFeaturesToTrack asserts qualityLevel > 0 and minDistance >= 0.
    if !(o.quality.is_finite() && o.quality > 0.0) {
        return Err(format!("--quality {}: must be > 0", o.quality));
    }
    if !(o.min_distance.is_finite() && o.min_distance >= 0.0) {
        return Err(format!("--min-distance {}: must be >= 0", o.min_distance));
    }
    if !(o.d_min.is_finite() && o.d_max.is_finite() && o.d_min >= 0.0 && o.d_min <= o.d_max) {
        return Err(format!(
            "--d-min {} / --d-max {}: need finite 0 <= d_min <= d_max",
            o.d_min, o.d_max
        ));
    }
    Ok(())
}

/// Runs `sparsify`; returns the exit status: 0 when every frame was written, 1 when a
/// frame failed (unreadable image or GT, ambiguous stem, no GT file), 2 for a fatal error
/// (bad options, not a dataset, no gt/, an existing points file without `--force`).
pub fn run(run: &SparsifyRun) -> i32 {
    let fatal = |message: String| {
        eprintln!("error: {message}");
        EXIT_FATAL
    };
    if let Err(message) = check_options(&run.options) {
        return fatal(message);
    }
    let dataset = match open_for_sparsify(&run.dataset) {
        Ok(d) => d,
        Err(message) => return fatal(message),
    };
    let frames: Vec<SparsifyFrame> = dataset
        .frames
        .iter()
        .filter(|f| f.error.is_none() && f.gt_error.is_none())
        .map(|f| SparsifyFrame {
            stem: f.stem.clone(),
            image: f.image.clone(),
            gt: f.gt.clone(),
        })
        .collect();
    let version = env!("CARGO_PKG_VERSION");
    let outcomes = match sparsify_dataset(&frames, &run.out, &run.options, run.force, version) {
        Ok(o) => o,
        Err(e) => return fatal(e.to_string()),
    };
    let mut outcomes = outcomes.into_iter();
    let (mut failed, mut points, mut empty) = (0usize, 0usize, 0usize);
    // Both lists are in stem order; the frames with a discovery error were not sampled.
    for frame in &dataset.frames {
        let image = frame.image.display();
        let result = match frame.error.as_ref().or(frame.gt_error.as_ref()) {
            Some(error) => Err(format!("{image}: {error}")),
            None => match outcomes.next() {
                Some(outcome) => outcome.result.map_err(|e| e.to_string()),
                None => Err("internal: no outcome for the frame".into()),
            },
        };
        match result {
            Ok(sampled) => {
                points += sampled.points.len();
                if sampled.candidates == 0 {
                    empty += 1;
                    eprintln!(
                        "warning: {image}: no_candidates: no corner has valid ground truth in \
                         [d_min, d_max]; the points file is empty"
                    );
                }
            }
            Err(e) => {
                // The eval crate's errors name their file.
                eprintln!("error: {e}");
                failed += 1;
            }
        }
    }
    eprintln!(
        "{} frames ({failed} failed), {points} points written, {empty} without candidates; points in {}",
        dataset.frames.len(),
        run.out.join("sparse").display()
    );
    if failed > 0 {
        EXIT_FRAME_FAILED
    } else {
        EXIT_OK
    }
}

/// Opens a dataset that needs rgb/ and gt/ but no camera.
fn open_for_sparsify(dir: &Path) -> Result<Dataset, String> {
    let dataset = open_dataset(dir, Cameras::Unused)?;
    if !dir.join("gt").is_dir() {
        return Err(format!(
            "{}: no gt/ folder (sparsify samples dense ground truth)",
            dir.display()
        ));
    }
    if dataset.frames.is_empty() {
        return Err(format!("{}: no frame found in rgb/", dir.display()));
    }
    Ok(dataset)
}
