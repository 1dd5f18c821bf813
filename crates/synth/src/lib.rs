//! binpick-synth: rendered bins with ground truth, the project's source of test and training
//! data (nothing can be downloaded here).
//!
//! A frame is a bin on a table seen by a camera from above ([`generate`]), with objects dropped
//! into it by rigid-body physics so they rest in contact like a real pile ([`pile`], rapier3d),
//! then ray cast ([`render`], over per-model BVHs, [`bvh`]): per pixel the Stokes vector from
//! paper 1's polarization physics ([`physics`]), a structured-light scanner's organized cloud
//! (range noise, dropouts at grazing angles and in projector shadows, outliers), the id image
//! and normals. [`dataset`] writes the frames, a COCO file, the meshes and a ready `cell.toml`;
//! [`shard`] renders a range of frames on one machine and joins such shards into the bytes of one
//! run.
//!
//! Everything random takes a seed; a seed gives the same bytes on any number of threads.
//!
//! ```no_run
//! use binpick_synth::generate::{Preset, SynthConfig};
//! # fn main() -> binpick_synth::Result<()> {
//! let cfg = SynthConfig::new(Preset::Procedural, vec![])?;
//! let summary = binpick_synth::dataset::write_dataset(
//!     std::path::Path::new("out"),
//!     &cfg,
//!     2,
//!     &mut |_, _| {},
//! )?;
//! println!("{} annotations", summary.annotations);
//! # Ok(()) }
//! ```

pub mod bvh;
pub mod dataset;
pub mod error;
pub mod generate;
pub mod layout;
pub mod model;
pub mod physics;
pub mod pile;
pub mod render;
pub mod rng;
pub mod scene;
pub mod shard;

pub use error::{Result, SynthError};
