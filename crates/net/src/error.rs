//! The crate's error type: every variant names the file, tensor, key or stage at fault.

use std::path::PathBuf;

/// Errors from loading weights, resolving the configuration, running the network or
/// comparing against expected stages.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A safetensors file (or buffer) is malformed.
    #[error("{file}: not a valid safetensors file: {reason}")]
    Safetensors {
        /// File name or description of the buffer.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// A tensor has a dtype this crate does not convert.
    #[error("{file}: tensor `{tensor}` has dtype {dtype}; accepted are F32, F16 and BF16")]
    UnsupportedDtype {
        /// File name or description of the buffer.
        file: String,
        /// Tensor name.
        tensor: String,
        /// The dtype found.
        dtype: String,
    },
    /// A required weight tensor is absent.
    #[error("missing tensor `{tensor}` (expected shape {expected})")]
    MissingTensor {
        /// Tensor name.
        tensor: String,
        /// The shape it should have, e.g. `[384, 4, 14, 14]` or `[D, C_in, P, P]`.
        expected: String,
    },
    /// A tensor that the network does not use.
    #[error("unexpected tensor `{tensor}` with shape {shape:?}")]
    UnexpectedTensor {
        /// Tensor name.
        tensor: String,
        /// Its shape.
        shape: Vec<usize>,
    },
    /// A tensor whose shape differs from the one the layout requires.
    #[error("tensor `{tensor}`: expected shape {expected:?}, found {found:?}")]
    ShapeMismatch {
        /// Tensor name.
        tensor: String,
        /// Required shape.
        expected: Vec<usize>,
        /// Shape in the weights.
        found: Vec<usize>,
    },
    /// The weights do not describe a supported network (e.g. non-square kernel, gaps in
    /// block indices).
    #[error("invalid model: {0}")]
    InvalidModel(String),
    /// A configuration key (metadata, config.json or override) is missing, has the wrong
    /// type, or is out of range.
    #[error("{source_name}: key `{key}`: {reason}")]
    Config {
        /// Where the key came from (file name, "metadata", "override").
        source_name: String,
        /// Key name as in spec section 7.
        key: String,
        /// What is wrong, including the offending value.
        reason: String,
    },
    /// A tensor passed to the network or to an op has the wrong shape or size.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A parity expected file names an unknown stage or has a shape the model does not produce.
    #[error("parity: {0}")]
    Parity(String),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
