//! The crate's one error type.

/// Everything that can go wrong in `binpick-grasp`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraspError {
    /// Reading a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The cell file is not valid TOML for a cell (syntax, unknown key, wrong type). The
    /// message carries the line, the column and the key.
    #[error("{path}: {msg}")]
    Toml {
        /// The file.
        path: String,
        /// The parser's one-line message.
        msg: String,
    },
    /// A value in the cell is out of range or inconsistent.
    #[error("{path}: `{key}`: {msg}")]
    Invalid {
        /// The file (or `<cell>` for a cell built in code).
        path: String,
        /// The key, as a TOML path (`models.part.grasps[0].rotation`).
        key: String,
        /// What is wrong and what a valid value looks like.
        msg: String,
    },
    /// No model of that name in the cell.
    #[error("no model `{name}` in the cell; it has: {known}")]
    UnknownModel {
        /// The name asked for.
        name: String,
        /// The names the cell defines, comma-separated.
        known: String,
    },
    /// Bad input to planning (an empty or non-finite scene, a non-finite pose).
    #[error("{op}: {msg}")]
    BadInput {
        /// The operation.
        op: &'static str,
        /// What is wrong.
        msg: String,
    },
    /// An error from the cloud stage (kd-tree, mesh sampling).
    #[error(transparent)]
    Cloud(#[from] binpick_cloud::CloudError),
}

/// `Result` with [`GraspError`].
pub type Result<T, E = GraspError> = std::result::Result<T, E>;
