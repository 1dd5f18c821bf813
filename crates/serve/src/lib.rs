//! `binpick serve`: the pick as a long-running HTTP/1.1 service, the cell and its models loaded
//! once.
//!
//! - `POST /v1/pick`: a frame as `multipart/form-data` ([`upload`] lists the parts); 200 with
//!   exactly `binpick pick --json`'s object.
//! - `GET /v1/health`: `{"status": "ok", "models": [...], ...}` (503 while shutting down).
//! - `GET /metrics`: Prometheus text ([`metrics`]).
//!
//! Errors are `{"error": "one line"}`: 400 bad input (naming the part), 404/405, 408 a body
//! that does not arrive within the read timeout, 413 a body over the limit, 429 a full queue,
//! 500 a stage that failed (the service keeps serving), 503 while shutting down.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use binpick::pipeline::Pipeline;
//! use binpick_serve::{Config, Server, run_until_signal};
//!
//! let cell = binpick::cell::Cell::load("cell.toml")?;
//! let server = Server::new(Pipeline::from_cell(&cell)?, Config::default())?;
//! run_until_signal(server, |addr| eprintln!("listening on http://{addr}"))?;
//! # Ok(()) }
//! ```

pub mod client;
pub mod error;
pub mod metrics;
pub mod multipart;
mod server;
pub mod upload;

pub use error::{Result, ServeError};
pub use server::{Bound, Config, Picker, Server, run_until_signal};
