//! The error type of this crate.

/// A failure of an evaluation function; `Display` names the map or file and the reason.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A map whose value count is not width x height.
    #[error("{what}: {len} values for a {width}x{height} map")]
    Shape {
        /// Which map ("prediction", "ground truth", "relative depth", ...).
        what: &'static str,
        /// Values given.
        len: usize,
        /// Width claimed.
        width: usize,
        /// Height claimed.
        height: usize,
    },
    /// An image for `sparsify` that cannot be decoded or has an unsupported sample type.
    #[error("{file}: {reason}")]
    Image {
        /// The image's path or name.
        file: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Inconsistent options or outputs that must not be replaced (e.g. `--n-min` above
    /// `--n-max`, an existing points file without `--force`).
    #[error("{0}")]
    Options(String),
    /// A PNG plot that could not be encoded.
    #[error("{file}: cannot encode the plot: {reason}")]
    Plot {
        /// The plot's path.
        file: String,
        /// The encoder's message.
        reason: String,
    },
    /// A file of dcomplete-io's formats that could not be read or written (a GT depth
    /// file, a report, a points CSV).
    #[error(transparent)]
    Io(#[from] dcomplete_io::Error),
}

/// Checks that `data` holds `width * height` values.
pub(crate) fn check_shape(
    what: &'static str,
    len: usize,
    width: usize,
    height: usize,
) -> Result<(), Error> {
    if width.checked_mul(height) == Some(len) {
        Ok(())
    } else {
        Err(Error::Shape {
            what,
            len,
            width,
            height,
        })
    }
}
