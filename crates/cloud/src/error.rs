//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in `binpick-cloud`.
///
/// Each variant carries what a person needs to fix the input: the file, the line or field, the
/// offending value and what was expected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CloudError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file's contents do not follow its format (bad header, truncated data, bad token).
    #[error("{}: {}{msg}", path.display(), line.map(|l| format!("line {l}: ")).unwrap_or_default())]
    Format {
        /// The file (or `<memory>` for in-memory input).
        path: PathBuf,
        /// 1-based line of a text file, where one applies.
        line: Option<usize>,
        /// What is wrong, and what was expected.
        msg: String,
    },
    /// The file's extension names no format this crate reads or writes.
    #[error("{}: unsupported {what} format (expected {expected})", path.display())]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// "point cloud" or "mesh".
        what: &'static str,
        /// The extensions that are understood.
        expected: &'static str,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name as the CLI and the serde structs spell it.
        name: &'static str,
        /// The value given.
        value: String,
        /// What a valid value looks like.
        reason: String,
    },
    /// The input cloud has no (finite) points for an operation that needs some.
    #[error("{op}: the input cloud has no finite points ({total} points in all)")]
    EmptyCloud {
        /// The operation that was asked for.
        op: &'static str,
        /// How many points the cloud had, finite or not.
        total: usize,
    },
    /// Too few points for the operation (e.g. a normal needs 3).
    #[error("{op}: needs at least {needed} finite points, the input has {got}")]
    TooFewPoints {
        /// The operation.
        op: &'static str,
        /// The minimum.
        needed: usize,
        /// What the input had.
        got: usize,
    },
    /// An attribute array does not match the number of points.
    #[error("{what} has {got} entries but the cloud has {expected} points")]
    SizeMismatch {
        /// Which array.
        what: &'static str,
        /// The number of points.
        expected: usize,
        /// The array's length.
        got: usize,
    },
    /// Integer voxel indices would overflow: the leaf is too small for the cloud's coordinates.
    #[error(
        "voxel grid: leaf {leaf} m is too small for coordinates up to {max_abs} m (voxel index would overflow 64 bits); use a larger leaf"
    )]
    VoxelIndexOverflow {
        /// The leaf size.
        leaf: f32,
        /// The largest absolute coordinate.
        max_abs: f32,
    },
    /// A mesh is malformed (bad indices, no usable faces).
    #[error("mesh {}: {msg}", path.display())]
    Mesh {
        /// The mesh file (or `<memory>`).
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

/// `Result` with [`CloudError`].
pub type Result<T, E = CloudError> = std::result::Result<T, E>;

impl CloudError {
    pub(crate) fn format(
        path: impl Into<PathBuf>,
        line: Option<usize>,
        msg: impl Into<String>,
    ) -> Self {
        // Messages from dependencies can span lines; errors are one line.
        let msg: String = msg.into();
        let msg = msg.split_whitespace().collect::<Vec<_>>().join(" ");
        CloudError::Format {
            path: path.into(),
            line,
            msg,
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CloudError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn param(
        name: &'static str,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        CloudError::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}
