//! The crate's error type.

use std::path::PathBuf;

/// What can go wrong while building or writing a synthetic scene.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A mesh could not be read or is unusable.
    #[error(transparent)]
    Cloud(#[from] binpick_cloud::CloudError),
    /// An image or COCO file could not be written.
    #[error(transparent)]
    Image(#[from] binpick_image::ImageError),
    /// A cell file (`synth --cell`) could not be read or is invalid.
    #[error(transparent)]
    Cell(#[from] binpick_grasp::GraspError),
    /// A parameter is out of range.
    #[error("{what}: {msg}")]
    BadParam {
        /// The parameter.
        what: &'static str,
        /// What is wrong and what would be accepted.
        msg: String,
    },
    /// A mesh cannot be used for rendering or physics.
    #[error("mesh {name}: {msg}")]
    BadMesh {
        /// The model's name.
        name: String,
        /// What is wrong.
        msg: String,
    },
    /// A shard cannot be merged with the others.
    #[error("shard {}: {msg}", shard.display())]
    Shard {
        /// The shard's folder.
        shard: PathBuf,
        /// What is wrong (and, where another shard is involved, which).
        msg: String,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl SynthError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> SynthError {
        SynthError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn param(what: &'static str, msg: impl Into<String>) -> SynthError {
        SynthError::BadParam {
            what,
            msg: msg.into(),
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, SynthError>;
