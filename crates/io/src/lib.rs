//! dcomplete-io: the files dcomplete reads and writes.
//!
//! Images (spec/pipeline.md 1.1), `intrinsics.json` and the camera model shared by `infer`
//! and `replay` (pipeline 1.2, 1.4; spec/io.md 3.6), points CSVs (pipeline 1.3), depth
//! files, previews and point clouds (spec/io.md 1.1-1.6), atomic writes (spec/io.md 1.8),
//! and MCAP logs with their ROS messages (spec/io.md 2).

pub mod atomic;
pub mod camera;
pub mod depth;
mod error;
pub mod image;
pub mod intrinsics;
pub mod mcap;
pub mod points;
pub mod ros;

pub use error::{CsvColumn, Error};
