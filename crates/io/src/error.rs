//! The one error type of this crate.
//!
//! Every variant names the file it is about; `Display` is `<file>: <reason>` (the CLI prints
//! `error: ` in front), except points-CSV errors, which read
//! `<file> line <n>, column <c> ("<name>"): <reason>` as spec/pipeline.md 1.3 shows.

use std::fmt;

/// A failure to read, decode, encode or write one of the files of this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read, write, rename or directory creation.
    #[error("{file}: {source}")]
    Io {
        /// The path as given by the caller.
        file: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An image that is unsupported, truncated, corrupt, empty or too large (pipeline 1.1).
    #[error("{file}: {reason}")]
    Image {
        /// The image's path or name.
        file: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An invalid `intrinsics.json` (pipeline 1.2).
    #[error("{file}: {reason}")]
    Intrinsics {
        /// The intrinsics file's path or name.
        file: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A malformed points CSV (pipeline 1.3).
    #[error("{file} line {line}{}: {reason}", ColumnLabel(column))]
    Points {
        /// The CSV's path or name.
        file: String,
        /// 1-based line number.
        line: usize,
        /// The column at fault, when the error is about one cell.
        column: Option<CsvColumn>,
        /// What is wrong.
        reason: String,
    },
    /// A depth file (EXR, 16-bit PNG, NPY) that cannot be read or a depth map that cannot be
    /// encoded (spec/io.md 1.1-1.6).
    #[error("{file}: {reason}")]
    Depth {
        /// The depth file's path or name.
        file: String,
        /// What is wrong.
        reason: String,
    },
}

/// A CSV column named in an error: its 1-based number and the role it plays.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CsvColumn {
    /// 1-based column number.
    pub number: usize,
    /// The role of the column: `u`, `v`, `depth`, `x`, `y` or `z`.
    pub name: &'static str,
}

/// Formats an optional column as `, column 3 ("depth")`, or nothing.
struct ColumnLabel<'a>(&'a Option<CsvColumn>);

impl fmt::Display for ColumnLabel<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(c) => write!(f, ", column {} (\"{}\")", c.number, c.name),
            None => Ok(()),
        }
    }
}

impl Error {
    /// An [`Error::Io`] for `file`.
    pub(crate) fn io(file: impl fmt::Display, source: std::io::Error) -> Error {
        Error::Io {
            file: file.to_string(),
            source,
        }
    }

    /// An [`Error::Depth`] for `file`.
    pub(crate) fn depth(file: impl fmt::Display, reason: impl Into<String>) -> Error {
        Error::Depth {
            file: file.to_string(),
            reason: reason.into(),
        }
    }
}
