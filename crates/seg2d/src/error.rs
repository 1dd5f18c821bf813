//! The crate's one error type.

/// Everything that can go wrong in `binpick-seg2d`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Seg2dError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file is not in a format this crate reads (or is truncated).
    #[error("{path}: {msg}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// Images or parameters that do not fit together (sizes, bit depths, an odd mosaic).
    #[error("{op}: {msg}")]
    BadInput {
        /// The operation.
        op: &'static str,
        /// What is wrong and what would work.
        msg: String,
    },
    /// From `binpick-image` (image files, polarization, masks).
    #[error(transparent)]
    Image(#[from] binpick_image::ImageError),
}

/// `Result` with [`Seg2dError`].
pub type Result<T, E = Seg2dError> = std::result::Result<T, E>;
