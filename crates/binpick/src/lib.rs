//! # binpick
//!
//! The pipeline that turns what a bin-picking cell sees into the next pick: [`cell`] reads the
//! whole cell file, [`pipeline`] ties the stages together (segment, choose the closest instance,
//! crop and filter, register and verify, plan grasps), [`eval`] scores it over a data set with
//! ground truth. The stage crates are re-exported: [`cloud`], [`image`], [`pose`], [`grasp`],
//! [`seg2d`], [`synth`]. The `binpick` command line is the `binpick-cli` crate, over this
//! library.
//!
//! ```
//! use binpick::cell::Cell;
//! use binpick::pipeline::{Frame, Pipeline, Status};
//!
//! let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/synth/fandisk");
//! // Once per cell: read the models' meshes and precompute their features.
//! let pipeline = Pipeline::from_cell(&Cell::load(format!("{dir}/cell.toml"))?)?;
//! // Per frame: segment, choose the closest instance, register, verify, plan grasps.
//! let pick = pipeline.pick(&Frame::load(format!("{dir}/frames/000000"))?)?;
//! assert_eq!(pick.status, Status::Picked);
//! let chosen = pick.picked.as_ref().ok_or("nothing picked")?;
//! assert!(chosen.fitness > 0.9 && chosen.grasp.feasible);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod cell;
pub mod eval;
pub mod pipeline;
#[cfg(feature = "rerun")]
pub mod record;

pub use binpick_cloud as cloud;
pub use binpick_grasp as grasp;
pub use binpick_image as image;
pub use binpick_pose as pose;
pub use binpick_seg2d as seg2d;
pub use binpick_synth as synth;
