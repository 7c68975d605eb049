//! dcomplete-eval: the evaluation protocol of spec/pipeline.md sections 6 and 7.
//!
//! - [`metrics`]: per-frame MAE / RMSE / AbsRel / delta1 over valid ground truth, the
//!   half-pixel bilinear resize of a prediction to the GT size, dataset means and pooled
//!   values (6.4, 6.5);
//! - [`baselines`]: DAV2+LS, `median` and `nearest` (6.6);
//! - [`rank`]: average rank with shared ranks for ties (6.7);
//! - [`report`]: `report.md`, `report.json`, `frames.csv` and the `--plot` PNGs (6.8);
//! - [`sparsify`]: the Shi-Tomasi sparse-sensor simulator, bit-exact with OpenCV (7).
//!
//! The functions work on in-memory maps (row-major `&[f32]` with their width and height);
//! reading the files is the caller's job (`dcomplete_io::depth::read_depth`), except the
//! grey image of `sparsify`, which follows OpenCV's `imread` ([`sparsify::decode_grey`]).
//!
//! Typical use by `dcomplete eval`: `Report::new(methods)`; per dataset `add_dataset`; per
//! frame read the GT (no valid pixel or unreadable: `exclude_frame`), then per method
//! `score_frame(prediction, GT)` (status `Ok`) or `score_missing(GT)` (`Missing`, `Failed`)
//! and `add_frame`; finally `Report::write(dir, plot)`.

#![warn(missing_docs)]

pub mod baselines;
mod error;
pub mod metrics;
mod plot;
pub mod rank;
pub mod report;
pub mod sparsify;

pub use error::Error;
