//! Errors of MCAP reading, replay selection and `--out-mcap` writing.

use std::fmt;
use std::path::PathBuf;

use crate::ros::{CameraInfoError, DecodeError, EncodeError};

/// Where a message sits in the file (spec/io.md 2.1), for error messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Location {
    /// Inside a chunk: file offset of the Chunk record, offset of the Message record in the
    /// decompressed chunk records.
    Chunk {
        /// File offset of the Chunk record.
        chunk_offset: u64,
        /// Offset of the Message record inside the decompressed records.
        record_offset: u64,
    },
    /// Outside chunks: file offset of the Message record.
    File {
        /// File offset of the Message record.
        offset: u64,
    },
}

impl Location {
    /// Sort key in file order.
    pub(crate) fn file_order(self) -> (u64, u64) {
        match self {
            Location::Chunk {
                chunk_offset,
                record_offset,
            } => (chunk_offset, record_offset),
            Location::File { offset } => (offset, 0),
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Chunk {
                chunk_offset,
                record_offset,
            } => write!(
                f,
                "(chunk at byte {chunk_offset}, record at byte {record_offset} of the chunk)"
            ),
            Location::File { offset } => write!(f, "(record at byte {offset})"),
        }
    }
}

/// Everything that can go wrong reading a log for replay or writing `--out-mcap`. The
/// Display is the message after "error: ".
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The log cannot be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The log.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A damaged container structure (chunk CRC, decompression, record framing).
    #[error("{}: {reason}", path.display())]
    Container {
        /// The log.
        path: PathBuf,
        /// What is wrong and at which byte.
        reason: String,
    },
    /// A message of a selected topic does not decode (spec/io.md 2.10).
    #[error(
        "{topic} ({schema}): message at log time {log_time} {location} does not decode: {reason}"
    )]
    Decode {
        /// Topic of the message.
        topic: String,
        /// Schema name of its channel.
        schema: String,
        /// MCAP log time, ns.
        log_time: u64,
        /// Where it is in the file.
        location: Location,
        /// Why (boxed: keeps `Error` small).
        reason: Box<DecodeError>,
    },
    /// Topic selection failed (spec/io.md 3.2); the text lists the candidates.
    #[error("{0}")]
    Selection(String),
    /// The extrinsic cannot be found in the tf tree (spec/io.md 3.4); the text lists the
    /// frames and edges.
    #[error("{0}")]
    NoTransform(String),
    /// A frame with two different parents in the tf tree.
    #[error("tf tree: frame {child} has two parents, {first} and {second}")]
    TwoParents {
        /// The child frame.
        child: String,
        /// The parent seen first.
        first: String,
        /// The other parent.
        second: String,
    },
    /// A bad option value (e.g. `--extrinsic`).
    #[error("{0}")]
    Usage(String),
    /// A camera_info that cannot be used.
    #[error(transparent)]
    CameraInfo(#[from] CameraInfoError),
    /// No camera_info message to use for a frame (the topic is empty or all were skipped).
    #[error(
        "no camera_info message for the images (topic {0}); give the intrinsics with --intrinsics"
    )]
    NoCameraInfo(String),
    /// A frame needs a camera frame id and none is set.
    #[error("{0}")]
    MissingFrame(String),
    /// `--out-mcap` could not be written.
    #[error("{}: {reason}", path.display())]
    Write {
        /// The output file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A message cannot be re-encoded to ROS 2 CDR for `--out-mcap`.
    #[error("{topic}: message at log time {log_time} cannot be written as ROS 2 CDR: {source}")]
    Encode {
        /// Topic of the message.
        topic: String,
        /// MCAP log time, ns.
        log_time: u64,
        /// Why.
        source: EncodeError,
    },
}

impl Error {
    /// The exit code spec/io.md 3.1 gives this error: 2 for usage and selection errors found
    /// before processing, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Io { .. }
            | Error::NotMcap { .. }
            | Error::Selection(_)
            | Error::NoTransform(_)
            | Error::TwoParents { .. }
            | Error::Usage(_)
            | Error::MissingFrame(_) => 2,
            _ => 1,
        }
    }

    /// True for a message that does not decode (the errors `--skip-bad` turns into warnings).
    pub fn is_decode(&self) -> bool {
        matches!(self, Error::Decode { .. })
    }
}
