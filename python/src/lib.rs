//! `binpick._binpick`: the native half of the `binpick` Python package (PyO3).
//!
//! Every function releases the GIL while the library computes, so calls from several Python
//! threads run in parallel. Arrays come back as NumPy views of the Rust buffers (read-only, no
//! copy); arrays going in are read in place when they are C-contiguous `float32`, converted
//! once otherwise. Errors are the `binpick.errors` classes, with the library's one-line
//! messages. The Python-facing documentation is in the docstrings and in `binpick/_binpick.pyi`.

use pyo3::prelude::*;

mod arrays;
mod cloud;
mod data;
mod errors;
mod pipeline;
mod pose;

/// The extension module.
#[pymodule]
fn _binpick(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("built_with_torch", cfg!(feature = "torch"))?;
    cloud::register(m)?;
    pose::register_module(m)?;
    pipeline::register(m)?;
    data::register(m)?;
    Ok(())
}
