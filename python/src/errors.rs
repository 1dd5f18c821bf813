//! The library's errors as the Python classes of `binpick.errors`.
//!
//! `FileError` (an `OSError`) when a file cannot be opened, read or written; `FormatError` (a
//! `ValueError`) when a file's contents do not follow its format; `InvalidInput` (a
//! `ValueError`) for everything else a caller can fix: parameters out of range, empty or
//! non-finite clouds, arrays of the wrong shape, degenerate geometry. All derive from
//! `binpick.Error` and carry the library's message.

use binpick::cloud::CloudError;
use binpick::grasp::GraspError;
use binpick::image::ImageError;
use binpick::pipeline::PipelineError;
use binpick::pose::PoseError;
use binpick::seg2d::Seg2dError;
use binpick::synth::SynthError;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// Which Python class an error becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// `binpick.errors.FileError` (`OSError`).
    File,
    /// `binpick.errors.FormatError` (`ValueError`).
    Format,
    /// `binpick.errors.InvalidInput` (`ValueError`).
    Input,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Kind::File => "FileError",
            Kind::Format => "FormatError",
            Kind::Input => "InvalidInput",
        }
    }
}

/// A Python exception of `kind` carrying `msg`.
pub(crate) fn raise(kind: Kind, msg: impl Into<String>) -> PyErr {
    let msg = msg.into();
    Python::attach(|py| {
        let class = py
            .import("binpick.errors")
            .and_then(|m| m.getattr(kind.class_name()))
            .and_then(|c| Ok(c.cast_into::<PyType>()?));
        match class {
            Ok(c) => PyErr::from_type(c, msg),
            // Only when the Python half of the package is missing.
            Err(_) => pyo3::exceptions::PyValueError::new_err(msg),
        }
    })
}

/// An `InvalidInput` with `msg`.
pub(crate) fn invalid(msg: impl Into<String>) -> PyErr {
    raise(Kind::Input, msg)
}

/// A library error's class.
pub(crate) trait Classify: std::fmt::Display {
    /// Which class it becomes.
    fn kind(&self) -> Kind;
}

/// Converts a library error into its Python exception. A `FileError` also carries the
/// operating system's `errno`, as an `OSError` does (not `strerror`, which would make Python
/// print "[Errno N] ..." instead of the library's message, which names the file).
pub(crate) fn to_py<E: Classify + std::error::Error + 'static>(e: E) -> PyErr {
    let err = raise(e.kind(), e.to_string());
    if e.kind() == Kind::File
        && let Some(io) = io_source(&e)
    {
        Python::attach(|py| {
            let v = err.value(py);
            // Best effort: the message is the point, the attributes a convenience.
            let _ = v.setattr("errno", io.raw_os_error());
        });
    }
    err
}

/// The operating system's error somewhere in `e`'s chain of sources.
fn io_source<'a>(e: &'a (dyn std::error::Error + 'static)) -> Option<&'a std::io::Error> {
    let mut cur = Some(e);
    while let Some(x) = cur {
        if let Some(io) = x.downcast_ref::<std::io::Error>() {
            return Some(io);
        }
        cur = x.source();
    }
    None
}

impl Classify for CloudError {
    fn kind(&self) -> Kind {
        match self {
            CloudError::Io { .. } => Kind::File,
            CloudError::Format { .. } | CloudError::UnsupportedFormat { .. } => Kind::Format,
            _ => Kind::Input,
        }
    }
}

impl Classify for ImageError {
    fn kind(&self) -> Kind {
        match self {
            ImageError::Io { .. } => Kind::File,
            ImageError::Format { .. } => Kind::Format,
            _ => Kind::Input,
        }
    }
}

impl Classify for PoseError {
    fn kind(&self) -> Kind {
        match self {
            PoseError::Cloud(e) => e.kind(),
            PoseError::Io { .. } => Kind::File,
            PoseError::ModelFormat { .. } => Kind::Format,
            _ => Kind::Input,
        }
    }
}

impl Classify for Seg2dError {
    fn kind(&self) -> Kind {
        match self {
            Seg2dError::Io { .. } => Kind::File,
            Seg2dError::Format { .. } => Kind::Format,
            Seg2dError::Image(e) => e.kind(),
            _ => Kind::Input,
        }
    }
}

impl Classify for GraspError {
    fn kind(&self) -> Kind {
        match self {
            GraspError::Io { .. } => Kind::File,
            GraspError::Toml { .. } => Kind::Format,
            GraspError::Cloud(e) => e.kind(),
            _ => Kind::Input,
        }
    }
}

impl Classify for SynthError {
    fn kind(&self) -> Kind {
        match self {
            SynthError::Cloud(e) => e.kind(),
            SynthError::Image(e) => e.kind(),
            SynthError::Io { .. } => Kind::File,
            _ => Kind::Input,
        }
    }
}

impl Classify for PipelineError {
    fn kind(&self) -> Kind {
        match self {
            PipelineError::Settings { .. } => Kind::Format,
            PipelineError::Cloud(e) => e.kind(),
            PipelineError::Pose(e) => e.kind(),
            PipelineError::Grasp(e) => e.kind(),
            PipelineError::Seg2d(e) => e.kind(),
            PipelineError::Image(e) => e.kind(),
            PipelineError::Recording { .. } => Kind::File,
            _ => Kind::Input,
        }
    }
}
