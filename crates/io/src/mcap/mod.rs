//! MCAP logs for `dcomplete replay` (spec/io.md 2 and 3): the container reader (indexed
//! path, streaming fallback, truncated logs), topic selection, stamps, the tf tree, pairing,
//! projection of the paired points, and the `--out-mcap` writer.
//!
//! ```no_run
//! # use dcomplete_io::mcap::{McapReplay, ReplayOptions};
//! let replay = McapReplay::open("log.mcap".as_ref(), ReplayOptions::default())?;
//! for frame in replay.frames() {
//!     let frame = frame?;
//!     println!("{} {} points", frame.stem, frame.points.len());
//! }
//! # Ok::<(), dcomplete_io::mcap::Error>(())
//! ```

mod container;
mod error;
mod log;
mod pairing;
mod replay;
mod select;
mod tf;
mod writer;

pub use error::{Error, Location};
pub use log::{LogMessage, McapLog, TopicInfo};
pub use pairing::ReplayDrops;
pub use replay::{McapReplay, ReplayFrame, ReplayOptions};
pub use tf::Extrinsic;
pub use writer::DepthMcapWriter;
