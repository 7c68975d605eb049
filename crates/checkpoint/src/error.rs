//! The crate's error type: every variant names the file, tensor or field and the reason.

use std::path::PathBuf;

/// Everything that can go wrong while reading, converting or downloading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file's bytes do not form a valid checkpoint of the format it claims.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the entry, tensor or opcode.
        reason: String,
    },
    /// A pickle asked for something outside the state-dict subset (never executed).
    #[error("{path}: refusing to load: {reason}")]
    Unsafe {
        /// The file.
        path: PathBuf,
        /// The global, callable or opcode that was refused.
        reason: String,
    },
    /// A configuration field (HF config.json, options) is missing, malformed or contradicts the weights.
    #[error("{path}: {field}: {reason}")]
    Config {
        /// The file holding the field.
        path: PathBuf,
        /// The field, e.g. `backbone_config.hidden_size`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The network crate rejected the weights or the configuration.
    #[error("{path}: {source}")]
    Model {
        /// The checkpoint file.
        path: PathBuf,
        /// The network crate's error.
        source: dcomplete_net::Error,
    },
    /// A download failed or delivered the wrong bytes.
    #[error("{url}: {reason}")]
    Fetch {
        /// The URL.
        url: String,
        /// What went wrong.
        reason: String,
    },
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn config(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Error::Config {
            path: path.into(),
            field: field.into(),
            reason: reason.into(),
        }
    }
}
