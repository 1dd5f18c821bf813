//! The crate's one error type.

use binpick_cloud::CloudError;

/// Everything that can go wrong in `binpick-pose`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PoseError {
    /// An error from the cloud stage (IO, kd-tree, normals).
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: String,
        /// What a valid value looks like.
        reason: String,
    },
    /// The cloud lacks something the operation needs (normals, enough points).
    #[error("{op}: {msg}")]
    BadInput {
        /// The operation.
        op: &'static str,
        /// What is missing or wrong.
        msg: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A saved model file is malformed (truncated, corrupt, or from another version).
    #[error("{path}: not a usable binpick model file: {msg}")]
    ModelFormat {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
}

/// `Result` with [`PoseError`].
pub type Result<T, E = PoseError> = std::result::Result<T, E>;
