//! dcomplete: metric depth completion from one image and a handful of sparse depth points.
//!
//! The library half of the `dcomplete` binary: the per-frame pipeline shared by `infer`,
//! `replay` and `eval`, and the commands' orchestration. The network, the sparse encoder,
//! the file formats and the evaluation live in the `dcomplete-*` crates.

pub mod bench;
pub mod console;
pub mod dataset;
pub mod eval;
pub mod frame;
pub mod infer;
pub mod model;
pub mod outputs;
pub mod points;
pub mod record;
pub mod replay;
pub mod signals;
pub mod sparsify;

/// Every frame succeeded.
pub const EXIT_OK: i32 = 0;
/// At least one frame failed (or a parity check failed).
pub const EXIT_FRAME_FAILED: i32 = 1;
/// Invalid options, unloadable model, invalid run-wide inputs, unwritable OUT.
pub const EXIT_FATAL: i32 = 2;
